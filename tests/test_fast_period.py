"""The in-flight path (offboard/fast_period.py, period_kernel.py) against the general path:
the same flight flown both ways, against the simulated vehicle's own logic (sim_bridge's
Autopilot and the paper's plant, in one process, on the vehicle's clock), must put the same
bytes on the wire, the same records in the tlog, the same rows in the trace and the same
summary; also with datagrams duplicated, corrupted, reordered and lost on the way, which
the path must hand back to the general one untouched."""

from __future__ import annotations

import asyncio
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common.config import ExperimentConfig, bundled_config_path, load_config
from quadmrac_offboard.common.udp import Addr
from quadmrac_offboard.offboard import period_kernel as pk
from quadmrac_offboard.offboard.app import FlyApp
from quadmrac_offboard.offboard.signals import OUT_CODES, limits_row, setpoint_fields
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant_backend import PaperPlant
from sim_bridge.server import batch_frames, vehicle_codec, warm_up
from tests.mav_harness import tlog_frames

VEHICLE: Addr = ("127.0.0.1", 14580)


class Capture:
    local: Addr = ("127.0.0.1", 0)

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    async def open(self, on_data: Any) -> None:
        pass

    def send(self, data: bytes, peer: Addr | None = None) -> None:
        self.sent.append(data)

    def close(self) -> None:
        pass


def _cfg(output: str) -> ExperimentConfig:
    cfg = load_config(bundled_config_path("demo.toml"))
    o = dataclasses.replace(cfg.offboard, output=output)  # type: ignore[arg-type]
    return dataclasses.replace(cfg, offboard=o)


def fly(tmp: Path, output: str, fast: bool, seconds: float, hostile: bool) -> dict[str, Any]:
    """One flight; what it sent, logged, traced and summed up. ``hostile``: on the way to
    the controller every 97th datagram arrives twice, every 131st with a flipped byte,
    every 173rd after the next one, and 0.3 s of datagrams from t = 3 s are lost."""

    async def main() -> dict[str, Any]:
        cfg = _cfg(output)
        plant = PaperPlant(cfg)
        warm_up(plant)
        ap = Autopilot(cfg, plant)
        vc = vehicle_codec(cfg)
        period = round(cfg.run.control_period_s / ap.dt)
        app = FlyApp(
            cfg,
            connect="udpout:127.0.0.1:14580",
            tlog=tmp / "c.tlog",
            duration_s=seconds,
            progress=False,
            trace=tmp / "trace.csv",
            keep_trace=False,
            fast=fast,
        )
        cap = Capture()
        app.transport = cap
        sent: list[bytes] = []
        s = app.session
        s.start(0.0)
        n = 0
        held: bytes | None = None
        while not s.finished and ap.now < seconds + 30.0:
            msgs, ap.outbox = ap.outbox, []
            for d, _ in batch_frames([vc.pack(m) for m in msgs]):
                n += 1
                if hostile and 3.0 <= ap.now < 3.3:
                    continue
                if hostile and n % 131 == 0:
                    d = d[:20] + bytes([d[20] ^ 0x40]) + d[21:]
                if hostile and n % 173 == 0 and held is None:
                    held = d
                    continue
                app._from_vehicle(d, VEHICLE)
                if held is not None:
                    app._from_vehicle(held, VEHICLE)
                    held = None
                if hostile and n % 97 == 0:
                    app._from_vehicle(d, VEHICLE)
            for raw in cap.sent:
                for f in vc.feed(raw):
                    ap.handle(f)
            sent += cap.sent
            cap.sent.clear()
            ap.advance(period)
        if app._timer is not None:
            app._timer.cancel()
        assert app.trace_writer is not None and app.tlog is not None
        app.trace_writer.close()
        app.tlog.close()
        assert s.error is None, s.error
        return {"sent": sent, "summary": app.summary(), "fast": app.fast}

    got = asyncio.run(main())
    got["tlog"] = (tmp / "c.tlog").read_bytes()
    got["trace"] = (tmp / "trace.csv").read_text()
    return got


def _tlog_records(raw: bytes) -> list[tuple[int, bytes]]:
    """(stamp, frame) per record. Stamps from the first setpoint on are on the vehicle's
    clock (the session has had an ATTITUDE), less that one's (their base is the wall clock
    then); the ones before are the wall clock's, and left out (0)."""
    out = tlog_frames(raw)
    first = next(k for k, (_, f) in enumerate(out) if f[6] == 191 and f[7] in (139, 82))
    t0 = out[first][0]
    return [(ts - t0 if k >= first else 0, f) for k, (ts, f) in enumerate(out)]


_WALL_KEYS = ("latency_us", "flight_wall_s", "speed_vs_real_time", "tlogs")


def _comparable(summary: dict[str, Any]) -> str:
    doc = {k: v for k, v in summary.items() if k not in _WALL_KEYS}
    doc["link"] = {k: v for k, v in doc["link"].items() if k != "in_flight_path"}
    return json.dumps(doc, sort_keys=True, default=str)


@pytest.mark.parametrize(
    ("output", "hostile"),
    [("actuator", False), ("actuator", True), ("rates", True), ("attitude", False)],
)
def test_in_flight_path_flies_as_the_general_path(
    tmp_path: Path, output: str, hostile: bool
) -> None:
    seconds = 6.0
    (tmp_path / "fast").mkdir()
    (tmp_path / "general").mkdir()
    fast = fly(tmp_path / "fast", output, True, seconds, hostile)
    general = fly(tmp_path / "general", output, False, seconds, hostile)
    # the path flew the flight (the rest: prestream, arming, the landing, the bails)
    periods = seconds * 250
    assert fast["fast"].taken > 0.9 * periods
    assert general["fast"] is None
    assert len(fast["sent"]) == len(general["sent"])
    for k, (a, b) in enumerate(zip(fast["sent"], general["sent"], strict=True)):
        assert a == b, f"frame {k} differs: {a.hex()} vs {b.hex()}"
    assert _tlog_records(fast["tlog"]) == _tlog_records(general["tlog"])
    assert fast["trace"] == general["trace"]
    assert _comparable(fast["summary"]) == _comparable(general["summary"])
    if hostile:  # the path handed the bad ones to the general path, which counted them
        assert fast["summary"]["link"]["rejected"].get("bad CRC", 0) > 0
        assert fast["summary"]["dt_rejected"] > 0  # the repeats, the late one


def test_setpoint_frames_as_pymavlink_packs_them() -> None:
    """The kernel's packer against pymavlink's, for the three kinds and awkward values
    (zeros trimmed, -0.0, limits, NaN and inf in u)."""
    rng = np.random.default_rng(7)
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    lim = limits_row((2.0, 2.0, 1.0), 30.0, (3.0, 3.0, 1.5))
    meas = np.zeros(8)
    diag = np.zeros(60)
    for kind_name, kind in OUT_CODES.items():
        for trial in range(200):
            u = rng.normal(0, 3, 4)
            if trial % 7 == 0:
                u[trial % 4] = [np.nan, np.inf, -np.inf, -0.0][trial % 4]
            if trial % 11 == 0:
                u[:] = 0.0
            meas[0], meas[2] = rng.normal(0, 0.3, 2)
            diag[:] = rng.normal(0, 0.3, diag.size)
            fields = np.zeros(8)
            setpoint_fields(kind, u, meas, diag, lim, fields)
            t_ms = int(rng.integers(0, 2**31))
            mav.seq = trial % 256
            v = fields.tolist()
            if kind_name == "actuator":
                msg = mav.set_actuator_control_target_encode(t_ms * 1000, 0, 1, 1, v)
            else:
                mask = 128 if kind_name == "rates" else 7
                msg = mav.set_attitude_target_encode(t_ms, 1, 1, mask, v[:4], *v[4:])
            want = bytes(msg.pack(mav))
            fs = np.zeros(pk.N_FS)
            fs[pk.F_KIND] = kind
            fs[pk.F_TARGET_SYS] = fs[pk.F_TARGET_COMP] = 1
            fs[pk.F_SYSID], fs[pk.F_COMPID] = 255, 190
            fs[pk.F_SEQ] = trial % 256
            fs[pk.F_MASK] = 128 if kind_name == "rates" else 7
            out = np.zeros(pk.FRAME_MAX, dtype=np.uint8)
            n = pk._pack_setpoint(fs, t_ms, fields, np.zeros(64, dtype=np.uint8), out)
            assert out[:n].tobytes() == want, (kind_name, trial)
