"""Bad configuration fails with an error naming the field and the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from quadmrac_offboard.common.config import ExperimentConfig, load_config
from quadmrac_offboard.common.errors import ConfigError


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("text", "field", "words"),
    [
        ("[mrac]\ngamam = [1.0, 2.0, 3.0]\n", "mrac.gamam", "unknown key"),
        ("[mrac]\ngamma = [9500.0, -1.0, 9500.0]\n", "mrac.gamma[1]", ">= 0"),
        ("[reference]\nxi = 0.0\n", "reference.xi", "> 0"),
        ("[reference]\nxi = -0.7\n", "reference.xi", "> 0"),
        ("[run]\ndt_s = 0.0\n", "run.dt_s", "> 0"),
        ("[run]\ndt_s = -0.001\n", "run.dt_s", "> 0"),
        ("[altitude]\nkp = -1.0\n", "altitude.kp", ">= 0"),
        ('[mrac]\nlaw = "emod2"\n', "mrac.law", "one of"),
        ('[mrac]\nsigma = "big"\n', "mrac.sigma", "number"),
        ("[mrac]\ngamma = [1.0, 2.0]\n", "mrac.gamma", "3 elements"),
        ("[plant]\nmass_kg = nan\n", "plant.mass_kg", "finite"),
        ("[bogus]\nx = 1\n", "bogus", "unknown key"),
        ("[run]\ncontrol_period_s = 0.0015\n", "run.control_period_s", "multiple"),
        ("[sensor]\nangle_axis_scale = [1.0, -1.0, 1.0]\n", "sensor.angle_axis_scale[1]", ">= 0"),
    ],
)
def test_bad_config_names_field_and_file(tmp_path: Path, text: str, field: str, words: str) -> None:
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(p)
    err = info.value
    assert err.field == field
    assert err.path == str(p)
    assert words in str(err)
    assert str(p) in str(err) and field in str(err)


def test_syntax_error_names_file(tmp_path: Path) -> None:
    p = write(tmp_path, "[run\n")
    with pytest.raises(ConfigError, match=r"bad\.toml"):
        load_config(p)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "nope.toml")


def test_paper_config_loads_and_is_what_docs_say(paper_cfg: ExperimentConfig) -> None:
    assert paper_cfg.mrac.gamma == (9500.0, 9430.0, 9500.0)
    assert paper_cfg.perturbation.zeta_max == 0.25
    assert paper_cfg.run.duration_s == 50.0


def test_cli_reports_config_error_without_traceback(tmp_path: Path) -> None:
    import subprocess
    import sys

    p = write(tmp_path, "[reference]\nxi = 0\n")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "quadmrac_offboard.cli",
            "reproduce",
            "--out",
            str(tmp_path / "o"),
            "--config",
            str(p),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "reference.xi" in proc.stderr and "bad.toml" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_unknown_output_mode_is_refused_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from quadmrac_offboard.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text('[offboard]\noutput = "torque"\n')
    assert main(["fly", "--config", str(bad), "--connect", "udpin:127.0.0.1:14599"]) == 2
    err = capsys.readouterr().err
    assert "offboard.output" in err and "bad.toml" in err


def test_no_vehicle_fails_cleanly_after_the_connect_timeout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from quadmrac_offboard.cli import main
    from quadmrac_offboard.common.udp import free_udp_port

    cfg = tmp_path / "c.toml"
    cfg.write_text("[offboard]\nconnect_timeout_s = 1.0\n")
    port = free_udp_port()
    rc = main(["fly", "--config", str(cfg), "--connect", f"udpin:127.0.0.1:{port}", "--quiet"])
    assert rc == 1
    assert "no autopilot heartbeat in 1 s" in capsys.readouterr().err


def test_angle_noise_per_axis_factor_reaches_the_noise_vector() -> None:
    from sim_bridge.plant_backend import noise_stds

    over = {"sensor": {"angle_std_rad": 0.1, "angle_axis_scale": [1.0, 0.8, 0.5]}}
    _, sens = noise_stds(load_config(overrides=over))
    assert list(sens[[0, 2, 4]]) == [0.1, 0.1 * 0.8, 0.1 * 0.5]
    assert list(sens[[1, 3, 5, 6, 7]]) == [0.0] * 5
