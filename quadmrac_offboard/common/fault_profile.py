"""Fault profiles: configs/faults/*.toml as frozen dataclasses, checked field by field.

A profile has a link part (``[link]`` for both directions, ``[up]`` controller -> vehicle
and ``[down]`` vehicle -> controller overriding it key by key), a sensor part and a plant
part (applied by the simulator), and the fault suite's expectation. Link times are seconds
since the first datagram the link carried; sensor and plant times are seconds since the
vehicle armed (the flight's t = 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from quadmrac_offboard.common.configfile import from_mapping, merge, param, read_toml
from quadmrac_offboard.common.errors import ConfigError

CHANNELS = ("phi", "phi_rate", "theta", "theta_rate", "psi", "psi_rate", "z", "vz")
SensorKind = Literal["noise", "bias", "random_walk", "spikes", "stuck", "dropout", "delay"]
PLANT_PARAMS = (
    "mass_kg",
    "jx_kgm2",
    "jy_kgm2",
    "jz_kgm2",
    "motor1_efficiency",
    "motor2_efficiency",
    "motor3_efficiency",
    "motor4_efficiency",
)


@dataclass(frozen=True)
class GilbertElliott:
    """Two-state burst loss per datagram: Good -> Bad with p, Bad -> Good with r; a datagram
    is lost with 1-h in Bad and 1-k in Good. Off while p = 0."""

    p: float = param(0.0, doc="P(Good -> Bad) per datagram", ge=0, le=1)
    r: float = param(1.0, doc="P(Bad -> Good) per datagram", gt=0, le=1)
    loss_bad: float = param(1.0, doc="1 - h: loss probability in Bad", ge=0, le=1)
    loss_good: float = param(0.0, doc="1 - k: loss probability in Good", ge=0, le=1)

    def stationary_loss(self) -> float:
        """Long-run loss rate: πB (1-h) + πG (1-k), πB = p / (p + r)."""
        if self.p <= 0.0:
            return 0.0
        pb = self.p / (self.p + self.r)
        return pb * self.loss_bad + (1.0 - pb) * self.loss_good


@dataclass(frozen=True)
class Outage:
    """Nothing passes from start_s for duration_s (seconds since the link's first datagram)."""

    start_s: float = param(0.0, unit="s", doc="outage start", ge=0)
    duration_s: float = param(1.0, unit="s", doc="outage length", gt=0)


@dataclass(frozen=True)
class LinkFaults:
    """One direction of the link; stages applied in this order, as netem does: outage,
    loss (Bernoulli, then Gilbert-Elliott), duplication, corruption, bandwidth queue,
    delay + jitter, reordering."""

    loss: float = param(0.0, doc="Bernoulli loss probability per datagram", ge=0, le=1)
    gilbert_elliott: GilbertElliott = field(default_factory=GilbertElliott)
    delay_s: float = param(0.0, unit="s", doc="constant one-way delay", ge=0, le=10)
    jitter_s: float = param(0.0, unit="s", doc="jitter scale (see jitter_dist)", ge=0, le=10)
    jitter_dist: Literal["normal", "uniform", "exponential"] = param(
        "normal",
        doc="normal: N(0, jitter_s) clipped at zero total delay; uniform: ±jitter_s; "
        "exponential: one-sided with mean jitter_s",
    )
    keep_order: bool = param(
        True, doc="jitter never reorders (only `reorder` does); false: netem's behaviour"
    )
    reorder: float = param(0.0, doc="probability a datagram is held back", ge=0, le=1)
    reorder_delay_s: float = param(
        0.012, unit="s", doc="extra delay of a held-back datagram (later ones overtake it)", gt=0
    )
    duplicate: float = param(0.0, doc="probability a datagram is sent twice", ge=0, le=1)
    corrupt: float = param(0.0, doc="probability a datagram gets bit errors", ge=0, le=1)
    corrupt_bits: int = param(1, doc="bits flipped in a corrupted datagram", ge=1, le=64)
    bandwidth_bps: float = param(0.0, unit="bit/s", doc="link rate (0: unlimited)", ge=0)
    overhead_bytes: int = param(28, unit="B", doc="per-datagram overhead (IP + UDP)", ge=0)
    queue_bytes: int = param(8192, unit="B", doc="bandwidth queue; tail drop past it", ge=1)
    outages: tuple[Outage, ...] = param((), doc="scheduled outages")

    @property
    def active(self) -> bool:
        return self != LinkFaults()


@dataclass(frozen=True)
class SensorFault:
    """One sensor fault on the vehicle's state estimate (what its telemetry reports)."""

    kind: SensorKind = param("noise", doc="fault kind")
    channels: tuple[str, ...] = param(
        ("phi", "theta", "psi"), doc=f"channels affected, of {list(CHANNELS)}", choices=CHANNELS
    )
    start_s: float = param(0.0, unit="s", doc="onset, seconds since arming", ge=0)
    duration_s: float = param(0.0, unit="s", doc="length (0: to the end of the flight)", ge=0)
    std: float = param(0.0, doc="noise: std; random_walk: std per √s (channel units)", ge=0)
    offset: float = param(0.0, doc="bias: constant added (channel units)")
    amplitude: float = param(0.0, doc="spikes: size of an outlier (± at random)", ge=0)
    probability: float = param(
        1.0, doc="spikes: per sample and channel; dropout: per telemetry instant", ge=0, le=1
    )
    delay_s: float = param(0.0, unit="s", doc="delay: age of the reported measurement", ge=0)

    def validate(self, path: str) -> None:
        need = {"noise": "std", "random_walk": "std", "spikes": "amplitude", "delay": "delay_s"}
        key = need.get(self.kind)
        if key is not None and not getattr(self, key) > 0:
            raise ConfigError(path, f"sensor.faults.{key}", f"must be > 0 for kind {self.kind}")
        if self.kind == "bias" and self.offset == 0:
            raise ConfigError(path, "sensor.faults.offset", "must be non-zero for kind bias")


@dataclass(frozen=True)
class SensorFaults:
    faults: tuple[SensorFault, ...] = param((), doc="sensor faults")


@dataclass(frozen=True)
class PlantEvent:
    """A physical parameter set to ``value`` at t_s after arming (mid-flight changes)."""

    t_s: float = param(0.0, unit="s", doc="when, seconds since arming", ge=0)
    parameter: str = param("mass_kg", doc=f"one of {list(PLANT_PARAMS)}", choices=PLANT_PARAMS)
    value: float = param(1.0, doc="new value (kg, kg·m², or efficiency 0-1)", gt=0)

    def validate(self, path: str) -> None:
        if self.parameter.endswith("_efficiency") and self.value > 1.0:
            raise ConfigError(path, "plant.events.value", "an efficiency must be <= 1")


@dataclass(frozen=True)
class PlantFaults:
    events: tuple[PlantEvent, ...] = param((), doc="parameter changes in flight")


@dataclass(frozen=True)
class Expectation:
    """What the fault suite asserts of a closed-loop flight under this profile."""

    tracking_factor: float = param(
        2.0, doc="e_rms may grow to this times the clean run's (per axis)", gt=0
    )
    tracking_floor_rad: float = param(
        0.01, unit="rad", doc="... or to this much above it, whichever is larger", ge=0
    )
    link_losses: int = param(0, doc="telemetry losses the controller must detect", ge=0)
    failsafe: bool = param(False, doc="the vehicle's offboard failsafe must fire")
    why: str = param("", doc="the reason for these bounds (kept with the profile)")


@dataclass(frozen=True)
class FaultProfile:
    name: str = param("", doc="profile name (default: the file's stem)")
    description: str = param("", doc="one line for reports")
    seed: int = param(1, doc="seed of every random fault source", ge=0)
    up: LinkFaults = field(default_factory=LinkFaults)
    down: LinkFaults = field(default_factory=LinkFaults)
    sensor: SensorFaults = field(default_factory=SensorFaults)
    plant: PlantFaults = field(default_factory=PlantFaults)
    expect: Expectation = field(default_factory=Expectation)

    @property
    def has_link_faults(self) -> bool:
        return self.up.active or self.down.active

    @property
    def has_vehicle_faults(self) -> bool:
        return bool(self.sensor.faults or self.plant.events)


def profile_from_table(table: dict[str, Any], path: str, name: str = "") -> FaultProfile:
    """Build a profile from a parsed TOML table; errors name the field and ``path``."""
    table = dict(table)
    link = table.pop("link", {})
    if not isinstance(link, dict):
        raise ConfigError(path, "link", "must be a table")
    from_mapping(LinkFaults, link, path, prefix="link")  # errors under the user's own name
    for d in ("up", "down"):
        own = table.get(d, {})
        if not isinstance(own, dict):
            raise ConfigError(path, d, "must be a table")
        table[d] = merge(link, own)
    table.setdefault("name", name)
    return from_mapping(FaultProfile, table, path)


def load_profile(path: str | Path) -> FaultProfile:
    p = Path(path)
    return profile_from_table(read_toml(p), str(p), p.stem)


def resolve_profile(text: str | Path, what: str = "--faults") -> Path:
    """A fault profile the user named: the file if it exists, else the bundled profile of
    that name (``motor_loss`` or ``motor_loss.toml``); else a ConfigError naming both."""
    from quadmrac_offboard.common.config import bundled_config_path

    p = Path(text)
    if p.is_file():
        return p
    if p.parent == Path("."):
        for name in (p.name, p.name + ".toml"):
            b = bundled_config_path("faults") / name
            if b.is_file():
                return b
    names = ", ".join(q.stem for q in bundled_profiles())
    raise ConfigError(str(p), what, f"no such file, and no bundled profile of that name ({names})")


def bundled_profiles() -> list[Path]:
    """configs/faults/*.toml (or the installed copy), sorted by name."""
    from quadmrac_offboard.common.config import bundled_config_path

    return sorted(bundled_config_path("faults").glob("*.toml"))
