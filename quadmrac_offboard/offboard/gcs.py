"""The controller as a MAVLink component a ground station can watch and tune in flight:
the side channel of a flight, apart from the vehicle link.

Parameters (the controller's own component, ``offboard.compid``, 191 by default):

| name | type | range | meaning |
|---|---|---|---|
| MRAC_LAW | INT32 | 0-6 | update law: 0 mrac, 1 sigma, 2 emod, 3 deadzone, |
| | | | 4 smooth_deadzone, 5 projection, 6 none |
| MRAC_SIGMA | REAL32 | 0-10 | σ of σ-mod and e-mod |
| MRAC_GAMMA_R/P/Y | REAL32 | 0-1e6 | adaptation gain Γ per axis |

A change applies at the next control step; a value out of range, of the wrong type or not
finite is refused with a STATUSTEXT, and PARAM_VALUE echoes the value held either way.
One rule spans parameters: Θ̂ is integrated with explicit Euler at the control period h,
and σ-mod's leakage -Γσ Θ̂ is unstable there once Γσh > 2 (found by setting σ = 0.5 with
Γ ≈ 9500 at 250 Hz: the vehicle flipped). So with the sigma law, Γσh must stay ≤ 1
(monotone decay); a change that breaks it is refused. e-mod's leakage scales with ‖e‖
and is not checked. With ``mrac.leakage = "implicit"`` (demo.toml) the leakage step is
stable for any Γσh and the rule is not applied.

With an axis on the extended law (``mrac.structure``, docs/extended_mrac.md) its adaptation
gains are parameters too (axis suffix R, P or Y):

| name | type | range | meaning |
|---|---|---|---|
| MRAC_XKA_R | REAL32 | 0-1e6 | gain of ΔKx0 (angle feedback) |
| MRAC_XKV_R | REAL32 | 0-1e6 | gain of ΔKx1 (rate feedback) |
| MRAC_XKF_R | REAL32 | 0-1e6 | gain of ΔKr (feedforward) |
| MRAC_XBD_R | REAL32 | 0-1e6 | gain of the bias d̂ |

and the explicit-leakage rule covers them: with the sigma law, every gain of Θ̂ and of the
extended estimates must keep Γσh ≤ 1.

Diagnostics, at ``offboard.diagnostics_hz`` of vehicle time while flying:
NAMED_VALUE_FLOAT ``e_roll``/``e_pitch``/``e_yaw`` (angle error to the reference model,
rad), ``th_roll``/``th_pitch``/``th_yaw`` (Θ̂) and ``enc1_roll``/``enc1_pitch``/
``enc1_yaw`` (‖e‖ / c1: above 1 the error is outside Theorem 1's ultimate bound), and one
DEBUG_FLOAT_ARRAY (array_id 1, name ``MRAC``) with e, ‖e‖, Θ̂, c1 and ‖e‖/c1 per axis in
that order (15 floats). With an extended axis, also NAMED_VALUE_FLOAT ``kx_<axis>``,
``kv_<axis>``, ``kr_<axis>`` and ``d_<axis>`` (the gains flown K̂x0, K̂x1, K̂r and the bias
d̂ of each extended axis) and a DEBUG_FLOAT_ARRAY (array_id 2, name ``MRACX``) with K̂x0,
K̂x1, K̂r, Θ̂, d̂ per axis (15 floats; an axis on the paper's law has its fixed gains and
d̂ = 0 there).
"""

from __future__ import annotations

import math
from typing import Any

from quadmrac_offboard.common.params import INT32, REAL32, ParamReply, ParamServer, ParamTable
from quadmrac_offboard.control.controller import MracController
from quadmrac_offboard.control.design import Bounds
from quadmrac_offboard.control.laws import LAW_CODES, LAW_NAMES
from quadmrac_offboard.control.layout import (
    AXES,
    D_E0,
    D_ENORM,
    D_THETA,
    N_DA,
    P_G_BIAS,
    P_G_KR,
    P_G_KX0,
    P_G_KX1,
    P_LEAK_IMPLICIT,
)

PARAM_MSGS = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")
MAV_TYPE_GCS = 6
GAMMA_NAMES = ("MRAC_GAMMA_R", "MRAC_GAMMA_P", "MRAC_GAMMA_Y")
DEBUG_ARRAY_ID = 1
# The extended law's gains: (parameter stem, doc) in the order of set_extended_gamma.
EXT_GAMMA_STEMS = (
    ("MRAC_XKA_", "extended: gain of dKx0 (angle)"),
    ("MRAC_XKV_", "extended: gain of dKx1 (rate)"),
    ("MRAC_XKF_", "extended: gain of dKr (feedforward)"),
    ("MRAC_XBD_", "extended: gain of the bias"),
)
AXIS_SUFFIX = ("R", "P", "Y")
EXT_DEBUG_ARRAY_ID = 2
EXT_NAMES = ("kx_", "kv_", "kr_", "d_")  # NAMED_VALUE_FLOAT prefixes: K̂x0, K̂x1, K̂r, d̂


def ext_gamma_names(axis: int) -> tuple[str, str, str, str]:
    """The four extended-gain parameter names of an axis."""
    sfx = AXIS_SUFFIX[axis]
    a, b, c, d = (stem + sfx for stem, _ in EXT_GAMMA_STEMS)
    return a, b, c, d


class GcsLink:
    """Parameter server and diagnostics for one controller; no I/O."""

    def __init__(
        self,
        ctrl: MracController,
        mav: Any,
        law: str,
        sigma: float,
        gamma: tuple[float, ...],
        bounds: dict[str, Bounds],
        period_s: float,
        rate_hz: float = 0.0,
        allowed: tuple[int, ...] = (),
    ) -> None:
        self.ctrl = ctrl
        # Who may PARAM_SET: the configured systems, else the first ground station heard
        # (a heartbeat of MAV_TYPE_GCS, or its first parameter message). Reading is open.
        self.allowed: set[int] | None = set(allowed) if allowed else None
        self.refused_sets = 0
        self.rate_hz = rate_hz  # diagnostics rate (vehicle time)
        self.next_diag_vt = 0.0
        # Whether a ground station would receive the diagnostics: the app clears it while
        # it has heard none (it drops what nobody gets), so they are not built for nobody
        # (ten messages at 10 Hz were a tenth of the flight's per-period work).
        self.listening = True
        # For ground stations, not the vehicle: parameter replies, STATUSTEXT about them,
        # and the diagnostics. The link sends these to the ground stations it has heard.
        self.outbox: list[Any] = []
        self.period_s = period_s
        self.h_s = period_s  # the step actually taken (the telemetry interval); session sets it
        self.mav = mav
        self.bounds = bounds
        self.changes: list[tuple[str, float]] = []
        t = ParamTable(on_change=self._changed, check=self._check)
        t.add("MRAC_LAW", INT32, LAW_CODES[law], 0, max(LAW_NAMES), "update law (see docs)")
        t.add("MRAC_SIGMA", REAL32, sigma, 0.0, 10.0, "sigma of sigma-mod and e-mod")
        for name, g in zip(GAMMA_NAMES, gamma, strict=True):
            t.add(name, REAL32, g, 0.0, 1e6, "adaptation gain")
        # The extended axes' gains, only where an axis has the extended law (a paper-law
        # flight serves the same five parameters as before).
        self.extended = ctrl.extended_axes
        for i in range(3):
            if self.extended[i]:
                cols = (P_G_KX0, P_G_KX1, P_G_KR, P_G_BIAS)
                names = ext_gamma_names(i)
                for name, (_, doc), col in zip(names, EXT_GAMMA_STEMS, cols, strict=True):
                    t.add(name, REAL32, float(ctrl.axp[i, col]), 0.0, 1e6, doc)
        self.table = t
        self.server = ParamServer(t, mav)

    def _check(self, name: str, value: float) -> str | None:
        t = self.table
        v = {p.name: p.value for p in t.all()}
        v[name] = value
        if LAW_NAMES.get(int(v["MRAC_LAW"])) != "sigma" or self.ctrl.axp[0, P_LEAK_IMPLICIT]:
            return None
        gains = [n for n in GAMMA_NAMES]
        gains += [n for i in range(3) if self.extended[i] for n in ext_gamma_names(i)]
        g = max(v[n] for n in gains)
        stiff = g * v["MRAC_SIGMA"] * max(self.period_s, self.h_s)
        if stiff > 1.0:
            return f"{name}: sigma-mod G*s*h = {stiff:.3g} > 1 (unstable)"
        return None

    def _changed(self, name: str, value: float) -> None:
        t = self.table
        self.ctrl.set_law(
            LAW_NAMES[int(t.value("MRAC_LAW"))],
            sigma=t.value("MRAC_SIGMA"),
            gamma=(t.value(GAMMA_NAMES[0]), t.value(GAMMA_NAMES[1]), t.value(GAMMA_NAMES[2])),
        )
        for i in range(3):
            if self.extended[i]:
                a, b, c, d = (t.value(n) for n in ext_gamma_names(i))
                self.ctrl.set_extended_gamma(i, (a, b, c, d))
        self.changes.append((name, value))

    def handle(self, kind: str, m: Any) -> ParamReply:
        if kind == "PARAM_REQUEST_LIST":
            return self.server.request_list()
        if kind == "PARAM_REQUEST_READ":
            return self.server.request_read(m)
        return self.server.set(m)

    def saw_heartbeat(self, f: Any) -> None:
        """A heartbeat from a peer other than the vehicle: the first ground station heard
        may set parameters when no --gcs-allow was given."""
        if self.allowed is None and int(f.msg.type) == MAV_TYPE_GCS:
            self.allowed = {f.sysid}

    def on_param_message(
        self, kind: str, m: Any, ids: tuple[int, int], source: int = 0
    ) -> list[tuple[str, float]]:
        """A parameter-protocol message from system ``source``: answered into
        :attr:`outbox` when addressed to ``ids`` (our sysid, compid) or broadcast; a
        PARAM_SET from a system not allowed is refused; returns the changes made."""
        if m.target_system not in (0, ids[0]) or m.target_component not in (0, ids[1]):
            return []
        if kind == "PARAM_SET":
            if self.allowed is None:
                self.allowed = {source}
            if source not in self.allowed:
                self.refused_sets += 1
                who = ", ".join(str(a) for a in sorted(self.allowed))
                text = f"PARAM_SET from {source} refused: only {who}"
                self.outbox.append(self.mav.statustext_encode(4, text.encode()[:50]))
                return []
        r = self.handle(kind, m)
        self.outbox.extend(r.messages)
        if r.statustext is not None:
            self.outbox.append(self.mav.statustext_encode(4, r.statustext.encode()[:50]))
        changes, self.changes = self.changes, []
        return changes

    def diagnostics_due(self, vt: float) -> None:
        """Queue the diagnostics when vehicle time ``vt`` has reached their next instant."""
        if self.rate_hz > 0 and vt >= self.next_diag_vt - 1e-9:
            if self.listening:
                self.outbox.extend(self.diagnostics(round(vt * 1000)))
            self.next_diag_vt = vt + 1.0 / self.rate_hz

    def diagnostics(self, t_ms: int) -> list[Any]:
        d = self.ctrl.diag
        e = [float(d[i * N_DA + D_E0]) for i in range(3)]
        en = [float(d[i * N_DA + D_ENORM]) for i in range(3)]
        th = [float(d[i * N_DA + D_THETA]) for i in range(3)]
        c1 = [self.bounds[ax].c1 for ax in AXES]
        ratio = [en[i] / c1[i] if c1[i] > 0 else 0.0 for i in range(3)]
        out = []
        for i, ax in enumerate(AXES):
            for prefix, v in (("e_", e[i]), ("th_", th[i]), ("enc1_", ratio[i])):
                out.append(self.mav.named_value_float_encode(t_ms, (prefix + ax).encode(), _f(v)))
        data = [_f(v) for v in (*e, *en, *th, *c1, *ratio)] + [0.0] * (58 - 15)
        out.append(self.mav.debug_float_array_encode(t_ms * 1000, b"MRAC", DEBUG_ARRAY_ID, data))
        if any(self.extended):
            out += self._extended_diagnostics(t_ms)
        return out

    def _extended_diagnostics(self, t_ms: int) -> list[Any]:
        """The extended law's estimates: K̂x0, K̂x1, K̂r, d̂ by name per extended axis, and
        all five of every axis in one array."""
        g = self.ctrl.extended_gains()
        out = []
        for i, ax in enumerate(AXES):
            if not self.extended[i]:
                continue
            for prefix, v in zip(EXT_NAMES, (g[i, 0], g[i, 1], g[i, 2], g[i, 4]), strict=True):
                out.append(
                    self.mav.named_value_float_encode(t_ms, (prefix + ax).encode(), _f(float(v)))
                )
        data = [_f(float(v)) for v in g.reshape(-1)] + [0.0] * (58 - g.size)
        out.append(
            self.mav.debug_float_array_encode(t_ms * 1000, b"MRACX", EXT_DEBUG_ARRAY_ID, data)
        )
        return out


def _f(v: float) -> float:
    return v if math.isfinite(v) else 0.0  # never NaN on the wire
