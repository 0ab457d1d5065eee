"""The vehicle's truth log (``sim --truth``) in blocks: the rows as appended, across block
boundaries, and the CSV's text as the tuples it replaced gave it."""

from __future__ import annotations

import numpy as np

from sim_bridge.truth_log import BLOCK, N_COLS, TruthLog


def test_rows_as_appended_across_blocks() -> None:
    rng = np.random.default_rng(11)
    log = TruthLog()
    assert len(log) == 0 and log.rows().shape == (0, N_COLS) and list(log) == []
    n = 2 * BLOCK + 17
    t_ms = np.cumsum(rng.integers(1, 9, n)) + 2**31  # past 10⁹: .9g writes an exponent
    states = rng.normal(0.0, 3.0, (n, 8))
    states[5] = [np.nan, np.inf, -np.inf, -0.0, 0.0, 1e300, -5e-324, 1.0]
    old = []  # what the log held before: (time_boot_ms, *truth().tolist()) per row
    for k in range(n):
        log.append(int(t_ms[k]), states[k])
        old.append((int(t_ms[k]), *states[k].tolist()))
    assert len(log) == n
    rows = log.rows()
    assert rows.shape == (n, N_COLS) and rows.nbytes == n * 8 * N_COLS
    np.testing.assert_array_equal(rows[:, 0], t_ms)
    np.testing.assert_array_equal(rows[:, 1:], states)
    np.testing.assert_array_equal(np.array(list(log)), rows)  # (NaN equal to NaN)
    # server._write_truth's text per value, from the new rows and from the old tuples
    text = [[f"{v:.9g}" for v in row] for row in log]
    assert text == [[f"{v:.9g}" for v in row] for row in old]
