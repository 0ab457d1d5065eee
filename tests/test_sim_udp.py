"""``quadmrac sim`` as its own process, driven over real UDP sockets by pymavlink; hostile
datagrams thrown at it must be counted and dropped while it keeps obeying."""

from __future__ import annotations

import random
import struct
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from quadmrac_offboard.common.codec import HEADER_V2, MavCodec, frame_crc
from tests.sim_process import SimProcess


class Sim(SimProcess):
    """The vehicle process with a pymavlink connection on its client port."""

    def __init__(self, tmp: Path) -> None:
        super().__init__(tmp)
        self.conn: Any = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{self.client_port}", source_system=255, source_component=190
        )
        hb = self.conn.wait_heartbeat(timeout=30)
        assert hb is not None, "no heartbeat from the simulator"

    def command(self, cmd: int, *p: float) -> Any:
        params = list(p) + [0.0] * (7 - len(p))
        self.conn.mav.command_long_send(1, 1, cmd, 0, *params)
        t = time.time()
        while time.time() - t < 3:
            m = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
            if m is not None and m.command == cmd:
                return m
        return None

    def wait_drained(self, timeout: float = 60.0) -> None:
        """Until the vehicle has worked through everything sent so far (it reads in order:
        the answer to a request sent now comes after the whole backlog)."""
        t = time.time()
        last = 0.0
        while time.time() - t < timeout:
            if time.time() - last > 2.0:
                self.conn.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
                last = time.time()
            m = self.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if m is not None and m.param_id == "COM_OF_LOSS_T":
                while self.conn.recv_match(blocking=False) is not None:
                    pass
                return
        raise AssertionError("the vehicle never answered after the fuzz")

    def stop(self) -> dict[str, Any]:
        rep = super().stop()
        self.conn.close()
        return rep


@pytest.fixture
def sim(tmp_path: Path) -> Iterator[Sim]:
    s = Sim(tmp_path)
    try:
        yield s
    finally:
        s.kill()


def stream_for(sim: Sim, seconds: float, thrust: float) -> None:
    t = time.time()
    while time.time() - t < seconds:
        sim.conn.mav.set_actuator_control_target_send(0, 0, 1, 1, [0, 0, 0, thrust, 0, 0, 0, 0])
        time.sleep(0.02)
        while sim.conn.recv_match(blocking=False) is not None:
            pass


def test_pymavlink_flies_the_vehicle(sim: Sim) -> None:
    hb = sim.conn.messages["HEARTBEAT"]
    assert (hb.type, hb.autopilot) == (2, 12)
    sim.conn.mav.param_request_list_send(1, 1)
    names = set()
    t = time.time()
    while time.time() - t < 3 and "_HASH_CHECK" not in names:
        m = sim.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if m is not None:
            names.add(m.param_id)
    assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "SIM_MASS", "_HASH_CHECK"} <= names
    # PX4: disarmed, OFFBOARD is accepted without a stream; arming in it is not
    assert sim.command(176, 1, 6).result == 0
    assert sim.command(400, 1).result == 1  # TEMPORARILY_REJECTED: no offboard signal
    stream_for(sim, 0.3, 0.0)
    assert sim.command(400, 1).result == 0
    stream_for(sim, 1.5, 0.6)
    sim.conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=2)
    z = -sim.conn.messages["LOCAL_POSITION_NED"].z
    assert z > 0.5, f"the vehicle did not climb: z = {z}"
    time.sleep(1.6)  # stop streaming: the offboard-loss failsafe must fire
    rep = sim.stop()
    kinds = [e["kind"] for e in rep["events"]]
    assert kinds[:3] == ["mode", "arm_denied", "armed"] and "offboard_lost" in kinds
    # The tlog holds both directions and pymavlink reads it back.
    log = mavutil.mavlink_connection(str(sim.tlog))
    types = set()
    while (m := log.recv_match()) is not None:
        types.add(m.get_type())
    assert {"HEARTBEAT", "ATTITUDE", "SET_ACTUATOR_CONTROL_TARGET", "COMMAND_LONG"} <= types


def hostile_datagrams(n: int, seed: int) -> Iterator[bytes]:
    """Random bytes, valid-CRC frames with random fields, truncated and bit-flipped frames."""
    rnd = random.Random(seed)
    codec = MavCodec(255, 190)
    mav = codec.mav
    templates = [
        codec.pack(mav.set_actuator_control_target_encode(0, 0, 1, 1, [0.1] * 8)),
        codec.pack(mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)),
        codec.pack(mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)),
        codec.pack(mav.param_set_encode(1, 1, b"SIM_MASS", 2.0, 9)),
        codec.pack(mav.command_long_encode(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)),
    ]
    for i in range(n):
        kind = i % 4
        if kind == 0:
            yield rnd.randbytes(rnd.randint(1, 300))
        elif kind == 1:  # random payload, CRC recomputed: reaches the handlers
            t = bytearray(rnd.choice(templates))
            mlen = t[1]
            for j in range(HEADER_V2, HEADER_V2 + mlen):
                if rnd.random() < 0.5:
                    t[j] = rnd.randrange(256)
            if rnd.random() < 0.3:  # odd floats: NaN, Inf, huge
                off = HEADER_V2 + rnd.randrange(0, max(1, mlen - 4))
                t[off : off + 4] = struct.pack(
                    "<f", rnd.choice([float("nan"), float("inf"), -1e30, 1e9])
                )
            msgid = t[7] | (t[8] << 8) | (t[9] << 16)
            crc = frame_crc(t, HEADER_V2, mlen, msgid)
            t[HEADER_V2 + mlen : HEADER_V2 + mlen + 2] = struct.pack("<H", crc)
            yield bytes(t)
        elif kind == 2:
            whole = rnd.choice(templates)
            yield whole[: rnd.randint(1, len(whole) - 1)]
        else:
            t = bytearray(rnd.choice(templates))
            t[rnd.randrange(len(t))] ^= 1 << rnd.randrange(8)
            yield bytes(t)


def run_fuzz(sim: Sim, n: int) -> None:
    import socket

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for i, d in enumerate(hostile_datagrams(n, seed=7)):
        sock.sendto(d, ("127.0.0.1", sim.port))
        if i % 500 == 499:
            # The kernel caps SO_RCVBUF (net.core.rmem_max): wait for the vehicle to work
            # through each batch, so every datagram is read and judged, none dropped.
            sim.wait_drained()
    sock.close()
    sim.wait_drained()
    # Still obeys: a clean arm sequence works after the storm.
    sim.command(400, 0, 21196)  # whatever the fuzz did (it may have armed), disarm
    # it may also have sent a valid DO_FLIGHTTERMINATION: as on PX4, only a reboot leaves
    # TERMINATION
    assert sim.command(246, 1).result == 0
    stream_for(sim, 1.3, 0.0)
    assert sim.command(176, 1, 6).result == 0
    assert sim.command(400, 1).result == 0
    rep = sim.stop()
    rej = rep["rejected"]
    assert rej.get("bad CRC", 0) > n // 8  # the bit flips and most random bytes
    assert rej.get("junk bytes", 0) > 0 and rej.get("truncated frame", 0) > 0
    assert rep["rx_datagrams"] >= n, "datagrams were lost before the vehicle read them"
    assert not any(k.startswith("error handling") for k in rej), rej


def test_fuzz_5k_hostile_datagrams(sim: Sim) -> None:
    run_fuzz(sim, 5000)


@pytest.mark.slow
def test_fuzz_100k_hostile_datagrams(sim: Sim) -> None:
    run_fuzz(sim, 100_000)
