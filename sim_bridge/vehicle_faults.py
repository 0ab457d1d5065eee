"""Sensor and plant faults of a fault profile, applied by the vehicle (no I/O).

Sensor faults change what the vehicle reports (its state estimate), never the true state;
plant faults change the physics mid-flight. Times are seconds since arming. Every random
draw comes from a generator seeded by (profile seed, flight number), so a flight replays
exactly; the faulted measurement is computed once per telemetry instant, so the messages
of one instant agree with each other.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from quadmrac_offboard.common.fault_profile import (
    CHANNELS,
    PlantEvent,
    PlantFaults,
    SensorFault,
    SensorFaults,
)

# Order of application: what the sensor saw (delayed), then additive errors, then a
# stuck channel overrides everything.
_ORDER = {"delay": 0, "bias": 1, "random_walk": 2, "noise": 3, "spikes": 4, "stuck": 5}


class VehicleFaults:
    def __init__(self, sensor: SensorFaults, plant: PlantFaults, seed: int) -> None:
        self.faults = sorted(
            (f for f in sensor.faults if f.kind != "dropout"), key=lambda f: _ORDER[f.kind]
        )
        self.masks = [self._mask(f) for f in self.faults]  # channels, per fault
        self.has_delay = any(f.kind == "delay" for f in self.faults)
        self.dropouts = [f for f in sensor.faults if f.kind == "dropout"]
        self.events = sorted(plant.events, key=lambda e: e.t_s)
        self.seed = seed
        self.counts: dict[str, int] = {}
        self.applied: list[dict[str, float | str]] = []
        self.on_arm(0)

    @property
    def empty(self) -> bool:
        return not (self.faults or self.dropouts or self.events)

    def on_arm(self, flight: int) -> None:
        """A new flight: faults restart, their random stream too."""
        self.rng = np.random.Generator(np.random.PCG64([self.seed, 0x5E45, flight]))
        self.walk = np.zeros((len(self.faults), 8))
        self.stuck: dict[int, np.ndarray] = {}
        self.history: deque[tuple[float, np.ndarray]] = deque()
        self.pending = list(self.events)
        self._key: int | None = None
        self._out = np.zeros(8)
        self._t_prev: float | None = None
        self._drop_key: int | None = None
        self._dropped = False

    @staticmethod
    def _active(f: SensorFault, t: float) -> bool:
        return t >= f.start_s and (f.duration_s == 0.0 or t < f.start_s + f.duration_s)

    @staticmethod
    def _mask(f: SensorFault) -> np.ndarray:
        m = np.zeros(8, dtype=bool)
        for c in f.channels:
            m[CHANNELS.index(c)] = True
        return m

    def _count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def measurement(self, key: int, t: float, meas: np.ndarray) -> np.ndarray:
        """The reported measurement at instant ``key`` (t s after arming; t < 0: not armed,
        no fault)."""
        if t < 0.0 or not self.faults:
            return meas
        if key == self._key:
            return self._out.copy()
        dt = 0.0 if self._t_prev is None else max(0.0, t - self._t_prev)
        self._t_prev = t
        out = meas.copy()
        if self.has_delay:
            self.history.append((t, meas.copy()))
        for i, f in enumerate(self.faults):
            if not self._active(f, t):
                if f.kind == "stuck":
                    self.stuck.pop(i, None)
                continue
            m = self.masks[i]
            if f.kind == "delay":
                old = self._delayed(t - f.delay_s)
                if old is not None:
                    out[m] = old[m]
                    self._count("delay")
            elif f.kind == "bias":
                out[m] += f.offset
                self._count("bias")
            elif f.kind == "random_walk":
                self.walk[i, m] += f.std * np.sqrt(dt) * self.rng.standard_normal(int(m.sum()))
                out[m] += self.walk[i, m]
                self._count("random_walk")
            elif f.kind == "noise":
                out[m] += f.std * self.rng.standard_normal(int(m.sum()))
                self._count("noise")
            elif f.kind == "spikes":
                hit = m & (self.rng.random(8) < f.probability)
                if hit.any():
                    sign = np.where(self.rng.random(8) < 0.5, -1.0, 1.0)
                    out[hit] += f.amplitude * sign[hit]
                    self.counts["spikes"] = self.counts.get("spikes", 0) + int(hit.sum())
            elif f.kind == "stuck":
                if i not in self.stuck:
                    self.stuck[i] = out.copy()
                out[m] = self.stuck[i][m]
                self._count("stuck")
        self._key = key
        self._out = out
        return out.copy()

    def _delayed(self, t_want: float) -> np.ndarray | None:
        """The newest measurement taken at or before t_want (older ones are dropped)."""
        h = self.history
        while len(h) >= 2 and h[1][0] <= t_want + 1e-9:
            h.popleft()
        if h and h[0][0] <= t_want + 1e-9:
            return h[0][1]
        return None

    def dropped(self, key: int, t: float) -> bool:
        """Whether the state telemetry of instant ``key`` is lost (estimator dropout)."""
        if t < 0.0 or not self.dropouts:
            return False
        if key != self._drop_key:
            self._drop_key = key
            self._dropped = any(
                self._active(f, t) and (f.probability >= 1.0 or self.rng.random() < f.probability)
                for f in self.dropouts
            )
            if self._dropped:
                self._count("dropout")
        return self._dropped

    def events_due(self, t: float) -> list[PlantEvent]:
        """Plant events whose time has come (each fires once per flight)."""
        due = [e for e in self.pending if e.t_s <= t + 1e-9]
        if due:
            self.pending = [e for e in self.pending if e.t_s > t + 1e-9]
        return due

    def report(self) -> dict[str, object]:
        return {"sensor_samples_faulted": dict(self.counts), "plant_events": self.applied}
