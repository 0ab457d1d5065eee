"""A ground station (pymavlink, over UDP) talks to `quadmrac fly` as its own component while
it flies the simulator: it reads and changes Γ, σ and the law in flight (range and type
checked) and receives the live diagnostics."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil

from tests.sim_process import SimProcess

REPO = Path(__file__).resolve().parent.parent


def int32_as_float(v: int) -> float:
    return float(struct.unpack("<f", struct.pack("<i", v))[0])


def param_value(gcs: Any, name: str, timeout: float = 3.0) -> Any:
    end = time.time() + timeout
    while time.time() < end:
        m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.3)
        if m is not None and m.param_id == name:
            return m
    return None


def statustext(gcs: Any) -> str:
    m = gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=2)
    return "" if m is None else str(m.text)


def test_gcs_tunes_and_watches_the_controller(tmp_path: Path) -> None:
    sim = SimProcess(tmp_path)
    summary = tmp_path / "summary.json"
    cfg = tmp_path / "fly.toml"  # the demo's 250 Hz controller, without lockstep's busy poll
    # Explicit leakage: the Γσh rule below guards that integration (implicit needs none).
    cfg.write_text(
        f'extends = "{REPO / "configs" / "demo.toml"}"\n[offboard]\nbusy_poll_s = 0.0\n'
        '[mrac]\nleakage = "explicit"\n'
    )
    fly = subprocess.Popen(
        [sys.executable, "-m", "quadmrac_offboard.cli", "fly"]
        + ["--connect", f"udpin:127.0.0.1:{sim.client_port}", "--duration", "10"]
        + ["--summary", str(summary), "--config", str(cfg), "--quiet"],
        stderr=(tmp_path / "fly.err").open("w"),
    )
    gcs: Any = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{sim.client_port}", source_system=255, source_component=190
    )
    try:
        seen: dict[str, float] = {}
        debug = None
        end = time.time() + 30
        last_hb = 0.0
        while time.time() < end and (len(seen) < 9 or debug is None):  # flight under way
            if time.time() - last_hb > 1.0:
                gcs.mav.heartbeat_send(6, 8, 0, 0, 4)  # a GCS: the controller learns our address
                last_hb = time.time()
            m = gcs.recv_match(
                type=["NAMED_VALUE_FLOAT", "DEBUG_FLOAT_ARRAY"], blocking=True, timeout=0.5
            )
            if m is not None and m.get_type() == "NAMED_VALUE_FLOAT":
                seen[m.name] = m.value
            elif m is not None:
                debug = m
        assert set(seen) == {
            f"{p}_{a}" for p in ("e", "th", "enc1") for a in ("roll", "pitch", "yaw")
        }, (seen, (tmp_path / "fly.err").read_text()[-2000:])
        assert debug is not None and debug.name == "MRAC" and debug.array_id == 1
        e_en_th, c1, ratio = debug.data[:9], debug.data[9:12], debug.data[12:15]
        assert all(abs(v) < 5 for v in e_en_th) and all(9 < c < 12 for c in c1)  # c1 ≈ 10.3
        en = debug.data[3:6]
        assert all(abs(r - n / c) < 1e-5 for r, n, c in zip(ratio, en, c1, strict=True))

        gcs.mav.param_request_list_send(1, 191)
        names: set[str] = set()
        t = time.time()
        while time.time() - t < 3 and len(names) < 5:
            m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.3)
            if m is not None:
                names.add(m.param_id)
        assert names == {"MRAC_LAW", "MRAC_SIGMA", "MRAC_GAMMA_R", "MRAC_GAMMA_P", "MRAC_GAMMA_Y"}

        gcs.mav.param_set_send(1, 191, b"MRAC_SIGMA", 0.01, 9)
        assert param_value(gcs, "MRAC_SIGMA").param_value == float(np.float32(0.01))
        gcs.mav.param_set_send(1, 191, b"MRAC_SIGMA", 50.0, 9)  # outside [0, 10]: refused
        m = param_value(gcs, "MRAC_SIGMA")
        assert m is not None and m.param_value == float(np.float32(0.01))
        assert "outside" in statustext(gcs)
        gcs.mav.param_set_send(1, 191, b"MRAC_LAW", 1.0, 9)  # REAL32 for an INT32: refused
        m = param_value(gcs, "MRAC_LAW")
        assert m is not None and m.param_value == int32_as_float(2)  # still e-mod
        gcs.mav.param_set_send(1, 191, b"MRAC_LAW", int32_as_float(1), 6)  # sigma-mod
        m = param_value(gcs, "MRAC_LAW")
        assert m is not None and m.param_value == int32_as_float(1)
        # With sigma-mod, Γσh = 9500 * 0.5 * 0.004 = 19: its Euler step would blow up.
        gcs.mav.param_set_send(1, 191, b"MRAC_SIGMA", 0.5, 9)
        m = param_value(gcs, "MRAC_SIGMA")
        assert m is not None and m.param_value == float(np.float32(0.01))
        assert "unstable" in statustext(gcs)
    finally:
        gcs.close()
        try:
            fly.wait(timeout=60)
        finally:
            if fly.poll() is None:
                fly.kill()
            sim.kill()
    assert fly.returncode == 0, (tmp_path / "fly.err").read_text()
    s = json.loads(summary.read_text())
    params = [e["text"] for e in s["events"] if e["kind"] == "param"]
    assert params == ["MRAC_SIGMA set to 0.01", "MRAC_LAW set to 1"], params
    for ax in ("roll", "pitch", "yaw"):
        assert s["axes"][ax]["e_rms"] < 1.0  # still flying well after the changes
