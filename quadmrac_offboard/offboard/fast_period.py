"""The in-flight path: a period of a steady flight in one compiled call
(offboard/period_kernel.py) and a few lines of bookkeeping, instead of the codec's decode,
the session's dispatch, the step, the encoder's message and the codec's packer one Python
call after another. No I/O: the adapter (offboard/app.py) sends and logs what it returns.

The session says when its state is one the kernel covers (FlightSession.in_steady_flight);
the kernel says, per datagram, whether the datagram is (else it changes nothing and the
adapter hands the datagram to the general path). Behaviour is the general path's: the same
frames on the wire, tlog records, trace, score and summary (tests/test_fast_period.py).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from quadmrac_offboard.common.jit import entry_for
from quadmrac_offboard.offboard import period_kernel as pk
from quadmrac_offboard.offboard.session import (
    HEARTBEAT_PERIOD_S,
    TIME_JUMP_S,
    WANTED_MSGIDS,
    FlightSession,
)
from quadmrac_offboard.offboard.signals import N_LIMITS


class FastPeriod:
    """The kernel's arrays for one session; :meth:`run` per datagram."""

    def __init__(self, session: FlightSession, clock: np.ndarray | None = None):
        """``clock``: the tlog's anchored clock's state (common/tlog.py: AnchoredClock.st)
        if the flight writes one: the kernel then writes the tlog's records."""
        self.s = session
        o = session.o
        fs = self.fs = session.row  # the session's scalars are its slots F_VT ... F_VZ_UP
        fs[pk.F_TLOG] = 1.0 if clock is not None else 0.0
        self.clk = clock if clock is not None else np.zeros(4, dtype=np.int64)
        self.tl = np.zeros(pk.TL_MAX, dtype=np.uint8)
        self._tl = self.tl.data  # a memoryview: its slices are what the tlog appends
        self.records: memoryview = self._tl[:0]  # the last datagram's tlog records
        self.n_records = 0
        self.last_stamp = 0
        fs[pk.F_DURATION] = session.duration_s
        fs[pk.F_DT_MIN], fs[pk.F_DT_MAX] = o.dt_min_s, o.dt_max_s
        fs[pk.F_HB_PERIOD], fs[pk.F_TIME_JUMP] = HEARTBEAT_PERIOD_S, TIME_JUMP_S
        fs[pk.F_SYSID], fs[pk.F_COMPID] = o.sysid, o.compid
        self.wanted = np.zeros(max(WANTED_MSGIDS) + 1, dtype=np.uint8)
        self.wanted[list(WANTED_MSGIDS)] = 1
        self.scratch = np.zeros(64, dtype=np.uint8)
        self.out = np.zeros(pk.FRAME_MAX, dtype=np.uint8)
        self.spans = np.zeros(2 * pk.MAX_SPANS, dtype=np.int64)
        self.fields = np.zeros(8)
        # what the arrays were taken from (kept: compared by identity)
        self._from: tuple[object, ...] = (None, None, None, None)
        self._args: tuple[np.ndarray, ...] = ()
        self._call: Callable[..., int] = pk.fly_period
        self.rx = 0  # the last datagram's frames decoded, and skipped
        self.skipped = 0
        self.t = 0.0  # the flight's time at the last step
        self.taken = 0  # datagrams this path handled
        # what run() leaves to finish(): the datagram's wall time (None: nothing left) and
        # the answer's size
        self._wall: float | None = None
        self._size = 0
        # Compiled (or loaded from numba's cache) now, not at the flight's first steady
        # period: a lockstep vehicle waiting that long for its setpoint advances without
        # it (vehicle.lockstep_idle_s), and a real-time one flies on a stale setpoint.
        self._bind(session.record.next_row[0], warm=True)

    def _bind(self, block: np.ndarray, warm: bool = False) -> None:
        """The arrays of the session's controller, record and encoder (taken again when
        any of them is replaced: a new design, a new trace block). ``warm``: before the
        vehicle is known, only to have the kernel compiled for these arrays' types."""
        s = self.s
        ctrl, rec, enc = s.ctrl, s.record, s.encoder
        fs = self.fs
        if enc is not None:
            fs[pk.F_TARGET_SYS], fs[pk.F_TARGET_COMP] = enc.target
            fs[pk.F_KIND] = enc.kind
            fs[pk.F_MASK] = enc.type_mask
        else:
            assert warm
        limits = enc.limits if enc is not None else np.zeros(N_LIMITS)
        fs[pk.F_SUP_AFTER] = rec.sup_after_s
        self._args = (
            s.commands.cp,
            s.r4,
            ctrl.axp,
            ctrl.alt,
            ctrl.state,
            ctrl._meas,
            ctrl._cmd,
            ctrl.u,
            ctrl.diag,
            rec.metrics,
            rec.theta_ideal,
            block,
            limits,
            self.fields,
            self.scratch,
            self.spans,
            self.out,
            s.flight_rate.st,
            s.flight_rate.ring,
            self.clk,
            self.tl,
        )
        self._from = (ctrl, rec, enc, block)
        self._call = entry_for(pk.fly_period, (b"", self.wanted, fs, *self._args))
        if warm:
            self._from = (None, None, None, None)  # bound for real at the first period

    def run(self, data: bytes, wall: float, seq: int) -> int:
        """One datagram of the steady flight: pk.BAIL (nothing changed: the general path's
        to handle), or the size of the answer in :attr:`out` (0: none). Unless BAIL, the
        adapter then calls :meth:`finish` (once the answer, if any, has gone)."""
        if self._wall is not None:  # (the adapter calls finish(); in case it did not)
            self.finish()
        if type(data) is not bytes:  # the entry point is compiled for bytes
            data = bytes(data)
        s = self.s
        rec = s.record
        block, row = rec.next_row
        ctrl, rec0, enc, block0 = self._from
        if s.ctrl is not ctrl or rec is not rec0 or s.encoder is not enc or block is not block0:
            self._bind(block)
        fs = self.fs
        fs[pk.F_ROW] = row
        fs[pk.F_SEQ] = seq
        size = self._call(data, self.wanted, fs, *self._args)
        if size != pk.BAIL:
            self._wall = wall
            self._size = size
        return size

    def finish(self) -> None:
        """The rest of what :meth:`run` took: the counts, the tlog's records, and the
        session's bookkeeping of the step (FlightSession.stepped: the trace row counted, a
        full block of it written out, the diagnostics due). None of it is in the answer,
        so the adapter calls this once the answer has gone: a trace block (512 rows as
        CSV, about 1.7 ms) then no longer delays a setpoint, and in lockstep the vehicle
        steps while this runs."""
        wall = self._wall
        if wall is None:
            return
        self._wall = None
        s = self.s
        self.taken += 1
        v = self.fs.tolist()
        self.rx = int(v[pk.F_RX])
        self.skipped = int(v[pk.F_SKIPPED])
        if v[pk.F_ALT]:  # the kernel wrote z_up and vz_up in the session's row
            s.altitude_source = "LOCAL_POSITION_NED"
        self.n_records = n = int(v[pk.F_TL_RECORDS]) if v[pk.F_TLOG] else 0
        if n:
            self.records = self._tl[: int(v[pk.F_TL_BYTES])]
            self.last_stamp = int(v[pk.F_TL_STAMP])
        if self._size:
            self.t = v[pk.F_T]
            s.stepped(wall, v[pk.F_VT], v[pk.F_DT], self.fields, int(v[pk.F_T_MS]))
