"""Sweep specs without running them: field paths, the checks that name the file and the
field, grid products and linked axes, the seeded Latin hypercube, chunking, the digest,
and plant uncertainty."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from quadmrac_offboard.cli import main
from quadmrac_offboard.common.config import bundled_config_path, load_config
from quadmrac_offboard.common.errors import ConfigError
from quadmrac_offboard.sweep.chunks import MIN_CHUNKS, chunk_size
from quadmrac_offboard.sweep.fields import parse_field
from quadmrac_offboard.sweep.plan import make_plan
from quadmrac_offboard.sweep.sampling import latin_hypercube
from quadmrac_offboard.sweep.spec import load_spec
from quadmrac_offboard.sweep.uncertainty import Uncertainty

BASE = """
[sweep]
config = "paper.toml"
seeds = 2
[fixed]
"run.duration_s" = 1.0
"run.dt_s" = 0.001
"run.control_period_s" = 0.001
"""


def write(tmp: Path, body: str, name: str = "s.toml") -> Path:
    p = tmp / name
    p.write_text(textwrap.dedent(body))
    return p


def test_field_paths() -> None:
    f = parse_field("mrac.gamma[1]", "s", "grid")
    assert (f.space, f.keys, f.scale) == ("config", ("mrac", "gamma", 1), False)
    f = parse_field("mrac.gamma*", "s", "grid")
    assert f.scale and f.keys == ("mrac", "gamma")
    assert parse_field("faults.link.loss", "s", "g").keys == ("link", "loss")
    assert parse_field("faults.up.gilbert_elliott.p", "s", "g").space == "faults"
    assert parse_field("faults.sensor.faults[0].std", "s", "g").keys[-1] == "std"
    assert parse_field("uncertainty.inertia", "s", "g").space == "uncertainty"
    assert parse_field("tag.level", "s", "g").space == "tag"
    assert parse_field("faults.profile", "s", "g").is_profile_choice


@pytest.mark.parametrize(
    ("path", "says"),
    [
        ("mrac.sgima", "no field 'sgima'"),
        ("mracc.sigma", "a path starts with a config section"),
        ("mrac", "whole section"),
        ("mrac.law*", "'*' multiplies a number"),
        ("plant.mass_kg[0]", "not an array"),
        ("uncertainty.weight", "no field 'weight'"),
        ("faults.link.lose", "no field 'lose'"),
        ("mrac.sigma!", "not a field path"),
    ],
)
def test_bad_field_paths_name_the_file_and_the_key(path: str, says: str) -> None:
    with pytest.raises(ConfigError) as e:
        parse_field(path, "spec.toml", f"grid.{path}")
    msg = str(e.value)
    assert msg.startswith(f"spec.toml: grid.{path}: ") and says in msg and "\n" not in msg


@pytest.mark.parametrize(
    ("body", "field", "says"),
    [
        ('[sweep]\nrunner = "gpu"\n', "sweep.runner", "must be one of"),
        ("[sweep]\nseedz = 3\n", "sweep.seedz", "unknown key"),
        ("[sweep]\nseeds = 0\n", "sweep.seeds", "must be >= 1"),
        ("[sweep]\nseeds = [1, 1]\n", "sweep.seeds", "twice"),
        ("[gird]\n", "gird", "unknown table"),
        ('[grid]\n"mrac.sigma" = 0.1\n', "grid.mrac.sigma", "non-empty array"),
        (
            '[grid]\n"mrac.law,mrac.sigma" = [["emod"]]\n',
            "grid.mrac.law,mrac.sigma[0]",
            "arrays of 2",
        ),
        ('[random]\n"mrac.sigma" = {low = 0.1, high = 1}\n', "random.samples", "integer >= 1"),
        (
            '[random]\nsamples = 4\n"mrac.sigma" = {low = 1, high = 0.1}\n',
            "random.mrac.sigma",
            "low must be < high",
        ),
        (
            '[random]\nsamples = 4\n"mrac.sigma" = {low = 0, high = 1, log = true}\n',
            "random.mrac.sigma.low",
            "> 0 with log",
        ),
        ('[grid]\n"faults.link.loss" = [0.1]\n', "faults.link.loss", 'runner = "virtual"'),
        ('[sweep]\nconfig = "nope.toml"\n', "sweep.config", "no such file"),
    ],
)
def test_bad_specs_fail_on_one_line_naming_the_field(
    tmp_path: Path, body: str, field: str, says: str
) -> None:
    p = write(tmp_path, body)
    with pytest.raises(ConfigError) as e:
        make_plan(load_spec(p))
    msg = str(e.value)
    assert msg.startswith(f"{p}: {field}: ") and says in msg and "\n" not in msg, msg


def test_a_bad_value_at_one_point_names_the_field_and_the_point(tmp_path: Path) -> None:
    p = write(tmp_path, BASE + '[grid]\n"mrac.sigma" = [0.1, -1.0]\n')
    with pytest.raises(ConfigError) as e:
        make_plan(load_spec(p))
    msg = str(e.value)
    assert msg.startswith(f"{p}: mrac.sigma: must be >= 0") and "mrac.sigma=-1.0" in msg
    p = write(tmp_path, BASE + '[grid]\n"run.control_period_s" = [0.0025]\n')
    with pytest.raises(ConfigError, match=r"run\.control_period_s"):
        make_plan(load_spec(p))
    p = write(tmp_path, BASE + '[grid]\n"uncertainty.efficiency" = [1.5]\n')
    with pytest.raises(ConfigError, match=r"uncertainty\.efficiency: must be <= 1"):
        make_plan(load_spec(p))


def test_the_command_line_prints_one_line_and_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = write(tmp_path, BASE + '[grid]\n"mrac.sigmaa" = [0.1]\n')
    assert main(["sweep", "--spec", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"quadmrac sweep: error: {p}: grid.mrac.sigmaa: unknown field")
    assert "\n" not in err
    assert main(["sweep", "--out", str(tmp_path / "o")]) == 2  # no --spec
    assert main(["sweep", "--spec", "no_such_spec", "--out", str(tmp_path / "o")]) == 2


def test_grid_product_linked_axes_fixed_and_scale(tmp_path: Path) -> None:
    p = write(
        tmp_path,
        BASE
        + """
        [grid]
        "mrac.law,mrac.gamma*" = [["emod", 1.0], ["mrac", 0.2]]
        "sensor.angle_std_rad" = [0.0, 0.05, 0.1]
        "mrac.gamma[2]" = [100.0]
        """,
    )
    plan = make_plan(load_spec(p))
    assert len(plan.points) == 6 and plan.n_runs == 12 and plan.seeds == (1, 2)
    first, last = plan.points[0], plan.points[-1]
    assert first.values["mrac.law"] == "emod" and first.values["sensor.angle_std_rad"] == 0.0
    assert last.cfg.mrac.law == "mrac" and last.cfg.sensor.angle_std_rad == 0.1
    base = load_config(bundled_config_path("paper.toml")).mrac.gamma
    assert last.cfg.mrac.gamma == pytest.approx((0.2 * base[0], 0.2 * base[1], 100.0))
    assert all(pt.cfg.run.duration_s == 1.0 for pt in plan.points)
    assert plan.field_columns["mrac.law"] == "string"
    assert plan.field_columns["sensor.angle_std_rad"] == "float64"
    # one number for a whole tuple field sets every element
    p2 = write(tmp_path, BASE + '[grid]\n"mrac.gamma" = [3000]\n', "b.toml")
    assert make_plan(load_spec(p2)).points[0].cfg.mrac.gamma == (3000.0, 3000.0, 3000.0)


def test_latin_hypercube_is_stratified_and_seeded(tmp_path: Path) -> None:
    u = latin_hypercube(20, 3, np.random.default_rng(5))
    for j in range(3):
        assert sorted(np.floor(u[:, j] * 20).astype(int)) == list(range(20))
    assert np.array_equal(u, latin_hypercube(20, 3, np.random.default_rng(5)))
    body = (
        BASE
        + """
        [grid]
        "mrac.law" = ["emod", "sigma"]
        [random]
        samples = 10
        "mrac.sigma" = { low = 0.001, high = 1.0, log = true }
        "uncertainty.inertia" = { low = -0.3, high = 0.3 }
        "uncertainty.efficiency" = { choices = [0.8, 0.9, 1.0] }
        """
    )
    a = make_plan(load_spec(write(tmp_path, body, "a.toml")))
    b = make_plan(load_spec(write(tmp_path, body, "b.toml")))
    c = make_plan(load_spec(write(tmp_path, body.replace("seeds = 2", "seeds = 2\nseed = 9"))))
    sig = [pt.values["mrac.sigma"] for pt in a.points]
    assert len(a.points) == 20 and sig == [pt.values["mrac.sigma"] for pt in b.points]
    assert sig[:10] == sig[10:]  # every grid point meets the same hypercube rows
    assert sig != [pt.values["mrac.sigma"] for pt in c.points]
    assert all(0.001 <= s <= 1.0 for s in sig)
    assert sorted(np.floor(np.log10(sig[:10]) * 10 / 3 + 10).astype(int)) == list(range(10))
    assert a.digest == b.digest != c.digest
    assert {pt.uncertainty.efficiency for pt in a.points} <= {0.8, 0.9, 1.0}


def test_blocks_and_the_faults_report_spec() -> None:
    from quadmrac_offboard.faults.report import report_spec

    spec = load_spec(bundled_config_path("sweeps") / "faults_report.toml")
    assert [b.name for b in spec.blocks] == ["profile", "loss", "noise"]
    assert spec.n_runs == (14 + 8 + 6) * 8
    small = make_plan(report_spec(bundled_config_path("fault_matrix.toml"), ("emod", "none"), 4.0))
    assert small.n_runs == (14 + 8 + 6) * 2 and len(small.chunks) == small.n_runs
    p = small.points[2 * 14 + 2 * 3 + 1]  # loss block, level 0.2, the second law
    assert p.values["tag.level"] == 0.2 and p.cfg.mrac.law == "none"
    assert p.profile is not None and p.profile.up.loss == p.profile.down.loss == 0.2
    assert p.profile.seed == 104 and p.cfg.run.duration_s == 4.0
    assert p.cfg.offboard.command_retries == 30


def test_chunks_depend_on_the_spec_only() -> None:
    assert chunk_size("batch", 5000, 50_000) == 100  # 50 s at 1 kHz: 100 runs, ~1 s
    assert chunk_size("batch", 5000, 250_000) == 20  # at 5 kHz
    assert chunk_size("batch", 1000, 50_000) == 63  # at least 16 chunks
    assert chunk_size("batch", 32, 1000) == 32 // MIN_CHUNKS
    assert chunk_size("virtual", 1000, 50_000) == 1
    assert chunk_size("batch", 1000, 50_000, requested=7) == 7


def test_uncertainty_changes_only_the_flown_vehicle() -> None:
    from sim_bridge.dynamics import PL_ETA1, PL_JX, PL_JZ, PL_LX, PL_MASS
    from sim_bridge.plant_backend import plant_from_config

    cfg = load_config()
    u = Uncertainty(mass=0.25, inertia=0.3, jz=-0.5, motor2_efficiency=0.8)
    tv = u.true_values(cfg.plant)
    assert tv["mass_kg"] == pytest.approx(1.25 * cfg.plant.mass_kg)
    assert tv["jx_kgm2"] == pytest.approx(1.3 * cfg.plant.jx_kgm2)
    assert tv["jz_kgm2"] == pytest.approx(1.3 * 0.5 * cfg.plant.jz_kgm2)
    assert tv["motor2_efficiency"] == 0.8 and "motor1_efficiency" not in tv
    pl = plant_from_config(cfg.plant)
    true = u.apply_to_vector(pl, cfg.plant, "<test>")
    assert true[PL_MASS] == pytest.approx(tv["mass_kg"]) and true[PL_JX] == tv["jx_kgm2"]
    assert true[PL_JZ] == tv["jz_kgm2"] and true[PL_ETA1 + 1] == 0.8
    assert true[PL_LX] == pytest.approx(cfg.plant.arm_m / tv["jx_kgm2"])  # derived refreshed
    assert pl[PL_MASS] == cfg.plant.mass_kg  # the nominal vector untouched
    ev = {e.parameter: e.value for e in u.plant_events(cfg.plant)}
    assert ev == tv and Uncertainty().nominal and not u.nominal


def test_every_bundled_spec_plans() -> None:
    specs = sorted((bundled_config_path("sweeps")).glob("*.toml"))
    assert {p.stem for p in specs} >= {
        "example",
        "faults_report",
        "robustness_noise_gamma",
        "robustness_inertia_sigma",
    }
    for p in specs:
        plan = make_plan(load_spec(p))
        assert plan.n_runs > 0 and plan.chunks[-1][1] == plan.n_runs, p


def test_heat_map_axes_bin_a_hypercube_and_keep_a_grid() -> None:
    from quadmrac_offboard.sweep.plots import N_BINS, _positions

    idx, labels = _positions([0.3, 0.1, 0.2, 0.1])
    assert labels == ["0.1", "0.2", "0.3"] and list(idx) == [2, 0, 1, 0]
    idx, labels = _positions(["emod", "sigma", "emod"])
    assert labels == ["emod", "sigma"] and list(idx) == [0, 1, 0]
    x = list(np.linspace(0, 1, 40))
    idx, labels = _positions(x)
    assert len(labels) == N_BINS and idx.min() == 0 and idx.max() == N_BINS - 1
    assert list(np.bincount(idx)) == [5] * N_BINS
