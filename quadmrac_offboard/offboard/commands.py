"""Where the reference r(t) of a flight comes from: the analytic shapes of [command]
(square, sine, step, constant; the batch simulator's too) or a CSV of commands.

CSV: a header row ``t_s,roll,pitch,yaw,altitude`` (any order), then one row per instant,
times strictly increasing, angles in rad, altitude in m. Before the first row r is the
first row; after the last, the last. Between rows: ``linear`` or ``hold``. A bad file
fails at load with the file, line and column named.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.common.errors import ConfigError
from quadmrac_offboard.control.reference import command_at, command_matrix

CSV_COLUMNS = ("t_s", "roll", "pitch", "yaw", "altitude")


def read_command_csv(path: str | Path) -> np.ndarray:
    """(N, 5) array of t_s, roll, pitch, yaw, altitude."""
    p = Path(path)
    where = str(p)
    if not p.is_file():
        raise ConfigError(where, "command.csv", "no such file")
    with p.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ConfigError(where, "command.csv", "empty file")
    head = [h.strip() for h in rows[0]]
    missing = [c for c in CSV_COLUMNS if c not in head]
    if missing:
        raise ConfigError(where, "command.csv", f"line 1: missing columns {missing}")
    idx = [head.index(c) for c in CSV_COLUMNS]
    out: list[list[float]] = []
    for n, row in enumerate(rows[1:], start=2):
        if not any(x.strip() for x in row):
            continue
        vals = []
        for c, i in zip(CSV_COLUMNS, idx, strict=True):
            try:
                v = float(row[i])
            except (IndexError, ValueError):
                got = row[i] if i < len(row) else "nothing"
                raise ConfigError(where, "command.csv", f"line {n}, {c}: {got!r}") from None
            if not math.isfinite(v):
                raise ConfigError(where, "command.csv", f"line {n}, {c}: not finite")
            vals.append(v)
        if out and vals[0] <= out[-1][0]:
            raise ConfigError(where, "command.csv", f"line {n}, t_s: time does not increase")
        out.append(vals)
    if not out:
        raise ConfigError(where, "command.csv", "no rows after the header")
    return np.array(out)


class CommandSource:
    """r(t) for the four channels, into a caller-owned array."""

    def __init__(self, cfg: ExperimentConfig) -> None:
        self.table: np.ndarray | None = None
        self.hold = cfg.command.csv_interp == "hold"
        if cfg.command.csv:
            self.table = read_command_csv(cfg.command.csv)
        self.cp = command_matrix(cfg.command)

    @property
    def description(self) -> str:
        if self.table is None:
            return "shapes of [command]"
        return f"CSV ({len(self.table)} rows, {'hold' if self.hold else 'linear'})"

    def at(self, t: float, out: np.ndarray) -> None:
        tab = self.table
        if tab is None:
            command_at(self.cp, t, out)
            return
        if self.hold:
            k = max(0, int(np.searchsorted(tab[:, 0], t, side="right")) - 1)
            out[:4] = tab[k, 1:5]
        else:
            for c in range(4):
                out[c] = float(np.interp(t, tab[:, 0], tab[:, 1 + c]))
