"""The controller's output as MAVLink setpoints, for one vehicle and one output kind.

- ``actuator``: SET_ACTUATOR_CONTROL_TARGET group 0 (τx, τy, τz normalised, thrust 0..1);
  PX4 ≤ 1.13 and this project's simulator.
- ``rates``: SET_ATTITUDE_TARGET with type_mask 128 (attitude ignored), body rates from
  the MRAC's Euler-rate commands at the measured attitude, and the altitude PID's thrust.
- ``attitude``: SET_ATTITUDE_TARGET with type_mask 7 (rates ignored), the reference
  models' attitude and the thrust.
No I/O: messages are built with the caller's pymavlink encoder.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quadmrac_offboard.common.config import ExperimentConfig
from quadmrac_offboard.offboard import signals

# SET_ATTITUDE_TARGET type_mask (MAVLink ATTITUDE_TARGET_TYPEMASK).
IGNORE_RATES = 1 | 2 | 4  # attitude + thrust
IGNORE_ATTITUDE = 128  # body rates + thrust
LEVEL_Q = [1.0, 0.0, 0.0, 0.0]


class SetpointEncoder:
    """Setpoints of an output kind (default ``cfg.offboard.output``) for the vehicle
    ``target`` (sysid, compid)."""

    def __init__(
        self,
        cfg: ExperimentConfig,
        mav: Any,
        target: tuple[int, int],
        output: str | None = None,
    ) -> None:
        self.output = cfg.offboard.output if output is None else output
        self.rate_limit = cfg.offboard.rate_limit_rad_s
        self.torque_max = cfg.vehicle.torque_max
        self.thrust_max = cfg.vehicle.thrust_max_n
        self.hover_n = cfg.plant.mass_kg * cfg.plant.g_mps2
        self.mav = mav
        self.target = target
        self.kind = signals.OUT_CODES[self.output]
        self.limits = signals.limits_row(self.torque_max, self.thrust_max, self.rate_limit)
        self._fields = np.empty(8)
        self.type_mask = IGNORE_ATTITUDE if self.output == "rates" else IGNORE_RATES

    def neutral(self) -> Any:
        """A setpoint that asks for nothing (keeps the stream alive, moves no motor)."""
        ts, tc = self.target
        if self.output == "actuator":
            return self.mav.set_actuator_control_target_encode(0, 0, ts, tc, [0.0] * 8)
        if self.output == "rates":
            return self.mav.set_attitude_target_encode(
                0, ts, tc, IGNORE_ATTITUDE, LEVEL_Q, 0, 0, 0, 0
            )
        return self.mav.set_attitude_target_encode(
            0, ts, tc, IGNORE_RATES, LEVEL_Q, 0.0, 0.0, 0.0, 0.0
        )

    def from_u(self, u: np.ndarray, t_ms: int, meas: np.ndarray, diag: np.ndarray) -> Any:
        """The controller's output [F, τx, τy, τz] (rates: Euler-rate commands in the τ
        slots) at measurement ``meas``, with the step's diagnostics ``diag``."""
        f = self._fields
        signals.setpoint_fields(self.kind, u, meas, diag, self.limits, f)
        return self.message(f.tolist(), t_ms)

    def message(self, v: list[float], t_ms: int) -> Any:
        """The setpoint message of the eight fields ``v`` (signals.setpoint_fields)."""
        ts, tc = self.target
        if self.output == "actuator":
            return self.mav.set_actuator_control_target_encode(t_ms * 1000, 0, ts, tc, v)
        return self.mav.set_attitude_target_encode(
            t_ms, ts, tc, self.type_mask, v[:4], v[4], v[5], v[6], v[7]
        )

    def level_hover(self, t_ms: int) -> Any:
        """Weight-balancing thrust and a level attitude (zero torques on the actuator
        output): what is sent while the controller is not flying the vehicle itself."""
        if self.output == "actuator":
            c = signals.actuator_controls(
                np.array([self.hover_n, 0.0, 0.0, 0.0]), self.torque_max, self.thrust_max
            )
            ts, tc = self.target
            return self.mav.set_actuator_control_target_encode(t_ms * 1000, 0, ts, tc, c)
        thrust = signals.normalised_thrust(self.hover_n, self.thrust_max)
        ts, tc = self.target
        return self.mav.set_attitude_target_encode(
            t_ms, ts, tc, IGNORE_RATES, LEVEL_Q, 0, 0, 0, thrust
        )
