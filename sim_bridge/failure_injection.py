"""MAV_CMD_INJECT_FAILURE (420) mapped onto the vehicle's own sensor and plant faults.

PX4 (v1.14+): ``src/modules/mavlink/mavlink_receiver.cpp`` refuses the command with DENIED
unless SYS_FAILURE_EN = 1, else publishes it; the simulator modules
(``src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp``, the sensor_*_sim
modules) answer ACCEPTED for the combinations they implement and UNSUPPORTED otherwise;
the health checks then clear the sensor's SYS_STATUS health bit and the failsafes follow.
Here each supported (unit, type) becomes one of the fault kinds of
:mod:`sim_bridge.vehicle_faults` on the reported state, a cleared health bit, or a rotor
efficiency (a plant fault); FAILURE_TYPE_OK clears what the unit had. Times are seconds
since boot, so a failure injected on the ground is in force when the vehicle arms.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from quadmrac_offboard.common.fault_profile import (
    PlantFaults,
    SensorFault,
    SensorFaults,
)
from sim_bridge import telemetry as tm
from sim_bridge.vehicle_faults import VehicleFaults

# FAILURE_UNIT and FAILURE_TYPE (MAVLink common.xml).
GYRO, ACCEL, MAG, BARO, GPS = 0, 1, 2, 3, 4
BATTERY, MOTOR, SERVO, AVOIDANCE, RC_SIGNAL, MAVLINK_SIGNAL = 100, 101, 102, 103, 104, 105
OK, OFF, STUCK, GARBAGE, WRONG, SLOW, DELAYED, INTERMITTENT = range(8)
UNIT_NAMES = {GYRO: "gyro", ACCEL: "accel", MAG: "mag", BARO: "baro", GPS: "gps",
              MOTOR: "motor", MAVLINK_SIGNAL: "mavlink"}  # fmt: skip
TYPE_NAMES = ("ok", "off", "stuck", "garbage", "wrong", "slow", "delayed", "intermittent")
HEALTH_BIT = {GYRO: tm.GYRO, ACCEL: tm.ACCEL, MAG: tm.MAG, BARO: tm.BARO, GPS: tm.GPS}
# The measured channels (fault_profile.CHANNELS) each sensor feeds in the estimate.
CHANNELS = {
    GYRO: ("phi_rate", "theta_rate", "psi_rate"),
    ACCEL: ("vz",),
    MAG: ("psi",),
    BARO: ("z",),
}
# What a sensor's STUCK / GARBAGE / WRONG / DELAYED / INTERMITTENT does to its channels.
GARBAGE_STD = 1.0  # channel units (rad/s, rad, m, m/s): readings that mean nothing
WRONG_OFFSET = 0.2  # a plausible but false reading
DELAY_S = 0.3
INTERMITTENT_P = 0.5  # share of telemetry instants lost
# Motor types: the rotor's thrust efficiency (1 = nominal).
MOTOR_EFFICIENCY = {OK: 1.0, OFF: 0.0, SLOW: 0.5, WRONG: 0.75}


@dataclass
class Injected:
    """Failures in force; the autopilot asks it what to report and applies motor changes."""

    seed: int
    unhealthy: int = 0  # SYS_STATUS health bits cleared
    gps_off: bool = False
    estimator_off: bool = False  # gyro or accel off: no attitude estimate, state streams stop
    mavlink_off: bool = False  # the vehicle sends nothing
    faults: dict[int, SensorFault] = field(default_factory=dict)  # per unit
    motors: dict[int, float] = field(default_factory=dict)  # rotor index -> efficiency
    _vf: VehicleFaults | None = None

    def inject(self, unit: int, kind: int, instance: int, now_s: float) -> bool:
        """Apply (unit, kind); False if this combination is not simulated (UNSUPPORTED)."""
        if unit == MOTOR:
            if kind not in MOTOR_EFFICIENCY or not 0 <= instance <= 4:
                return False
            for i in range(4) if instance == 0 else (instance - 1,):
                self.motors[i] = MOTOR_EFFICIENCY[kind]
            return True
        if unit == MAVLINK_SIGNAL:
            if kind not in (OK, OFF):
                return False
            self.mavlink_off = kind == OFF
            return True
        if unit not in HEALTH_BIT:
            return False
        if kind == OK:
            self.unhealthy &= ~HEALTH_BIT[unit]
            self.faults.pop(unit, None)
            if unit == GPS:
                self.gps_off = False
        elif kind == OFF:
            self.unhealthy |= HEALTH_BIT[unit]
            self.faults.pop(unit, None)
            if unit == GPS:
                self.gps_off = True
        else:
            fault = self._sensor_fault(unit, kind, now_s)
            if fault is None:
                return False
            self.faults[unit] = fault
        self.estimator_off = bool(self.unhealthy & (tm.GYRO | tm.ACCEL))
        self._rebuild()
        return True

    def _sensor_fault(self, unit: int, kind: int, now_s: float) -> SensorFault | None:
        ch = CHANNELS.get(unit)
        if ch is None:  # GPS: off/ok only (PX4 SITL v1.14's GPS failures)
            return None
        if kind == STUCK:
            return SensorFault(kind="stuck", channels=ch, start_s=now_s)
        if kind == GARBAGE:
            return SensorFault(kind="noise", channels=ch, start_s=now_s, std=GARBAGE_STD)
        if kind == WRONG:
            return SensorFault(kind="bias", channels=ch, start_s=now_s, offset=WRONG_OFFSET)
        if kind == DELAYED:
            return SensorFault(kind="delay", channels=ch, start_s=now_s, delay_s=DELAY_S)
        if kind == INTERMITTENT:
            return SensorFault(
                kind="dropout", channels=ch, start_s=now_s, probability=INTERMITTENT_P
            )
        return None  # SLOW: not simulated for sensors

    def _rebuild(self) -> None:
        faults = tuple(self.faults.values())
        self._vf = (
            VehicleFaults(SensorFaults(faults=faults), PlantFaults(), self.seed) if faults else None
        )

    @property
    def faults_engine(self) -> VehicleFaults | None:
        """The sensor faults as the profile machinery runs them (clock: s since boot)."""
        return self._vf
