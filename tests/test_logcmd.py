"""`quadmrac log info FILE` and `quadmrac log convert FILE --to csv|parquet`: what a log
holds, and its samples in replay's columns (CSV and Parquet agree with each other and with
what replay steps on)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from quadmrac_offboard.cli import main
from quadmrac_offboard.control.trace import TRACE_COLUMNS
from quadmrac_offboard.logs import read_log
from quadmrac_offboard.replay import session_inputs
from quadmrac_offboard.results import read_trace_csv as read_trace
from tests.log_writers import write_dataflash
from tests.test_logs import Flight
from tests.test_replay_logs import ardupilot_tlog

REPO = Path(__file__).resolve().parent.parent
FIXTURE = REPO / "tests" / "fixtures" / "ulog" / "sample_log_small.ulg"


def test_info_of_the_real_ulog(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["log", "info", str(FIXTURE)]) == 0
    text = capsys.readouterr().out
    assert "PX4 ULog" in text and "vehicle: px4 vtol (MAV_TYPE=22" in text
    assert "duration: 6.5 s in 1 session(s)" in text
    assert "1298 attitude samples at 204.6 Hz" in text and "modes: MANUAL" in text
    assert "replay would warn:" in text and "not a multirotor" in text
    assert "55 topics/messages" in text
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("sensor_accel "))
    assert line.split()[1:] == ["6", "1.0", "Hz", "x3"]
    assert main(["log", "info", str(FIXTURE), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "ulog" and doc["vehicle"]["type"] == "vtol"
    assert doc["topics"]["vehicle_attitude"]["count"] == 1298
    assert doc["damage"] == {"logger dropout": 1} and len(doc["sessions"]) == 1


def test_info_of_an_ardupilot_tlog(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = ardupilot_tlog(tmp_path / "copter.tlog", seconds=10.0)
    assert main(["log", "info", str(p), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "tlog" and doc["vehicle"]["autopilot"] == "ardupilot"
    assert doc["vehicle"]["compid"] == 1
    for name, hz in (("ATTITUDE", 50.0), ("AHRS", 10.0), ("RADIO", 1.0)):
        assert doc["topics"][name]["rate_hz"] == pytest.approx(hz, rel=0.02), name
    assert doc["topics"]["HEARTBEAT"]["instances"] == 2  # the vehicle and a ground station
    assert doc["sessions"][0]["modes"] == [[1.0, "LOITER"]]
    assert doc["reader"]["skipped"] == {}


@pytest.mark.parametrize("kind", ["ulog", "dataflash", "tlog"])
def test_convert_csv_and_parquet_agree_with_replays_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str
) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    f = Flight(n=600)
    if kind == "ulog":
        src = f.write_ulog(tmp_path / "f.ulg").path
    elif kind == "dataflash":
        src = write_dataflash(tmp_path / "f.bin", f.dataflash()).path
    else:
        src = ardupilot_tlog(tmp_path / "f.tlog", seconds=6.0)
    csv_out, pq_out = tmp_path / "f.csv", tmp_path / "f.parquet"
    assert main(["log", "convert", str(src), "--to", "csv", "--out", str(csv_out)]) == 0
    assert main(["log", "convert", str(src), "--to", "parquet", "--out", str(pq_out)]) == 0
    assert "rows (1 session(s)" in capsys.readouterr().out
    c = read_trace(csv_out)
    t = pq.read_table(pq_out)
    assert list(c) == list(TRACE_COLUMNS) == t.column_names  # replay's columns, in order
    meta = json.loads(t.schema.metadata[b"quadmrac"])
    assert meta["format"] == kind and meta["sessions"][0]["samples"] == len(c["t_s"])
    (s,) = read_log(src).sessions
    inp = session_inputs(s)
    for k, name in enumerate(("phi", "phi_d", "theta", "theta_d", "psi", "psi_d", "z", "z_d")):
        col = t.column(name).to_numpy()
        assert np.array_equal(col, inp.meas[:, k], equal_nan=True), name  # parquet: exact
        np.testing.assert_allclose(c[name], col, rtol=1e-8, atol=1e-12, err_msg=name)
    assert np.array_equal(t.column("rec_sp_roll").to_numpy(), s.sp_roll, equal_nan=True)
    assert np.isnan(c["u_tx"]).all() and np.isnan(t.column("theta_hat_roll").to_numpy()).all()
    assert np.all(np.diff(c["t_s"]) > 0) and c["t_s"][0] == 0.0


def test_convert_default_name_and_bad_inputs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["log", "convert", str(FIXTURE), "--to", "csv", "-q"]) == 0
    assert (tmp_path / "sample_log_small.csv").stat().st_size > 0
    capsys.readouterr()
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"not a log at all, not even close" * 10)
    assert main(["log", "convert", str(junk), "--to", "csv"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "junk.bin: not a ULog, DataFlash or tlog" in err
    assert main(["log", "info", str(tmp_path / "missing.ulg")]) == 2
    assert "no such file" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # pyarrow not installed
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    assert main(["log", "convert", str(FIXTURE), "--to", "parquet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'quadmrac[parquet]'" in err
