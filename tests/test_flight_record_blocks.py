"""The flight record's trace in preallocated blocks, and the tlog's held writes: the same
rows, text and bytes as one array (or one write) per sample gave."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from quadmrac_offboard.common.tlog import TlogWriter
from quadmrac_offboard.control.design import Bounds
from quadmrac_offboard.control.layout import N_DIAG, N_MEAS, N_U
from quadmrac_offboard.control.trace import N_TRACE, TR_T
from quadmrac_offboard.offboard.flight_record import BLOCK, FlightRecord
from quadmrac_offboard.results import TraceWriter, read_trace_csv

BOUNDS = {ax: Bounds(1.0, 1.0, 1.0) for ax in ("roll", "pitch", "yaw")}


class RowSink:
    """A sink with only ``append(row)``: it keeps the rows it is given."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []

    def append(self, row: np.ndarray) -> None:
        self.rows.append(row)


def fly(rec: FlightRecord, n: int) -> None:
    rng = np.random.default_rng(1)
    for k in range(n):
        meas, r4 = rng.normal(size=N_MEAS), rng.normal(size=4)
        u, diag = rng.normal(size=N_U), rng.normal(size=N_DIAG)
        rec.sample(k * 0.004, 10 + k * 0.004, meas, r4, u, diag, k % 7 == 0)


def test_blocks_keep_every_row_and_stream_the_same_text(tmp_path: Path) -> None:
    n = 2 * BLOCK + 37  # two full blocks and a partial one
    kept = FlightRecord(np.zeros(3), BOUNDS, 0.5)
    fly(kept, n)
    rows = kept.trace_array()
    assert rows.shape == (n, N_TRACE) and np.allclose(rows[:, TR_T], np.arange(n) * 0.004)
    assert len(kept.trace) == n and np.array_equal(np.array(kept.trace), rows, equal_nan=True)
    assert kept.samples == n

    streamed = FlightRecord(np.zeros(3), BOUNDS, 0.5, keep=False)
    writer = TraceWriter(tmp_path / "blocks.csv")
    streamed.sink = writer
    fly(streamed, n)
    streamed.flush()
    writer.close()
    assert not streamed.trace and streamed.trace_array().shape == (0, N_TRACE)
    assert np.array_equal(streamed.metrics, kept.metrics)

    per_row = TraceWriter(tmp_path / "rows.csv")
    for r in rows:
        per_row.append(r)
    per_row.close()
    assert (tmp_path / "blocks.csv").read_text() == (tmp_path / "rows.csv").read_text()
    assert len(read_trace_csv(tmp_path / "blocks.csv")["t_s"]) == n

    sink = RowSink()  # a sink without append_block gets each row as it is made
    rec = FlightRecord(np.zeros(3), BOUNDS, 0.5, keep=False)
    rec.sink = sink
    fly(rec, n)
    assert np.array_equal(np.array(sink.rows), rows, equal_nan=True)


def test_held_tlog_writes_are_the_same_bytes(tmp_path: Path) -> None:
    frames = [bytes([0xFD, 1, 0, 0, k, 1, 1, 0, 0, 0, k, 0, 0]) for k in range(6)]
    stamps = iter(range(1000, 2000))
    a = TlogWriter(tmp_path / "a.tlog", clock=lambda: next(stamps))
    a.write_datagram(b"".join(frames[:3]))
    a.write(frames[3])
    a.close()
    stamps = iter(range(1000, 2000))
    b = TlogWriter(tmp_path / "b.tlog", clock=lambda: next(stamps))
    b.hold()
    b.write_datagram(b"".join(frames[:3]))
    b.write(frames[3])
    b.release()
    b.close()
    assert (tmp_path / "a.tlog").read_bytes() == (tmp_path / "b.tlog").read_bytes()
    assert a.records == b.records == 4


def test_a_trace_file_that_fails_stops_the_trace_not_the_flight() -> None:
    """A block sink that raises OSError (a full disk) at a block's end: the record keeps
    scoring, says why the trace stopped, and never writes past its block."""
    import numpy as np

    from quadmrac_offboard.control.layout import N_DIAG, N_MEAS
    from quadmrac_offboard.offboard.flight_record import BLOCK, FlightRecord

    class FullDisk:
        path = "trace.csv"
        blocks = 0

        def append_block(self, rows: np.ndarray) -> None:
            self.blocks += 1
            raise OSError(28, "No space left on device")

    rec = FlightRecord(np.zeros(3), {}, 0.0)
    sink = FullDisk()
    rec.sink, rec.keep = sink, False
    meas, r4, u, diag = np.zeros(N_MEAS), np.zeros(4), np.zeros(4), np.zeros(N_DIAG)
    for k in range(3 * BLOCK + 7):
        rec.sample(k * 0.004, k * 0.004, meas, r4, u, diag, False)
    assert rec.samples == 3 * BLOCK + 7
    assert sink.blocks == 1 and rec.sink is None
    assert rec.sink_error is not None and "No space left" in rec.sink_error
    assert [e["kind"] for e in rec.events] == ["trace_error"]
