"""Plant uncertainty: the true vehicle against the nominal one the controller is designed for.

A config's ``[plant]`` is both what the controller's matching gains and Θ are designed from
and what is flown; changing it changes both. ``uncertainty.*`` fields change only the
flown vehicle: its mass and inertia as relative errors of the nominal values, and the
rotors' efficiency (a damaged rotor makes η ϖ² of its thrust and torque, which the mixing
does not know). The batch runner writes them into the plant vector the kernel integrates;
the virtual-clock flight gets them as the fault profile's plant events at t = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadmrac_offboard.common.config import PlantConfig
from quadmrac_offboard.common.configfile import param
from quadmrac_offboard.common.errors import ConfigError
from quadmrac_offboard.common.fault_profile import PlantEvent


@dataclass(frozen=True)
class Uncertainty:
    """The flown vehicle's departures from the nominal ``[plant]`` (errors are relative:
    true = nominal x (1 + error))."""

    mass: float = param(0.0, doc="relative error of the true mass", gt=-1, le=10)
    inertia: float = param(0.0, doc="relative error of Jx, Jy and Jz together", gt=-1, le=10)
    jx: float = param(0.0, doc="relative error of Jx (on top of inertia)", gt=-1, le=10)
    jy: float = param(0.0, doc="relative error of Jy (on top of inertia)", gt=-1, le=10)
    jz: float = param(0.0, doc="relative error of Jz (on top of inertia)", gt=-1, le=10)
    efficiency: float = param(1.0, doc="efficiency η of every rotor (1: nominal)", gt=0, le=1)
    motor1_efficiency: float = param(1.0, doc="η of rotor 1 (times efficiency)", gt=0, le=1)
    motor2_efficiency: float = param(1.0, doc="η of rotor 2 (times efficiency)", gt=0, le=1)
    motor3_efficiency: float = param(1.0, doc="η of rotor 3 (times efficiency)", gt=0, le=1)
    motor4_efficiency: float = param(1.0, doc="η of rotor 4 (times efficiency)", gt=0, le=1)

    @property
    def nominal(self) -> bool:
        return self == Uncertainty()

    def true_values(self, plant: PlantConfig) -> dict[str, float]:
        """The flown vehicle's parameters that differ from the nominal ones, by the names of
        fault profiles' plant events (mass_kg, jx_kgm2, ..., motorN_efficiency)."""
        out: dict[str, float] = {}
        if self.mass:
            out["mass_kg"] = plant.mass_kg * (1.0 + self.mass)
        for ax, own in (("x", self.jx), ("y", self.jy), ("z", self.jz)):
            factor = (1.0 + self.inertia) * (1.0 + own)
            if factor != 1.0:
                out[f"j{ax}_kgm2"] = getattr(plant, f"j{ax}_kgm2") * factor
        for i, own in enumerate(
            (
                self.motor1_efficiency,
                self.motor2_efficiency,
                self.motor3_efficiency,
                self.motor4_efficiency,
            )
        ):
            eta = self.efficiency * own
            if eta != 1.0:
                out[f"motor{i + 1}_efficiency"] = eta
        return out

    def apply_to_vector(self, pl: np.ndarray, plant: PlantConfig, where: str) -> np.ndarray:
        """A copy of the plant parameter vector ``pl`` (sim_bridge.dynamics PL_*) of the
        nominal ``plant`` with the true values written in."""
        from sim_bridge.dynamics import (
            MODEL_DECENTRALIZED,
            PL_ETA1,
            PL_JX,
            PL_JY,
            PL_JZ,
            PL_MASS,
            PL_MODEL,
            refresh_derived,
        )

        index = {"mass_kg": PL_MASS, "jx_kgm2": PL_JX, "jy_kgm2": PL_JY, "jz_kgm2": PL_JZ}
        index.update({f"motor{i + 1}_efficiency": PL_ETA1 + i for i in range(4)})
        out = pl.copy()
        for name, value in self.true_values(plant).items():
            if name.endswith("_efficiency") and out[PL_MODEL] == MODEL_DECENTRALIZED:
                raise ConfigError(
                    where,
                    "uncertainty.efficiency",
                    "the decentralized plant model (18)-(20) has no rotors",
                )
            out[index[name]] = value
        refresh_derived(out)
        return out

    def plant_events(self, plant: PlantConfig) -> tuple[PlantEvent, ...]:
        """The same as plant events at arming (t = 0), for the virtual-clock flight."""
        return tuple(
            PlantEvent(t_s=0.0, parameter=k, value=v) for k, v in self.true_values(plant).items()
        )
