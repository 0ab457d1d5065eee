"""Results with named columns: traces (control/trace.py's one schema) as CSV files, and as
tables for a notebook (a pandas DataFrame where pandas is installed, a NumPy structured
array otherwise)."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quadmrac_offboard.common.csv_text import rows_text
from quadmrac_offboard.control.trace import TRACE_COLUMNS


def write_trace_csv(
    path: str | Path, rows: np.ndarray, columns: Sequence[str] = TRACE_COLUMNS
) -> None:
    """Rows (one per sample) under a header of column names; 9 significant digits.

    The values are formatted by a compiled kernel (common/csv_text.py: the same bytes as
    ``f"{v:.9g}"`` per value, NaN and ±inf included, tested there and in
    tests/test_replay.py), written in pieces of 20 000 rows (the text of a long trace at
    once would be ~1 GB)."""
    rows = np.asarray(rows, dtype=np.float64).reshape(-1, len(columns))
    with Path(path).open("w", newline="") as fh:
        csv.writer(fh).writerow(columns)
    with Path(path).open("ab") as fb:
        for piece in rows_text(rows):
            fb.write(piece)


class TraceWriter:
    """A trace written as it is made, in blocks (a flight's memory stays bounded: an hour
    at 250 Hz would otherwise hold about a gigabyte of rows)."""

    BLOCK = 512

    def __init__(self, path: str | Path, columns: Sequence[str] = TRACE_COLUMNS) -> None:
        self._fh = Path(path).open("w", newline="")  # noqa: SIM115 - open for the flight
        self._w = csv.writer(self._fh)
        self._w.writerow(columns)
        self._block: list[np.ndarray] = []
        self.rows = 0
        rows_text(np.zeros((1, len(columns))))  # load the compiled formatter before the flight

    def append(self, row: np.ndarray) -> None:
        self._block.append(row)
        if len(self._block) >= self.BLOCK:
            self.flush()

    def append_block(self, rows: np.ndarray) -> None:
        """Rows of a flight record's block, written at once (the same text as appending
        them one by one: each row is formatted on its own)."""
        self.flush()
        if len(rows):
            self._fh.write(b"".join(rows_text(rows)).decode("ascii"))
            self.rows += len(rows)
            self._fh.flush()

    def flush(self) -> None:
        if self._block:
            self._fh.write(b"".join(rows_text(np.vstack(self._block))).decode("ascii"))
        self.rows += len(self._block)
        self._block.clear()
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self.flush()
            self._fh.close()


def read_trace_csv(path: str | Path) -> dict[str, np.ndarray]:
    """A trace CSV back as {column: values}."""
    with Path(path).open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return {}
    head = rows[0]
    data = np.array(rows[1:], dtype=float).reshape(-1, len(head))
    return {h: data[:, i] for i, h in enumerate(head)}


def table(rows: np.ndarray, columns: Sequence[str] = TRACE_COLUMNS) -> Any:
    """Rows as a table with named columns: a pandas DataFrame if pandas is importable,
    else a NumPy structured array (``t["theta_hat_roll"]`` works on both)."""
    rows = np.asarray(rows, dtype=float).reshape(-1, len(columns))
    try:
        import pandas as pd
    except ImportError:
        out = np.empty(len(rows), dtype=[(c, "f8") for c in columns])
        for i, c in enumerate(columns):
            out[c] = rows[:, i]
        return out
    return pd.DataFrame(rows, columns=list(columns))
