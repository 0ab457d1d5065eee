"""The simulator on a hostile loopback (issue 19): telemetry only to who asked for it, replies
within a budget, heartbeats for a client that joins an idle lockstep vehicle, every
parameter at both ends of its range at full thrust without a stop, values out of their
wire types clamped, and a clock that stops is an error, not a silent vehicle."""

from __future__ import annotations

import asyncio
import math
import socket
import time
from pathlib import Path

import pytest

from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.common.params import INT32, int_bits
from quadmrac_offboard.common.udp import free_udp_port
from sim_bridge.autopilot import Autopilot
from sim_bridge.plant_backend import PaperPlant, steps_of
from sim_bridge.server import SimServer
from tests.mav_harness import Client
from tests.sim_process import SimProcess

HB = MavCodec(255, 190)


def _sock(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.setblocking(False)
    return s


def _received(socks: list[socket.socket], seconds: float) -> list[list[bytes]]:
    got: list[list[bytes]] = [[] for _ in socks]
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for i, s in enumerate(socks):
            while True:
                try:
                    got[i].append(s.recv(65535))
                except BlockingIOError:
                    break
        time.sleep(0.01)
    return got


def _first_datagram(s: socket.socket, timeout_s: float = 120.0) -> None:
    """Until the vehicle speaks (a cold start compiles its kernels: many seconds)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if _received([s], 0.1)[0]:
            return
    raise AssertionError("the vehicle never sent anything")


def _heartbeat() -> bytes:
    return HB.pack(HB.mav.heartbeat_encode(6, 8, 0, 0, 4))


def test_telemetry_goes_only_to_who_asked(tmp_path: Path) -> None:
    """The partner (the first to speak) and a subscriber (HEARTBEAT + SET_MESSAGE_INTERVAL)
    get the stream; fifteen ports that sent one HEARTBEAT each get nothing; a port that
    only asks for a parameter gets its PARAM_VALUE and nothing else."""
    sim = SimProcess(tmp_path)
    partner = _sock(sim.client_port)
    sub, asker = _sock(), _sock()
    drive_bys = [_sock() for _ in range(15)]
    try:
        _first_datagram(partner)  # the boot heartbeats reach the remote
        partner.sendto(_heartbeat(), ("127.0.0.1", sim.port))
        for s in drive_bys:
            s.sendto(_heartbeat(), ("127.0.0.1", sim.port))
        interval = HB.mav.command_long_encode(1, 1, 511, 0, 30, 100_000, 0, 0, 0, 0, 0)
        sub.sendto(_heartbeat() + HB.pack(interval), ("127.0.0.1", sim.port))
        asker.sendto(
            HB.pack(HB.mav.param_request_read_encode(1, 1, b"SIM_MASS", -1)),
            ("127.0.0.1", sim.port),
        )
        got = _received([partner, sub, asker, *drive_bys], 3.0)
    finally:
        rep = sim.stop()
        for s in [partner, sub, asker, *drive_bys]:
            s.close()
    rx = MavCodec(255, 190)
    kinds = [{f.msg.get_type() for d in g for f in rx.feed(d)} for g in got]
    assert {"HEARTBEAT", "ATTITUDE"} <= kinds[0] and {"HEARTBEAT", "ATTITUDE"} <= kinds[1]
    assert kinds[2] == {"PARAM_VALUE"}
    assert all(not g for g in got[3:]), [len(g) for g in got[3:]]
    onboard = rep["links"]["onboard"]
    assert onboard["partner"] == f"127.0.0.1:{sim.client_port}" and onboard["own_socket"]
    assert len(onboard["telemetry_to"]) == 2


def test_a_second_client_of_an_idle_lockstep_vehicle_hears_heartbeats(tmp_path: Path) -> None:
    sim = SimProcess(tmp_path, "--clock", "lockstep")
    first, second = _sock(sim.client_port), _sock()
    try:
        _first_datagram(first)
        first.sendto(_heartbeat(), ("127.0.0.1", sim.port))  # the partner, then silent
        _received([first], 1.0)
        second.sendto(_heartbeat(), ("127.0.0.1", sim.port))
        interval = HB.mav.command_long_encode(1, 1, 511, 0, 0, 1_000_000, 0, 0, 0, 0, 0)
        second.sendto(HB.pack(interval), ("127.0.0.1", sim.port))
        got = _received([second], 3.5)[0]
    finally:
        sim.stop()
        first.close()
        second.close()
    rx = MavCodec(255, 190)
    beats = [f for d in got for f in rx.feed(d) if f.msgid == 0]
    assert len(beats) >= 2


# ------------------------------------------------------------------ parameter extremes
def _fly_at_full_thrust(ap: Autopilot, gcs: Client, seconds: float, codec: MavCodec) -> None:
    """OFFBOARD, armed, full collective thrust; every message packed as the server does."""
    sp = gcs.mav.set_attitude_target_encode(0, 1, 1, 0b00000111, [1, 0, 0, 0], 0, 0, 0, 1.0)
    for _ in range(5):
        ap.handle(gcs.frame(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4)))
        ap.handle(gcs.frame(sp))
        ap.advance(steps_of(0.004, ap.dt))
    cmd = gcs.mav.command_long_encode
    ap.handle(gcs.frame(cmd(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)))
    ap.handle(gcs.frame(cmd(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0)))  # forced arm
    period = steps_of(0.004, ap.dt)
    for k in range(int(seconds / 0.004)):
        ap.handle(gcs.frame(sp))
        if k % 250 == 0:
            ap.handle(gcs.frame(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4)))
        ap.advance(period)
        for m in ap.outbox + ap.gcs_outbox:
            codec.pack(m)
        ap.outbox.clear()
        ap.gcs_outbox.clear()


def _set_all(ap: Autopilot, gcs: Client, end: str) -> list[str]:
    """Every writable parameter to one end of its range (PARAM_SET as a ground station
    sends it: INT32 values bytewise in the float)."""
    names = []
    for p in ap.params.all():
        if p.readonly:
            continue
        v = p.lo if end == "min" else p.hi
        raw = int_bits(int(v)) if p.ptype == INT32 else v
        ap.handle(gcs.frame(gcs.mav.param_set_encode(1, 1, p.name.encode(), raw, p.ptype)))
        names.append(p.name)
    return names


@pytest.mark.parametrize("end", ["min", "max"])
def test_every_parameter_at_an_end_of_its_range_at_full_thrust(end: str) -> None:
    cfg = load_config(bundled_config_path("px4.toml"))
    ap = Autopilot(cfg, PaperPlant(cfg), gcs_link=True)
    gcs = Client()
    names = _set_all(ap, gcs, end)
    assert len(names) > 40
    codec = MavCodec(1, 1)
    _fly_at_full_thrust(ap, gcs, 30.0, codec)
    errors = {k: v for k, v in ap.rejects.items() if k.startswith("error")}
    assert not errors, errors
    assert math.isfinite(ap.now) and ap.now > 30.0


def test_sim_mass_at_its_minimum_climbs_past_the_int16_climb_rate() -> None:
    """The issue's case: SIM_MASS 0.1 and full thrust overflowed GLOBAL_POSITION_INT.vz
    (int16 cm/s) at about 150 m and stopped the clock. Now it is clamped and counted."""
    cfg = load_config(bundled_config_path("px4.toml"))
    ap = Autopilot(cfg, PaperPlant(cfg), gcs_link=True)
    gcs = Client()
    ap.handle(gcs.frame(gcs.mav.param_set_encode(1, 1, b"SIM_MASS", 0.1, 9)))
    codec = MavCodec(1, 1)
    _fly_at_full_thrust(ap, gcs, 40.0, codec)
    errors = {k: v for k, v in ap.rejects.items() if k.startswith("error")}
    assert not errors, errors
    assert ap.plant.measurement()[6] > 150.0  # z (m): it did climb that high


def test_a_stopped_clock_is_an_error() -> None:
    cfg = load_config(bundled_config_path("px4.toml"))
    server = SimServer(
        cfg, bind=("127.0.0.1", free_udp_port()), remote=None, clock="realtime", gcs=None
    )
    calls = [0]
    real = server.ap.advance

    def advance(n_steps: int, emit_end: bool = True) -> bool:
        calls[0] += 1
        if calls[0] > 50:
            raise ValueError("a value the wire cannot hold")
        return real(n_steps, emit_end)

    server.ap.advance = advance  # type: ignore[method-assign]
    with pytest.raises(RuntimeError, match="clock stopped"):
        asyncio.run(asyncio.wait_for(server.run(), 10))
