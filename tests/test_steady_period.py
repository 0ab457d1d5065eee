"""The vehicle's in-flight path (sim_bridge/steady_period.py) against its general path:
the same lockstep flight, a real SimServer on loopback and a client in a thread over a
real socket, flown with the path on and off, must give the client and the ground
station the same datagrams byte for byte, the same tlog records, the same true states
logged beside each ATTITUDE (``sim --truth``, which the demo asks for) and the same report.
The client's script goes in and out of the path's cover: arming, OFFBOARD, setpoints
with a bad CRC, out of range, NaN, for another system, of another group, with a payload
trimmed to one byte, beside a HEARTBEAT in one datagram, an attitude setpoint, parameter
reads, stream rates changed so that other streams fall due, and a fall to the ground
that ends in a landing and a disarm (events queued within the path's period)."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import socket
import struct
import threading
from pathlib import Path
from typing import Any, cast

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadmrac_offboard.common.codec import MavCodec
from quadmrac_offboard.common.config import ExperimentConfig, bundled_config_path, load_config
from quadmrac_offboard.common.tlog import K_LAST_US, AnchoredClock
from quadmrac_offboard.common.udp import free_udp_port
from sim_bridge import steady_period as sp
from sim_bridge import telemetry as tm
from sim_bridge.autopilot import LINK_ONBOARD
from sim_bridge.disturbances import measure
from sim_bridge.plant_backend import PaperPlant
from sim_bridge.server import SimServer
from sim_bridge.truth_log import TruthLog
from tests.mav_harness import tlog_frames

HOVER = 1.79 * 9.81 / 40.0  # demo.toml's vehicle: m g / thrust_max
EXCHANGES = 1400  # setpoints answered (5.6 s of the vehicle's clock)
LAND_AT = 400  # from here on no thrust: the vehicle falls from 1.3 m, lands and disarms
ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE


def _config() -> ExperimentConfig:
    cfg = load_config(bundled_config_path("demo.toml"))
    # no wall-clock heartbeats of an idle lockstep vehicle: the flights must not depend on
    # how fast this machine runs them
    return dataclasses.replace(cfg, vehicle=dataclasses.replace(cfg.vehicle, lockstep_idle_s=1e6))


def _has_attitude(data: bytes) -> bool:
    i = 0
    while i + 10 <= len(data) and data[i] == 0xFD:
        if data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16) == ATTITUDE:
            return True
        i += 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
    return False


class Script:
    """What the client sends in answer to its k-th ATTITUDE: datagrams, in order."""

    def __init__(self) -> None:
        self.c = MavCodec(255, 190)
        self.mav = self.c.mav

    def actuator(self, k: int, thrust: float | None = None, **kw: Any) -> bytes:
        t = HOVER * (1.1 + 0.05 * math.sin(k / 37.0)) if thrust is None else thrust  # climbs
        ctl = [0.003 * math.sin(k / 23.0), -0.002 * math.cos(k / 29.0), 0.002 * math.sin(k / 31.0)]
        ctl += [t, 0, 0, 0, 0]
        for i, v in kw.pop("controls", {}).items():
            ctl[i] = v
        ts, tc = kw.pop("target", (1, 1))
        m = self.mav.set_actuator_control_target_encode(k * 4000, kw.pop("group", 0), ts, tc, ctl)
        return bytes(self.c.pack(m))

    def command(self, cmd: int, *params: float) -> bytes:
        p = [*params] + [0.0] * (7 - len(params))
        return bytes(self.c.pack(self.mav.command_long_encode(1, 1, cmd, 0, *p)))

    def __call__(self, k: int) -> list[bytes]:
        mav, c = self.mav, self.c
        if k >= LAND_AT:
            return [self.actuator(k, thrust=0.0)]
        good = self.actuator(k)
        if k == 0:  # HIGHRES_IMU at 50 Hz on this link
            return [self.command(511, 105, 20000), good]
        if k == 5:
            return [self.command(176, 1, 6), good]  # OFFBOARD
        if k == 6:
            return [self.command(400, 1), good]  # arm
        if k == 40:
            bad = bytearray(good)
            bad[14] ^= 0x55  # a payload byte: the CRC no longer holds
            return [bytes(bad), good]
        if k == 60:  # two frames in one datagram
            return [bytes(c.pack(mav.heartbeat_encode(18, 8, 0, 0, 0, 3))) + good]
        if k == 80:
            req = mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1)
            return [bytes(c.pack(req)), good]
        if k == 100:
            return [self.actuator(k, controls={0: 2.0}), good]  # out of range
        if k == 120:
            return [self.actuator(k, controls={1: math.nan}), good]
        if k == 140:
            return [self.actuator(k, target=(7, 1)), good]  # for another system
        if k == 160:
            return [self.actuator(k, group=1), good]
        if k == 180:  # all zero, broadcast: the payload trimmed to one byte
            zero = mav.set_actuator_control_target_encode(0, 0, 0, 0, [0.0] * 8)
            return [bytes(c.pack(zero))]
        if k == 200:  # LOCAL_POSITION_NED at 50 Hz: ATTITUDE alone falls due
            return [self.command(511, 32, 20000), good]
        if k == 260:
            return [self.command(511, 32, 4000), good]
        if k == 300:  # an attitude setpoint: out of the path's cover until the next
            q = [1.0, 0.0, 0.0, 0.0]
            return [bytes(c.pack(mav.set_attitude_target_encode(0, 1, 1, 0, q, 0, 0, 0, HOVER)))]
        if k == 350:  # a setpoint at full thrust (the largest values on the wire)
            return [self.actuator(k, thrust=1.0)]
        return [good]


def _client(sock: socket.socket, vehicle: tuple[str, int], got: list[bytes]) -> None:
    script = Script()
    sock.settimeout(20.0)
    got.append(sock.recv(65535))  # the boot heartbeat; the t = 0 telemetry waits for us
    sock.sendto(bytes(script.c.pack(script.mav.heartbeat_encode(18, 8, 0, 0, 0, 3))), vehicle)
    k = 0
    while k < EXCHANGES:
        data = sock.recv(65535)
        got.append(data)
        if _has_attitude(data):
            for d in script(k):
                sock.sendto(d, vehicle)
            k += 1


def _gcs(sock: socket.socket, got: list[bytes], stop: threading.Event) -> None:
    sock.settimeout(0.2)
    while not stop.is_set():
        try:
            got.append(sock.recv(65535))
        except TimeoutError:
            continue


def _fly(steady: bool, tmp: Path) -> dict[str, Any]:
    port = free_udp_port()
    csock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    csock.bind(("127.0.0.1", 0))
    gsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gsock.bind(("127.0.0.1", 0))
    tlog = tmp / f"vehicle-{steady}.tlog"
    server = SimServer(
        _config(),
        bind=("127.0.0.1", port),
        remote=csock.getsockname(),
        clock="lockstep",
        tlog=tlog,
        truth=tmp / f"truth-{steady}.csv",
        gcs=gsock.getsockname(),
        gcs_bind=("127.0.0.1", 0),
        steady=steady,
    )
    assert (server.steady is not None) == steady
    got: list[bytes] = []
    gcs_got: list[bytes] = []
    stop = threading.Event()
    errors: list[BaseException] = []
    loops: list[asyncio.AbstractEventLoop] = []  # the server's, for the client's stop

    def client() -> None:
        try:
            _client(csock, ("127.0.0.1", port), got)
        except BaseException as exc:  # reported below, not lost in the thread
            errors.append(exc)
        finally:
            loops[0].call_soon_threadsafe(server.stop)

    async def main() -> dict[str, Any]:
        loops.append(asyncio.get_running_loop())
        threads = [
            threading.Thread(target=client),
            threading.Thread(target=_gcs, args=(gsock, gcs_got, stop)),
        ]
        for t in threads:
            t.start()
        try:
            return await server.run()
        finally:
            stop.set()
            for t in threads:
                await asyncio.to_thread(t.join, 30)

    try:
        report = asyncio.run(main())
    finally:
        csock.close()
        gsock.close()
    assert not errors, errors
    return {
        "got": got,
        "gcs": gcs_got,
        "report": report,
        "tlog": tlog_frames(tlog.read_bytes()),
        "truth": (tmp / f"truth-{steady}.csv").read_text(),
        "taken": 0 if server.steady is None else server.steady.taken,
        "state": (server.ap.steps, server.ap.used_mah, cast(PaperPlant, server.plant).x.tobytes()),
    }


_WALL = ("peers", "links", "tlog", "gcs", "in_flight_path")


def test_the_in_flight_path_flies_as_the_general_path(tmp_path: Path) -> None:
    fast, general = _fly(True, tmp_path), _fly(False, tmp_path)
    assert fast["taken"] > EXCHANGES // 2  # the path did fly most of it
    assert general["report"]["in_flight_path"] is None
    assert fast["report"]["in_flight_path"] == fast["taken"]
    assert len(fast["got"]) == len(general["got"])
    for i, (a, b) in enumerate(zip(fast["got"], general["got"], strict=True)):
        assert a == b, f"datagram {i} to the client differs"
    # the ground station's stream: everything it got until the flight stopped
    n = min(len(fast["gcs"]), len(general["gcs"]))
    assert n > 100 and fast["gcs"][:n] == general["gcs"][:n]
    assert fast["state"] == general["state"]
    assert fast["truth"] == general["truth"] and fast["truth"].count("\n") > EXCHANGES // 2
    ra = {k: v for k, v in fast["report"].items() if k not in _WALL}
    rb = {k: v for k, v in general["report"].items() if k not in _WALL}
    assert ra == rb
    # the script reached what it set out to: rejections counted, a landing and a disarm
    rej = ra["rejected"]
    assert rej["bad CRC"] == 1 and rej["non-finite setpoint"] == 1
    assert rej["actuator setpoint out of range"] == 1 and rej["actuator group other than 0"] == 1
    assert rej["addressed to another system/component"] == 1
    kinds = [e["kind"] for e in ra["events"]]
    assert "landed" in kinds and ra["armed"] is False
    # the tlog: the same frames; stamps (lockstep: wall time at the start + sim time) the
    # same less the first
    ta, tb = fast["tlog"], general["tlog"]
    assert [f for _, f in ta] == [f for _, f in tb]
    assert [t - ta[0][0] for t, _ in ta] == [t - tb[0][0] for t, _ in tb]


def test_the_packed_frames_are_the_codecs() -> None:
    """pack_state_frames against telemetry.local_position, highres_imu,
    attitude_quaternion and attitude packed by MavCodec, every subset of them, for states
    with NaN, ±inf, -0.0, all zeros (trimmed payloads), and values past float32's range
    (which the path declines: the codec clamps and counts them)."""
    rng = np.random.default_rng(5)
    codec = MavCodec(1, 1)

    class Plant:  # the arrays pack_state_frames reads
        x = np.zeros(32)
        dr = np.zeros(64)
        hx = np.zeros(8)

    now = [0.0]
    clock = AnchoredClock(lambda: now[0], "the vehicle's")
    clock()  # anchored, as the server's first tlog record anchors it
    steady = sp.SteadyPeriod(1, 1, Plant, clock.st)
    twin = AnchoredClock(lambda: now[0], "the same, for the records' expected stamps")
    meas = np.zeros(8)
    specials = [math.nan, math.inf, -math.inf, -0.0, 0.0, 1e39, -3.5e38]
    declined = 0
    masks = set()
    for trial in range(1200):
        Plant.x[:8] = rng.normal(0, 3, 8)
        Plant.hx[:4] = rng.normal(0, 50, 4)
        Plant.dr[:] = rng.normal(0, 0.01, 64)
        if trial % 4 == 0:
            Plant.x[rng.integers(0, 8)] = specials[trial // 4 % len(specials)]
            Plant.hx[rng.integers(0, 4)] = specials[(trial // 4 + 3) % len(specials)]
        if trial % 9 == 0:
            Plant.x[:8] = Plant.hx[:4] = Plant.dr[:] = 0.0
        t_ms = int(rng.integers(0, 2**32))
        t_us = int(rng.integers(0, 2**53))
        thrust = [0.0, 17.5, float(rng.uniform(0, 40)), 1e40][trial % 4]
        mass = [1.79, float(rng.uniform(0.5, 3)), 1e-42][trial % 3]
        home = [0.0, 488.0, float(rng.uniform(-400, 9000)), 5e4][trial % 4]
        mask = 1 + trial % 15
        now[0] = trial * 0.004 if trial % 50 else 0.5 * trial  # and jumps, and back
        twin.st[:] = clock.st
        got = steady.pack(mask, now[0], t_ms, codec.seq, (t_us, thrust, mass, home))
        measure(Plant.x, Plant.dr, meas)
        d = tm.attitude_fields(meas)
        msgs = [
            tm.local_position(t_ms, meas.tolist(), Plant.hx[:4].tolist()),
            tm.highres_imu(t_us, d, float(meas[6]), thrust, mass, home),
            tm.attitude_quaternion(t_ms, d),
            tm.attitude(t_ms, d),
        ]
        want = tuple(codec.pack(m) for k, m in enumerate(msgs) if mask & (1 << k))
        if codec.clamped:
            codec.clamped.clear()
            declined += 1
            assert got is None, trial
        else:
            assert got == b"".join(want), trial
            assert steady.frames() == list(want) and steady.n_frames == len(want)
            stamp = struct.pack(">Q", twin())  # what TlogWriter.write() stamps them
            assert bytes(steady.records) == b"".join(stamp + f for f in want), trial
            assert steady.last_stamp == twin.st[K_LAST_US]
            masks.add(mask)
    assert 0 < declined < 600
    assert masks == set(sp.MASKS.values())  # every subset packed, not only declined
    assert steady.pack(sp.P_ATT, 0.0, 2**32, 0) is None  # past time_boot_ms's range
    assert steady.pack(sp.P_IMU, 0.0, 0, 0, (2**53 + 1, 1.0, 1.0, 0.0)) is None  # past exact
    idle = sp.SteadyPeriod(1, 1, Plant, AnchoredClock(lambda: 0.0, "never read").st)
    assert idle.pack(sp.P_ATT, 0.0, 0, 0) is None  # the clock not anchored yet: general


class _Rig:
    """A lockstep SimServer driven in process through ``_receive``, as its sockets would
    drive it, its sends kept as (link, destination, bytes)."""

    def __init__(self, steady: bool, tmp: Path) -> None:
        self.sent: list[tuple[str, Any, bytes]] = []
        srv = SimServer(
            _config(),
            bind=("127.0.0.1", 0),
            remote=CLIENT,
            clock="lockstep",
            tlog=tmp / f"rig-{steady}.tlog",
            gcs=("127.0.0.1", 14550),
            steady=steady,
        )
        srv.endpoint.send = lambda d, a=None: self.sent.append(("onboard", a, bytes(d)))  # type: ignore[method-assign,misc]
        assert srv.gcs_endpoint is not None
        srv.gcs_endpoint.send = lambda d, a=None: self.sent.append(("gcs", a, bytes(d)))  # type: ignore[method-assign,misc]
        self.srv = srv
        self.script = Script()
        # as run() starts a lockstep vehicle: the t = 0 telemetry waits for a client
        srv._held, srv.ap.outbox = srv.ap.outbox, []
        srv.ap.gcs_outbox = []
        srv._boot_heartbeat()
        srv.flush()

    def rx(self, *datagrams: bytes, addr: tuple[str, int] = ("127.0.0.1", 14540)) -> None:
        for d in datagrams:
            self.srv._receive(d, addr, LINK_ONBOARD)


CLIENT = ("127.0.0.1", 14540)


def _fly_in_process(steady: bool, tmp: Path) -> tuple[_Rig, dict[str, Any]]:
    r = _Rig(steady, tmp)
    s, mav = r.script, r.script.mav
    r.rx(bytes(s.c.pack(mav.heartbeat_encode(18, 8, 0, 0, 0, 3))))
    # faults may be injected (SYS_FAILURE_EN = 1, an INT32 sent bytewise as PX4's)
    one = struct.unpack("<f", struct.pack("<i", 1))[0]
    r.rx(bytes(s.c.pack(mav.param_set_encode(1, 1, b"SYS_FAILURE_EN", one, 6))))
    for k in range(7):
        r.rx(*s(k))
    for i in range(10):  # ten subscribers: two over the limit, counted per datagram
        hb = s.c.pack(mav.heartbeat_encode(6, 8, 0, 0, 4, 3))
        ask = s.c.pack(mav.request_data_stream_encode(1, 1, 0, 4, 1))
        r.rx(bytes(hb) + bytes(ask), addr=("127.0.0.1", 16000 + i))
    for k in range(7, 120):
        r.rx(*s(k))
        if k == 90:  # a sensor fault and requests for the instant's messages
            r.rx(s.command(420, 0, 4, 0), s.command(512, 30), s.command(512, 105))
    rep = r.srv.report()
    rep["links"]["onboard"].pop("others")  # the input gates' wall-clock windows
    rep.pop("tlog")
    return r, rep


def test_the_path_keeps_the_instant_and_the_subscribers_as_the_general_path(
    tmp_path: Path,
) -> None:
    """What a review found the first version missed: a message requested within the
    path's instant after a sensor fault was injected (built from the instant's estimate,
    as the general path's cache has it), and the subscribers' bookkeeping each datagram
    does (silent ones expired, those over the limit counted)."""
    (fast, ra), (general, rb) = _fly_in_process(True, tmp_path), _fly_in_process(False, tmp_path)
    assert fast.srv.steady is not None and fast.srv.steady.taken > 50
    ra.pop("in_flight_path")
    rb.pop("in_flight_path")
    assert fast.sent == general.sent
    assert ra == rb
    assert ra["links"]["onboard"]["subscribers over the limit"] > 100
    assert ra["handled"]["COMMAND_LONG"] >= 3


def _fly_off_the_attitude_grid(steady: bool, tmp: Path) -> tuple[_Rig, list[Any]]:
    """ATTITUDE every 8 ms and LOCAL_POSITION_NED every 4 ms on the offboard link: half
    the instants pack no ATTITUDE."""
    r = _Rig(steady, tmp)
    r.srv.ap.truth_log = TruthLog()
    s, mav = r.script, r.script.mav
    r.rx(bytes(s.c.pack(mav.heartbeat_encode(18, 8, 0, 0, 0, 3))))
    r.rx(s.command(511, 30, 8000), s.command(511, 32, 4000))
    for k in range(300):
        r.rx(*s(k))
    return r, r.srv.ap.truth_log.rows().tolist()


def test_a_truth_row_only_beside_an_attitude(tmp_path: Path) -> None:
    """The truth log has a row per ATTITUDE sent, as the general path writes it
    (Reports._build), not per instant the path packs (a review found one per packed
    LOCAL_POSITION_NED instant)."""
    (fast, ta), (general, tb) = (
        _fly_off_the_attitude_grid(True, tmp_path),
        _fly_off_the_attitude_grid(False, tmp_path),
    )
    assert fast.srv.steady is not None and fast.srv.steady.taken > 100
    assert fast.sent == general.sent
    assert ta == tb and len(ta) > 50
