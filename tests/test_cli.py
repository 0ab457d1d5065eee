"""The command line as a newcomer meets it: every mistake is one line naming the bad
value, exit status 2, no traceback, and nothing computed before the cheap checks; the
version; progress bars only on a terminal."""

from __future__ import annotations

import fcntl
import os
import pty
import socket
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest

from quadmrac_offboard.common.udp import free_udp_port

REPO = Path(__file__).resolve().parent.parent
FIXTURE = REPO / "tests" / "fixtures" / "ulog" / "sample_log_small.ulg"


def run(
    *args: str, cwd: Path | None = None, timeout: float = 120
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "quadmrac_offboard.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
    )


def refused(proc: subprocess.CompletedProcess[str], *words: str) -> None:
    """Exit 2 with one line on stderr that names each of ``words``, and no traceback."""
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, (w, err)


def test_version_comes_from_the_installed_metadata() -> None:
    from importlib.metadata import version

    p = run("--version")
    assert p.returncode == 0 and p.stdout.strip() == f"quadmrac {version('quadmrac')}"


def test_out_on_an_existing_file(tmp_path: Path) -> None:
    f = tmp_path / "a_file"
    f.write_text("x")
    for cmd in (["demo"], ["reproduce", "--no-figures"]):
        refused(run(*cmd, "--out", str(f)), "--out", str(f), "not a directory")


def test_out_that_cannot_be_created_fails_before_any_work() -> None:
    t0 = time.perf_counter()
    p = run("reproduce", "--out", "/proc/quadmrac-cannot/r")
    refused(p, "--out", "/proc/quadmrac-cannot/r", "cannot create")
    assert time.perf_counter() - t0 < 20  # the runs (seconds each) were not computed


def test_file_outputs_in_a_missing_or_wrong_place(tmp_path: Path) -> None:
    port = str(free_udp_port())
    refused(
        run("fly", "--connect", f"udpin:127.0.0.1:{port}", "--summary", "nodir/x.json"),
        "--summary",
        "nodir",
        "does not exist",
    )
    refused(
        run("fly", "--connect", f"udpin:127.0.0.1:{port}", "--trace", str(tmp_path)),
        "--trace",
        "is a directory",
    )
    refused(run("sim", "--report", "nodir/r.json", "--duration", "1"), "--report", "nodir")
    refused(run("replay", str(tmp_path), "--out", str(tmp_path / "o")), str(tmp_path), "directory")
    refused(run("replay", str(tmp_path / "none.tlog"), "--out", "o"), "none.tlog", "no such file")
    refused(run("demo", "--config", str(tmp_path), "--out", str(tmp_path / "o")), "directory")


@pytest.mark.parametrize(
    "args",
    [
        ["demo", "--duration", "-5"],
        ["demo", "--duration", "0"],
        ["fly", "--duration", "0"],
        ["sim", "--duration", "nan"],
        ["faults", "report", "--out", "x", "--duration", "-1"],
    ],
)
def test_durations_must_be_positive(args: list[str]) -> None:
    p = run(*args)
    assert p.returncode == 2 and "--duration" in p.stderr and "seconds > 0" in p.stderr
    assert "Traceback" not in p.stderr


def test_unknown_hosts_and_bad_connection_strings() -> None:
    refused(run("sim", "--remote", "no-such-host.invalid:14540", "--duration", "1"), "--remote")
    refused(
        run("fly", "--connect", "udpout:no-such-host.invalid:14540"), "--connect", "unknown host"
    )
    refused(run("fly", "--connect", "bluetooth:x"), "--connect", "not a connection string")
    refused(run("fly", "--connect", "udpin:127.0.0.1:99999"), "--connect", "99999")


def test_a_copy_of_a_bundled_config_elsewhere_extends_the_bundled_base(tmp_path: Path) -> None:
    """configs/demo.toml copied out of the checkout still finds paper.toml."""
    copy = tmp_path / "my_demo.toml"
    copy.write_text((REPO / "configs" / "demo.toml").read_text())
    from quadmrac_offboard.common.config import load_config

    assert load_config(copy).run.control_period_s == 0.004
    bad = tmp_path / "bad.toml"
    bad.write_text('extends = "nowhere.toml"\n')
    refused(
        run("demo", "--config", str(bad), "--out", str(tmp_path / "o")), "nowhere.toml", "extends"
    )


def test_bundled_names_are_found(tmp_path: Path) -> None:
    from quadmrac_offboard.common.config import resolve_config
    from quadmrac_offboard.common.fault_profile import resolve_profile

    assert resolve_config("demo").name == "demo.toml"
    assert resolve_profile("motor_loss").name == "motor_loss.toml"
    refused(
        run("demo", "--config", "nonesuch", "--out", str(tmp_path / "o")), "nonesuch", "bundled"
    )


def test_busy_bind_port_is_refused_without_a_banner() -> None:
    hold = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    hold.bind(("127.0.0.1", 0))
    try:
        port = hold.getsockname()[1]
        p = run("sim", "--bind", f"127.0.0.1:{port}", "--remote", "none", "--duration", "1")
        refused(p, "--bind", str(port))
        assert "listening" not in p.stderr
    finally:
        hold.close()


def test_progress_bars_only_on_a_terminal(tmp_path: Path) -> None:
    """The same run with stderr on a pseudo-terminal draws its bar; on a pipe it does not
    (test_reproduce checks the pipe); -q leaves stderr empty."""
    out = tmp_path / "r"
    pid, fd = pty.fork()
    if pid == 0:  # the child: stderr (and stdout) on an 80-column terminal
        fcntl.ioctl(0, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
        os.execv(
            sys.executable,
            [
                sys.executable,
                "-m",
                "quadmrac_offboard.cli",
                "replay",
                str(FIXTURE),
                "--out",
                str(out),
            ],
        )
    chunks = []
    while True:
        try:
            data = os.read(fd, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    _, status = os.waitpid(pid, 0)
    text = b"".join(chunks).decode(errors="replace")
    assert os.waitstatus_to_exitcode(status) == 0, text
    assert "100%" in text and "\r" in text  # the bar ran to its total, redrawn in place
    quiet = run("replay", str(FIXTURE), "-q", "--out", str(tmp_path / "q"))
    assert quiet.returncode == 0  # -q: warnings and errors only (this log is a VTOL's)
    assert all(": warning: " in line for line in quiet.stderr.splitlines()), quiet.stderr
