"""The sweep spec: a TOML file, checked field by field before anything runs.

::

    [sweep]
    name = "noise x gamma"          # default: the file's stem
    config = "demo.toml"            # the base config: beside the spec, or a bundled name
    runner = "batch"                # batch (the compiled kernel) or virtual (the flight on
                                    # the virtual clock: link faults, the real session)
    seeds = 4                       # run seeds per point: N (1..N) or a list [3, 7]
    seed = 1                        # seed of the Latin hypercube

    [fixed]                         # set at every point
    "run.duration_s" = 30.0

    [grid]                          # every combination of these
    "mrac.law" = ["emod", "sigma"]
    "sensor.angle_std_rad" = [0.0, 0.04, 0.08]
    "mrac.law,mrac.gamma*" = [["mrac", 0.2], ["emod", 1.0]]   # linked: one axis, two fields

    [random]                        # a Latin hypercube of `samples` points (per grid point)
    samples = 16
    "mrac.sigma" = { low = 0.001, high = 1.0, log = true }
    "uncertainty.inertia" = { low = -0.3, high = 0.3 }

Instead of one top-level [grid]/[random], ``[[block]]`` tables (each with a ``name`` and
its own fixed/grid/random) make a sweep the union of several designs; a top-level
[fixed] then applies to every block. Field paths: :mod:`quadmrac_offboard.sweep.fields`.
An unknown key, a bad value or a bad path raises a ConfigError naming the file and the
field (the command line prints it on one line).
"""

from __future__ import annotations

import dataclasses
import fnmatch
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from quadmrac_offboard.common.config import bundled_config_path, resolve_config
from quadmrac_offboard.common.configfile import from_mapping, param, read_toml
from quadmrac_offboard.common.errors import ConfigError
from quadmrac_offboard.sweep.fields import FieldPath, parse_field

RunnerName = Literal["batch", "virtual"]
MAX_RUNS = 2_000_000


@dataclass(frozen=True)
class SweepSettings:
    """The [sweep] table."""

    name: str = param("", doc="sweep name (default: the spec file's stem)")
    description: str = param("", doc="one line for reports")
    config: str = param(
        "paper.toml", doc="base experiment config: a file relative to the spec, or a bundled name"
    )
    profile: str = param(
        "",
        doc="virtual runner: base fault profile (a file relative to the spec or a bundled "
        "name; empty: no faults)",
    )
    runner: RunnerName = param(
        "batch",
        doc="batch: the compiled kernel (no link faults); virtual: the flight on the "
        "virtual clock (vehicle logic, session, codec, fault pipes)",
    )
    seeds: tuple[int, ...] = param(
        (), doc="run seeds of every point; a number N means 1..N (empty: the config's)", ge=0
    )
    seed: int = param(1, doc="seed of the Latin hypercube sampler", ge=0)
    chunk_runs: int = param(0, doc="runs per task (0: sized from the runs' length)", ge=0)
    true_error_period_s: float = param(
        0.02,
        unit="s",
        doc="batch runner: the true tracking error is the rms over samples this far apart "
        "(a whole number of run.dt_s; 0: not computed, NaN)",
        ge=0,
    )


@dataclass(frozen=True)
class Distribution:
    """How one random axis is drawn from its stratum u in [0, 1)."""

    low: float = 0.0
    high: float = 1.0
    log: bool = False
    integer: bool = False
    choices: tuple[Any, ...] = ()

    def value(self, u: float) -> Any:
        if self.choices:
            return self.choices[min(int(u * len(self.choices)), len(self.choices) - 1)]
        if self.log:
            v = math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        else:
            v = self.low + u * (self.high - self.low)
        return round(v) if self.integer else v


@dataclass(frozen=True)
class GridAxis:
    """One grid axis: its field(s) (several: linked) and the values, a tuple per step."""

    fields: tuple[FieldPath, ...]
    values: tuple[tuple[Any, ...], ...]


@dataclass(frozen=True)
class RandomAxis:
    field: FieldPath
    dist: Distribution


@dataclass(frozen=True)
class Block:
    name: str
    fixed: tuple[tuple[FieldPath, Any], ...]
    grid: tuple[GridAxis, ...]
    random: tuple[RandomAxis, ...]
    samples: int

    @property
    def n_points(self) -> int:
        n = 1
        for ax in self.grid:
            n *= len(ax.values)
        return n * (self.samples if self.random else 1)


@dataclass(frozen=True)
class SweepSpec:
    path: str  # the spec file (errors name it)
    text: str  # its TOML, copied into the output directory
    settings: SweepSettings
    seeds: tuple[int, ...]  # resolved (the config's run.seed when the spec gives none)
    blocks: tuple[Block, ...]
    config_path: Path
    profile_path: Path | None

    @property
    def name(self) -> str:
        return self.settings.name

    @property
    def n_runs(self) -> int:
        return sum(b.n_points for b in self.blocks) * len(self.seeds)


def resolve_spec(text: str | Path) -> Path:
    """A spec the user named: the file, else a bundled spec (configs/sweeps/NAME.toml)."""
    p = Path(text)
    if p.is_file():
        return p
    if p.parent == Path("."):
        for name in (p.name, p.name + ".toml"):
            b = bundled_config_path("sweeps") / name
            if b.is_file():
                return b
    known = ", ".join(sorted(q.stem for q in bundled_config_path("sweeps").glob("*.toml")))
    raise ConfigError(str(p), "--spec", f"no such file, and no bundled spec of that name ({known})")


def _beside(spec: Path, name: str, what: str, kind: str) -> Path:
    """A config or profile a spec names: beside the spec, else bundled; the error names
    the spec and its key."""
    p = spec.parent / name
    if p.is_file():
        return p
    try:
        if kind == "profile":
            from quadmrac_offboard.common.fault_profile import resolve_profile

            return resolve_profile(name, what)
        return resolve_config(name, what)
    except ConfigError as exc:
        raise ConfigError(str(spec), what, f"{name!r}: {exc.message}") from None


def _fixed(table: Any, spec: str, where: str) -> tuple[tuple[FieldPath, Any], ...]:
    if not isinstance(table, dict):
        raise ConfigError(spec, where, "must be a table of field = value")
    return tuple((parse_field(k, spec, f"{where}.{k}"), v) for k, v in table.items())


def _grid(table: Any, spec: str, where: str) -> tuple[GridAxis, ...]:
    if not isinstance(table, dict):
        raise ConfigError(spec, where, "must be a table of field = [values]")
    axes: list[GridAxis] = []
    seen: set[str] = set()
    for key, values in table.items():
        at = f"{where}.{key}"
        names = [k.strip() for k in key.split(",")]
        fields = tuple(parse_field(k, spec, at) for k in names)
        for f in fields:
            if f.text in seen:
                raise ConfigError(spec, at, f"{f.text} is on two grid axes")
            seen.add(f.text)
        if not isinstance(values, list) or not values:
            raise ConfigError(spec, at, "must be a non-empty array of values")
        steps: list[tuple[Any, ...]] = []
        if len(fields) == 1 and fields[0].is_profile_choice:
            steps = [(v,) for v in _expand_profiles(values, spec, at)]
        elif len(fields) == 1:
            steps = [(v,) for v in values]
        else:
            for i, v in enumerate(values):
                if not isinstance(v, list) or len(v) != len(fields):
                    raise ConfigError(
                        spec, f"{at}[{i}]", f"a linked axis takes arrays of {len(fields)} values"
                    )
                steps.append(tuple(v))
        axes.append(GridAxis(fields, tuple(steps)))
    return tuple(axes)


def _expand_profiles(values: list[Any], spec: str, where: str) -> list[Any]:
    """faults.profile values: a pattern with * or ? stands for the bundled profiles whose
    names match it, in name order (``"*"``: every bundled profile)."""
    from quadmrac_offboard.common.fault_profile import bundled_profiles

    out: list[Any] = []
    for v in values:
        if isinstance(v, str) and any(c in v for c in "*?["):
            names = [q.stem for q in bundled_profiles() if fnmatch.fnmatchcase(q.stem, v)]
            if not names:
                raise ConfigError(spec, where, f"{v!r} matches no bundled profile")
            out += names
        else:
            out.append(v)
    return out


def _number(v: Any, spec: str, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(spec, where, f"must be a finite number, got {v!r}")
    return float(v)


def _random(table: Any, spec: str, where: str) -> tuple[tuple[RandomAxis, ...], int]:
    if not isinstance(table, dict):
        raise ConfigError(spec, where, "must be a table: samples = N and field = {low, high}")
    rest = dict(table)
    n = rest.pop("samples", None)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ConfigError(spec, f"{where}.samples", f"must be an integer >= 1, got {n!r}")
    if not rest:
        raise ConfigError(spec, where, "names no field to draw")
    axes: list[RandomAxis] = []
    for key, d in rest.items():
        at = f"{where}.{key}"
        field = parse_field(key, spec, at)
        if not isinstance(d, dict):
            raise ConfigError(spec, at, "must be a table {low, high[, log, integer]} or {choices}")
        unknown = set(d) - {"low", "high", "log", "integer", "choices"}
        if unknown:
            raise ConfigError(spec, f"{at}.{sorted(unknown)[0]}", "unknown key (low, high, ...)")
        if "choices" in d:
            ch = d["choices"]
            if not isinstance(ch, list) or not ch or len(d) > 1:
                raise ConfigError(spec, at, "choices must be a non-empty array, alone")
            axes.append(RandomAxis(field, Distribution(choices=tuple(ch))))
            continue
        if "low" not in d or "high" not in d:
            raise ConfigError(spec, at, "needs low and high")
        lo, hi = _number(d["low"], spec, f"{at}.low"), _number(d["high"], spec, f"{at}.high")
        if not lo < hi:
            raise ConfigError(spec, at, f"low must be < high, got {lo:g} and {hi:g}")
        log, integer = d.get("log", False), d.get("integer", False)
        if not isinstance(log, bool) or not isinstance(integer, bool):
            raise ConfigError(spec, at, "log and integer must be true or false")
        if log and lo <= 0:
            raise ConfigError(spec, f"{at}.low", "must be > 0 with log = true")
        axes.append(RandomAxis(field, Distribution(lo, hi, log, integer)))
    return tuple(axes), n


def _block(
    table: dict[str, Any], spec: str, where: str, name: str, common: tuple[Any, ...]
) -> Block:
    unknown = set(table) - {"name", "fixed", "grid", "random"}
    if unknown:
        raise ConfigError(
            spec, f"{where}{sorted(unknown)[0]}", "unknown key (known: name, fixed, grid, random)"
        )
    fixed = common + _fixed(table.get("fixed", {}), spec, f"{where}fixed")
    grid = _grid(table.get("grid", {}), spec, f"{where}grid")
    rnd: tuple[RandomAxis, ...] = ()
    n = 0
    if "random" in table:
        rnd, n = _random(table["random"], spec, f"{where}random")
    on_grid = {f.text for ax in grid for f in ax.fields}
    for ra in rnd:
        if ra.field.text in on_grid:
            raise ConfigError(spec, f"{where}random.{ra.field.text}", "is also a grid axis")
    bname = table.get("name", name)
    if not isinstance(bname, str) or not bname:
        raise ConfigError(spec, f"{where}name", "must be a non-empty string")
    return Block(bname, fixed, grid, rnd, n)


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep spec (not yet its points: :func:`plan.make_plan` builds and
    validates every point's config)."""
    p = Path(path)
    spec = str(p)
    table = read_toml(p)
    unknown = set(table) - {"sweep", "fixed", "grid", "random", "block"}
    if unknown:
        raise ConfigError(
            spec, sorted(unknown)[0], "unknown table (known: sweep, fixed, grid, random, block)"
        )
    st = dict(table.get("sweep", {}))
    seeds_raw = st.get("seeds")
    if isinstance(seeds_raw, int) and not isinstance(seeds_raw, bool):
        if seeds_raw < 1:
            raise ConfigError(
                spec, "sweep.seeds", f"must be >= 1 (a count) or an array, got {seeds_raw}"
            )
        st["seeds"] = list(range(1, seeds_raw + 1))
    settings = from_mapping(SweepSettings, st, spec, prefix="sweep")
    if not settings.name:
        settings = dataclasses.replace(settings, name=p.stem)
    if len(set(settings.seeds)) != len(settings.seeds):
        raise ConfigError(spec, "sweep.seeds", "lists a seed twice")
    config_path = _beside(p, settings.config, "sweep.config", "config")
    profile_path = None
    if settings.profile:
        if settings.runner != "virtual":
            raise ConfigError(spec, "sweep.profile", 'a fault profile needs runner = "virtual"')
        profile_path = _beside(p, settings.profile, "sweep.profile", "profile")
    common = _fixed(table.get("fixed", {}), spec, "fixed")
    blocks_raw = table.get("block")
    blocks: tuple[Block, ...]
    if blocks_raw is None:
        blocks = (
            _block(
                {k: table[k] for k in ("grid", "random") if k in table}, spec, "", "main", common
            ),
        )
    else:
        if not isinstance(blocks_raw, list) or not blocks_raw:
            raise ConfigError(spec, "block", "must be an array of tables ([[block]])")
        for k in ("grid", "random"):
            if k in table:
                raise ConfigError(spec, k, "with [[block]] tables, put grid and random in a block")
        blocks = tuple(
            _block(b, spec, f"block[{i}].", f"block{i}", common)
            if isinstance(b, dict)
            else _bad_block(spec, i)
            for i, b in enumerate(blocks_raw)
        )
        names = [b.name for b in blocks]
        if len(set(names)) != len(names):
            raise ConfigError(spec, "block.name", "two blocks share a name")
    if settings.runner == "batch":
        for b in blocks:
            for f in _all_fields(b):
                if f.space == "faults":
                    raise ConfigError(
                        spec,
                        f.text,
                        'fault-profile fields need runner = "virtual" (the batch kernel '
                        "flies no link or sensor faults; plant errors: uncertainty.*)",
                    )
    seeds = settings.seeds
    if not seeds:
        from quadmrac_offboard.common.config import load_config

        seeds = (load_config(config_path).run.seed,)
    out = SweepSpec(spec, p.read_text(), settings, seeds, blocks, config_path, profile_path)
    if out.n_runs > MAX_RUNS:
        raise ConfigError(spec, "sweep", f"{out.n_runs} runs: more than {MAX_RUNS} in one sweep")
    return out


def _bad_block(spec: str, i: int) -> Block:
    raise ConfigError(spec, f"block[{i}]", "must be a table")


def _all_fields(b: Block) -> list[FieldPath]:
    return (
        [f for f, _ in b.fixed]
        + [f for ax in b.grid for f in ax.fields]
        + [r.field for r in b.random]
    )


def block_fields(b: Block) -> list[FieldPath]:
    """Every field a block sets (fixed, grid, random), in that order."""
    return _all_fields(b)
