"""From a spec to its plan: every point built and validated, the runs and their chunks.

Every point's config is built here, on the machine that starts the sweep, before any task
is sent: a value out of range at one point fails at once with a one-line error naming the
spec, the field and the point. A config is rebuilt only in the sections a point touches,
and each distinct section once (a 1000-point grid builds a few dozen sections).

The plan's digest (SHA-256 of the base config, the base profile and every point's
assignments, seeds, runner and chunks) tells a re-run into the same output directory
whether it continues this sweep.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadmrac_offboard.common.config import ExperimentConfig, load_config
from quadmrac_offboard.common.configfile import from_mapping, to_mapping
from quadmrac_offboard.common.errors import ConfigError, QuadmracError
from quadmrac_offboard.common.fault_profile import FaultProfile, load_profile
from quadmrac_offboard.sweep.chunks import ChunkTask, RunTask, chunk_ranges, chunk_size
from quadmrac_offboard.sweep.fields import set_value
from quadmrac_offboard.sweep.sampling import Assignments, block_points
from quadmrac_offboard.sweep.spec import SweepSpec, _beside
from quadmrac_offboard.sweep.uncertainty import Uncertainty

PLAN_FORMAT = 1
_SECTION_TYPES = typing.get_type_hints(ExperimentConfig)


@dataclass(frozen=True)
class Point:
    index: int
    block: str
    values: dict[str, Any]  # column (field path as written) -> value as given
    cfg: ExperimentConfig
    uncertainty: Uncertainty
    profile: FaultProfile | None


def _key(m: Any) -> str:
    return json.dumps(m, sort_keys=True, default=repr)


class PointBuilder:
    """Builds points on one base config (and base profile), memoising sections."""

    def __init__(self, spec: SweepSpec) -> None:
        self.spec = spec
        self.base = load_config(spec.config_path)
        self.base_map = to_mapping(self.base)
        self.base_profile: FaultProfile | None = None
        if spec.settings.runner == "virtual":
            self.base_profile = (
                load_profile(spec.profile_path) if spec.profile_path else FaultProfile(name="none")
            )
        self._sections: dict[tuple[str, str], Any] = {}
        self._unc: dict[str, Uncertainty] = {}
        self._profiles: dict[str, FaultProfile] = {}

    def _profile(self, name: Any, where: str) -> FaultProfile:
        if not isinstance(name, str) or not name:
            raise ConfigError(
                self.spec.path, where, f"faults.profile: a profile name, got {name!r}"
            )
        if name not in self._profiles:
            self._profiles[name] = load_profile(
                _beside(Path(self.spec.path), name, "faults.profile", "profile")
            )
        return self._profiles[name]

    def build(
        self, assignments: Assignments, where: str
    ) -> tuple[ExperimentConfig, Uncertainty, FaultProfile | None]:
        spec = self.spec.path
        sections: dict[str, Any] = {}
        unc_map: dict[str, Any] | None = None
        prof: FaultProfile | None = self.base_profile
        for field, value in assignments:  # the base profile first: fields then refine it
            if field.is_profile_choice:
                prof = self._profile(value, f"{field.text} ({where})")
        prof_map: dict[str, Any] | None = None
        for field, value in assignments:
            try:
                if field.space == "config":
                    sec = str(field.keys[0])
                    if sec not in sections:
                        sections[sec] = copy.deepcopy(self.base_map[sec])
                    set_value(sections[sec], field.keys[1:], value, field)
                elif field.space == "uncertainty":
                    if unc_map is None:
                        unc_map = to_mapping(Uncertainty())
                    set_value(unc_map, field.keys, value, field)
                elif field.space == "faults" and not field.is_profile_choice:
                    if prof_map is None:
                        assert prof is not None
                        prof_map = to_mapping(prof)
                    if field.keys[0] == "link":
                        for d in ("up", "down"):
                            set_value(prof_map, (d, *field.keys[1:]), value, field)
                    else:
                        set_value(prof_map, field.keys, value, field)
            except ValueError as exc:
                raise ConfigError(spec, field.text, f"{exc} ({where})") from None
        try:
            new = {s: self._section(s, m) for s, m in sections.items()}
            cfg = dataclasses.replace(self.base, **new) if new else self.base
            unc = Uncertainty()
            if unc_map is not None:
                k = _key(unc_map)
                if k not in self._unc:
                    self._unc[k] = from_mapping(Uncertainty, unc_map, spec, prefix="uncertainty")
                unc = self._unc[k]
            if prof_map is not None:
                prof = from_mapping(FaultProfile, prof_map, spec, prefix="faults")
        except ConfigError as exc:
            raise ConfigError(spec, exc.field, f"{exc.message} ({where})") from None
        return cfg, unc, prof

    def _section(self, name: str, m: dict[str, Any]) -> Any:
        k = (name, _key(m))
        if k not in self._sections:
            self._sections[k] = from_mapping(_SECTION_TYPES[name], m, self.spec.path, prefix=name)
        return self._sections[k]


def _where(block: str, assignments: Assignments) -> str:
    shown = ", ".join(f"{f.text}={v!r}" for f, v in assignments[-4:])
    return f"block {block!r}, point {shown}" if shown else f"block {block!r}"


def _column_type(values: list[Any]) -> str:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return "bool"
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return "int64"
    if present and all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return "float64"
    if present and all(isinstance(v, str) for v in present):
        return "string"
    return "json"  # arrays, tables, mixed: stored as JSON text


@dataclass
class Plan:
    spec: SweepSpec
    points: list[Point]
    seeds: tuple[int, ...]
    chunks: list[tuple[int, int]]
    field_columns: dict[str, str]  # column -> type (bool, int64, float64, string, json)
    digest: str

    @property
    def runner(self) -> str:
        return self.spec.settings.runner

    @property
    def n_runs(self) -> int:
        return len(self.points) * len(self.seeds)

    def run_ref(self, run: int) -> tuple[Point, int, int]:
        """(point, seed, seed index) of a run number."""
        k = run % len(self.seeds)
        return self.points[run // len(self.seeds)], self.seeds[k], k

    def task(self, chunk: int) -> ChunkTask:
        a, b = self.chunks[chunk]
        runs = []
        for run in range(a, b):
            p, seed, k = self.run_ref(run)
            runs.append(RunTask(run, p.index, seed, k, p.cfg, p.uncertainty, p.profile))
        return ChunkTask(
            chunk,
            self.runner,
            tuple(runs),
            self.spec.settings.true_error_period_s,
            f"{self.digest}-{chunk}",
        )

    def simulated_s(self, chunk: int | None = None) -> float:
        """Simulated seconds of one chunk (or of the whole sweep)."""
        rng = range(self.n_runs) if chunk is None else range(*self.chunks[chunk])
        return sum(self.run_ref(r)[0].cfg.run.duration_s for r in rng)


def true_error_steps(period_s: float, dt_s: float) -> int:
    """Physics steps between true-error samples (0: not a whole number of steps)."""
    n = round(period_s / dt_s)
    return n if n >= 1 and abs(n * dt_s - period_s) <= 1e-9 * max(1.0, period_s) else 0


def _check_batch(
    cfg: ExperimentConfig,
    unc: Uncertainty,
    designs: dict[Any, Any],
    spec: str,
    where: str,
    period: float,
) -> None:
    """What the batch kernel would refuse (timing that is no whole number of steps, CSV
    commands, rotor faults on a plant without rotors), found now rather than on a worker."""
    from quadmrac_offboard.experiments.simulate import prepare

    if cfg.command.csv:
        raise ConfigError(spec, "command.csv", f"the batch runner takes no CSV commands ({where})")
    try:
        ri = prepare(cfg, designs)
    except (ValueError, QuadmracError) as exc:
        raise ConfigError(spec, "run", f"{exc} ({where})") from None
    if period > 0 and true_error_steps(period, cfg.run.dt_s) == 0:
        raise ConfigError(
            spec,
            "sweep.true_error_period_s",
            f"{period:g} s is not a whole number of run.dt_s = {cfg.run.dt_s:g} s ({where})",
        )
    if not unc.nominal:
        unc.apply_to_vector(ri.pl, cfg.plant, spec)


def make_plan(spec: SweepSpec) -> Plan:
    """Build and check every point of ``spec``; chunk its runs."""
    builder = PointBuilder(spec)
    points: list[Point] = []
    digest_points: list[Any] = []
    checked: set[tuple[int, ...]] = set()
    designs: dict[Any, Any] = {}
    for bi, block in enumerate(spec.blocks):
        for assignments in block_points(block, spec.settings.seed, bi):
            where = _where(block.name, assignments)
            cfg, unc, prof = builder.build(assignments, where)
            if spec.settings.runner == "batch":
                k = (*(id(getattr(cfg, s)) for s in _SECTION_TYPES), id(unc))
                if k not in checked:
                    _check_batch(
                        cfg, unc, designs, spec.path, where, spec.settings.true_error_period_s
                    )
                    checked.add(k)
            values: dict[str, Any] = {}
            for f, v in assignments:
                values[f.text] = v
            points.append(Point(len(points), block.name, values, cfg, unc, prof))
            digest_points.append(
                [
                    block.name,
                    [[f.text, v] for f, v in assignments],
                    None if prof is None else to_mapping(prof),
                ]
            )
    if not points:
        raise ConfigError(spec.path, "sweep", "has no points")
    columns: dict[str, list[Any]] = {}
    for p in points:
        for c in p.values:
            columns.setdefault(c, [])
    for p in points:
        for c, col in columns.items():
            col.append(p.values.get(c))
    field_columns = {c: _column_type(v) for c, v in columns.items()}
    n_runs = len(points) * len(spec.seeds)
    steps = sum(p.cfg.run.duration_s / p.cfg.run.dt_s for p in points) / len(points)
    size = chunk_size(spec.settings.runner, n_runs, steps, spec.settings.chunk_runs)
    chunks = chunk_ranges(n_runs, size)
    doc = {
        "format": PLAN_FORMAT,
        "runner": spec.settings.runner,
        "seeds": list(spec.seeds),
        "chunks": chunks,
        "true_error_period_s": spec.settings.true_error_period_s,
        "base": builder.base_map,
        "profile": None if builder.base_profile is None else to_mapping(builder.base_profile),
        "points": digest_points,
    }
    digest = hashlib.sha256(_key(doc).encode()).hexdigest()
    return Plan(spec, points, spec.seeds, chunks, field_columns, digest)
