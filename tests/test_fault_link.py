"""The link fault pipeline: each stage's measured rate against the configured one, seeded
replay, profile validation, and the proxy over real loopback sockets.

Rates are checked within 4 standard deviations of the binomial (or stated) estimate, so a
correct stage fails one run in ~15 000, and a stage off by a quarter of its rate fails."""

from __future__ import annotations

import asyncio
import hashlib
import math
import socket
from pathlib import Path
from typing import Literal

import pytest

from quadmrac_offboard.common.errors import ConfigError
from quadmrac_offboard.common.fault_profile import (
    GilbertElliott,
    LinkFaults,
    Outage,
    bundled_profiles,
    load_profile,
    profile_from_table,
)
from quadmrac_offboard.faults.link import FaultPipe
from quadmrac_offboard.faults.runtime import FaultProxy

N = 40_000
PERIOD = 0.004  # 250 Hz, the telemetry rate


def run(spec: LinkFaults, n: int = N, size: int = 60, seed: int = 3) -> FaultPipe:
    pipe = FaultPipe(spec, seed, "down")
    for i in range(n):
        pipe.push(i * PERIOD, i.to_bytes(4, "big") + bytes(size - 4))
        pipe.pop_due(i * PERIOD)
    pipe.flush()
    return pipe


def within(measured: float, p: float, n: int, k: float = 4.0) -> bool:
    return abs(measured - p) <= k * math.sqrt(p * (1 - p) / n) + 1e-12


def test_bernoulli_loss_rate() -> None:
    st = run(LinkFaults(loss=0.1)).stats
    assert st.offered == N and st.delivered + st.lost_random == N
    assert within(st.lost_random / N, 0.1, N)


def test_gilbert_elliott_rate_and_bursts() -> None:
    ge = GilbertElliott(p=0.02, r=0.25, loss_bad=0.8, loss_good=0.01)
    st = run(LinkFaults(gilbert_elliott=ge), n=200_000).stats
    rate = st.lost_burst / st.offered
    # Losses are correlated, so the binomial spread understates the error: allow 10 %.
    assert abs(rate - ge.stationary_loss()) < 0.1 * ge.stationary_loss(), rate
    # Entries into Bad: a Markov chain spends πG of the time in Good, leaving it with p.
    pb = ge.p / (ge.p + ge.r)
    expected_entries = st.offered * (1 - pb) * ge.p
    assert abs(st.bad_periods - expected_entries) < 0.1 * expected_entries


def test_bursts_are_longer_than_independent_loss() -> None:
    """Same mean loss, but Gilbert-Elliott losses come in runs (mean run 1/r in Bad)."""
    ge = GilbertElliott(p=0.01, r=0.1, loss_bad=1.0, loss_good=0.0)
    runs: list[int] = []
    pipe = FaultPipe(LinkFaults(gilbert_elliott=ge), 5, "up")
    cur = 0
    for i in range(100_000):
        before = pipe.stats.lost_burst
        pipe.push(i * PERIOD, b"x")
        if pipe.stats.lost_burst > before:
            cur += 1
        elif cur:
            runs.append(cur)
            cur = 0
    mean_run = sum(runs) / len(runs)
    assert abs(mean_run - 1 / ge.r) < 0.15 / ge.r, mean_run


def test_duplication_and_corruption_rates() -> None:
    pipe = FaultPipe(LinkFaults(duplicate=0.05, corrupt=0.03), 4, "up", True)
    # Payloads far apart in Hamming distance, so a flipped bit cannot make another one.
    sent = [hashlib.sha256(i.to_bytes(4, "big")).digest() for i in range(N)]
    for i, d in enumerate(sent):
        pipe.push(i * PERIOD, d)
    got = [d for d, _ in pipe.flush()]
    st = pipe.stats
    assert within(st.duplicated / N, 0.05, N)
    assert within(st.corrupted / (N + st.duplicated), 0.03, N + st.duplicated)
    assert len(got) == N + st.duplicated
    clean = set(sent)
    assert sum(d not in clean for d in got) == st.corrupted
    assert set(st.corrupted_payloads) == {d for d in got if d not in clean}


def test_corruption_flips_the_configured_number_of_bits() -> None:
    pipe = FaultPipe(LinkFaults(corrupt=1.0, corrupt_bits=3), 9, "down")
    ref = bytes(40)
    for i in range(500):
        pipe.push(i * PERIOD, ref)
    flips = [sum(bin(b).count("1") for b in d) for d, _ in pipe.flush()]
    # Three flips, unless two land on the same bit and cancel (1 in ~107 here).
    assert set(flips) <= {1, 3} and flips.count(3) > 480


@pytest.mark.parametrize("dist", ["normal", "uniform", "exponential"])
def test_delay_and_jitter_distribution(
    dist: Literal["normal", "uniform", "exponential"],
) -> None:
    spec = LinkFaults(delay_s=0.02, jitter_s=0.003, jitter_dist=dist, keep_order=False)
    pipe = FaultPipe(spec, 6, "down")
    delays = []
    for i in range(N):
        t = i * 0.05  # sparse: the FIFO never holds anything back
        pipe.push(t, i.to_bytes(4, "big"))
        nxt = pipe.next_due()
        assert nxt is not None
        delays.append(nxt - t)
        pipe.flush()
    mean = sum(delays) / N
    sd = math.sqrt(sum((d - mean) ** 2 for d in delays) / N)
    want_mean = 0.02 + (0.003 if dist == "exponential" else 0.0)
    want_sd = {"normal": 0.003, "uniform": 0.003 / math.sqrt(3), "exponential": 0.003}[dist]
    assert abs(mean - want_mean) < 4 * want_sd / math.sqrt(N)
    assert abs(sd - want_sd) < 0.03 * want_sd
    floor = {"normal": 0.0, "uniform": 0.02 - 0.003, "exponential": 0.02}[dist]
    assert min(delays) >= floor - 1e-12


def test_keep_order_means_only_reorder_reorders() -> None:
    st = run(LinkFaults(delay_s=0.01, jitter_s=0.005)).stats
    assert st.overtaken == 0  # jitter alone, order kept
    st = run(LinkFaults(delay_s=0.01, jitter_s=0.005, keep_order=False)).stats
    assert st.overtaken > 0.1 * N  # netem-style: jitter larger than the period reorders
    st = run(LinkFaults(reorder=0.05, reorder_delay_s=0.012)).stats
    # A held-back datagram (12 ms) is overtaken by the next ones (every 4 ms), unless the
    # next two are held too (then the third, due at the same instant, comes after it):
    # p² = 0.25 % of the held ones.
    assert within(st.reordered / N, 0.05, N)
    assert 0.99 * st.reordered <= st.overtaken <= st.reordered


def test_bandwidth_limit_and_queue_drops() -> None:
    size, rate = 100, 200_000.0  # 100 B + 28 B overhead every 4 ms = 256 kbit/s offered
    spec = LinkFaults(bandwidth_bps=rate, queue_bytes=2048)
    pipe = FaultPipe(spec, 7, "down")
    times = []
    n = 20_000
    for i in range(n):
        t = i * PERIOD
        pipe.push(t, bytes(size))
        times += [t for _ in pipe.pop_due(t)]
    st = pipe.stats
    duration = n * PERIOD
    carried_bps = st.delivered * (size + 28) * 8 / duration
    assert carried_bps <= rate * 1.001
    assert carried_bps > rate * 0.98  # the link is kept busy: the queue is never empty
    assert st.lost_queue > 0 and st.lost_queue + st.delivered + pipe.pending == n
    # Under the limit nothing is dropped and the delay is the serialisation time.
    st = run(LinkFaults(bandwidth_bps=1e6), size=100).stats
    assert st.lost_queue == 0
    assert abs(st.as_dict()["delay_mean_s"] - 128 * 8 / 1e6) < 1e-9


def test_outages_are_scheduled_from_the_first_datagram() -> None:
    spec = LinkFaults(outages=(Outage(start_s=2.0, duration_s=1.0), Outage(5.0, 0.5)))
    pipe = FaultPipe(spec, 8, "up")
    t0 = 100.0
    lost_at = []
    for i in range(2000):
        t = t0 + i * PERIOD
        before = pipe.stats.lost_outage
        pipe.push(t, b"x")
        if pipe.stats.lost_outage > before:
            lost_at.append(t - t0)
    assert min(lost_at) >= 2.0 - 1e-9 and max(lost_at) < 5.5
    assert pipe.stats.lost_outage == round(1.0 / PERIOD) + round(0.5 / PERIOD)


def test_same_seed_same_fate_other_seed_other_fate() -> None:
    spec = LinkFaults(loss=0.2, duplicate=0.1, jitter_s=0.002, corrupt=0.05)

    def fates(seed: int) -> list[bytes]:
        return [d for d, _ in run(spec, n=3000, seed=seed).flush()] + [
            bytes(str(run(spec, n=3000, seed=seed).stats.as_dict()), "ascii")
        ]

    assert fates(1) == fates(1)
    assert fates(1) != fates(2)


def test_every_bundled_profile_loads() -> None:
    names = {p.stem for p in bundled_profiles()}
    assert {"clean", "outage", "loss_bernoulli", "corruption", "sensor_noise"} <= names
    for p in bundled_profiles():
        prof = load_profile(p)
        assert prof.name == p.stem and prof.description


def test_link_table_applies_to_both_directions_and_up_overrides() -> None:
    prof = profile_from_table({"link": {"loss": 0.1}, "up": {"loss": 0.3}}, "<t>")
    assert prof.up.loss == 0.3 and prof.down.loss == 0.1


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[link]\nloss = 1.5\n", "link.loss"),
        ("[up]\nlos = 0.1\n", "up.los"),
        ("[down.gilbert_elliott]\nr = 0\n", "down.gilbert_elliott.r"),
        ("[link]\njitter_dist = 'cauchy'\n", "link.jitter_dist"),
        ("[[sensor.faults]]\nkind = 'noise'\n", "sensor.faults.std"),
        ("[[sensor.faults]]\nkind = 'bias'\nchannels = ['roll']\noffset = 1\n", "channels"),
        ("[[plant.events]]\nparameter = 'motor1_efficiency'\nvalue = 1.5\n", "plant.events"),
        ("[[plant.events]]\nparameter = 'wings'\n", "plant.events[0].parameter"),
    ],
)
def test_bad_profile_names_the_field_and_file(tmp_path: Path, text: str, field: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_profile(p)
    assert field in exc.value.field and str(p) in str(exc.value)


def test_proxy_loss_rate_over_real_sockets() -> None:
    """Datagrams from a 'vehicle' socket through the proxy to a 'controller' socket and
    back: the counts that arrive match the configured loss in each direction."""
    prof = profile_from_table({"up": {"loss": 0.3}, "down": {"loss": 0.1}}, "<t>", "t")
    n = 4000

    async def main() -> tuple[int, int, dict[str, object]]:
        ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        ctl.bind(("127.0.0.1", 0))
        ctl.setblocking(False)
        veh = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        veh.bind(("127.0.0.1", 0))
        veh.setblocking(False)
        proxy = FaultProxy(prof, ("127.0.0.1", 0), ctl.getsockname())
        await proxy.start()
        vside = proxy.vehicle_ep.local
        got_ctl = got_veh = 0
        loop = asyncio.get_running_loop()
        for i in range(n):
            veh.sendto(i.to_bytes(4, "big"), vside)
            await asyncio.sleep(0)  # the proxy forwards
            while True:
                try:
                    data, addr = ctl.recvfrom(64)
                except BlockingIOError:
                    break
                got_ctl += 1
                ctl.sendto(data, addr)  # the controller answers each datagram
            await asyncio.sleep(0)
            while True:
                try:
                    veh.recvfrom(64)
                except BlockingIOError:
                    break
                got_veh += 1
        t_end = loop.time() + 0.3
        while loop.time() < t_end:
            await asyncio.sleep(0.01)
            for s, _ in ((ctl, 0), (veh, 1)):
                while True:
                    try:
                        data, addr = s.recvfrom(64)
                    except BlockingIOError:
                        break
                    if s is ctl:
                        got_ctl += 1
                        ctl.sendto(data, addr)
                    else:
                        got_veh += 1
        rep = proxy.report()
        proxy.close()
        ctl.close()
        veh.close()
        return got_ctl, got_veh, rep

    got_ctl, got_veh, rep = asyncio.run(main())
    down, up = rep["down"], rep["up"]
    assert isinstance(down, dict) and isinstance(up, dict)
    assert down["offered"] == n and got_ctl == down["delivered"]
    assert within(1 - got_ctl / n, 0.1, n)
    assert up["offered"] == got_ctl and got_veh == up["delivered"]
    assert within(1 - got_veh / got_ctl, 0.3, got_ctl)


def test_no_single_bit_error_is_ever_acted_on() -> None:
    """Every single-bit corruption of a telemetry datagram (ATTITUDE + LOCAL_POSITION_NED,
    what the controller decodes) and of a setpoint: the receiving codec returns only frames
    byte-identical to ones that were sent, and counts a reject whenever it drops one."""
    from quadmrac_offboard.common.codec import MavCodec
    from quadmrac_offboard.offboard.session import WANTED_MSGIDS

    veh, ctl = MavCodec(1, 1), MavCodec(1, 191)
    down = veh.pack(veh.mav.attitude_encode(1000, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03)) + veh.pack(
        veh.mav.local_position_ned_encode(1000, 0, 0, -1.0, 0, 0, 0.1)
    )
    up = ctl.pack(ctl.mav.set_actuator_control_target_encode(0, 0, 1, 1, [0.1] * 8))
    for data, wanted in ((down, WANTED_MSGIDS), (up, None)):
        originals = {bytes(f.raw) for f in MavCodec(9, 9).feed(data)}
        for bit in range(len(data) * 8):
            buf = bytearray(data)
            buf[bit >> 3] ^= 1 << (bit & 7)
            rx = MavCodec(9, 9)
            frames = rx.feed(bytes(buf), wanted)
            assert all(bytes(f.raw) in originals for f in frames), bit
            lost = len(originals) - len(frames)
            if lost:
                assert sum(rx.rejects.values()) + rx.skipped >= 1, bit
