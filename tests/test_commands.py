"""Commands from a CSV file: read with errors that name file, line and column; flown by
`quadmrac fly` (here the demo) instead of the [command] shapes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from quadmrac_offboard.cli import main
from quadmrac_offboard.common.config import load_config
from quadmrac_offboard.common.errors import ConfigError
from quadmrac_offboard.offboard.commands import CommandSource, read_command_csv

REPO = Path(__file__).resolve().parent.parent


def write(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


def test_interpolation_and_hold(tmp_path: Path) -> None:
    f = write(tmp_path / "c.csv", "t_s,roll,pitch,yaw,altitude\n0,0,0,0,1\n2,0.2,-0.1,0,1.5\n")
    cfg_path = write(tmp_path / "c.toml", '[command]\ncsv = "c.csv"\n')
    cs = CommandSource(load_config(cfg_path))  # the path is relative to the config file
    r = np.zeros(4)
    cs.at(1.0, r)
    assert np.allclose(r, [0.1, -0.05, 0.0, 1.25])
    cs.at(5.0, r)  # after the last row: the last row
    assert np.allclose(r, [0.2, -0.1, 0.0, 1.5])
    cs.hold = True
    cs.at(1.9, r)
    assert np.allclose(r, [0.0, 0.0, 0.0, 1.0])
    assert read_command_csv(f).shape == (2, 5)


@pytest.mark.parametrize(
    ("text", "msg"),
    [
        ("t_s,roll,pitch,yaw\n0,0,0,0\n", "missing columns ['altitude']"),
        ("t_s,roll,pitch,yaw,altitude\n0,0,0,0,1\n1,x,0,0,1\n", "line 3, roll: 'x'"),
        ("t_s,roll,pitch,yaw,altitude\n0,0,0,0,1\n0,0,0,0,1\n", "line 3, t_s: time does"),
        ("t_s,roll,pitch,yaw,altitude\n0,nan,0,0,1\n", "line 2, roll: not finite"),
        ("t_s,roll,pitch,yaw,altitude\n", "no rows after the header"),
    ],
)
def test_bad_csv_names_file_line_and_column(tmp_path: Path, text: str, msg: str) -> None:
    f = write(tmp_path / "bad.csv", text)
    with pytest.raises(ConfigError) as e:
        read_command_csv(f)
    assert msg in str(e.value) and "bad.csv" in str(e.value)


def test_demo_flies_a_csv_of_commands(tmp_path: Path) -> None:
    rows = [
        (t / 10, 0.1 if t >= 10 else 0.0, -0.05 if t >= 20 else 0.0, 0.0, 1.0) for t in range(41)
    ]
    with (tmp_path / "steps.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "roll", "pitch", "yaw", "altitude"])
        w.writerows(rows)
    cfg = write(
        tmp_path / "csv.toml",
        f'extends = "{REPO / "configs" / "demo.toml"}"\n'
        '[command]\ncsv = "steps.csv"\ncsv_interp = "hold"\n'
        "[sensor]\nangle_std_rad = 0.0\nrate_std_rad_s = 0.0\n",
    )
    out = tmp_path / "o"
    assert (
        main(["demo", "--config", str(cfg), "--out", str(out), "--duration", "4", "--quiet"]) == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert "agreement" not in s  # the batch simulator has no CSV commands to compare with
    tr = list(csv.reader((out / "trace.csv").open()))
    head, data = tr[0], np.array(tr[1:], dtype=float)
    col = {h: i for i, h in enumerate(head)}
    t = data[:, col["t_s"]]
    r_roll, r_pitch = data[:, col["r_roll"]], data[:, col["r_pitch"]]
    assert np.all(r_roll[t < 0.99] == 0.0) and np.all(r_roll[t > 1.01] == 0.1)
    assert np.all(r_pitch[t > 2.01] == -0.05)
    # The vehicle followed: roll near 0.1 rad at the end (reference model, then plant).
    assert abs(data[-1, col["phi"]] - 0.1) < 0.02
