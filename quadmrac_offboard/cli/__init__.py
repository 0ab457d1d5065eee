"""The ``quadmrac`` command line: the parser here, each subcommand in cli/commands.py.

Every subcommand takes ``-v`` (more detail) and ``-q`` (warnings and errors only, no
progress bars); ``quadmrac --version`` prints the installed version. A user mistake gets
one line naming the bad value and what is expected, and exit status 2; an interrupted run
exits 130.
"""

from __future__ import annotations

import argparse
import logging
import sys

from quadmrac_offboard.cli import commands, logcmd, sweepcmd
from quadmrac_offboard.cli.checks import positive, seconds
from quadmrac_offboard.cli.console import setup_logging
from quadmrac_offboard.common.errors import QuadmracError

LOG = logging.getLogger(__name__)
FORMATS = ("png", "pdf", "svg")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("quadmrac")
    except PackageNotFoundError:  # a source tree that was never installed
        from quadmrac_offboard import __version__

        return __version__


def _common() -> argparse.ArgumentParser:
    """-v / -q, shared by every subcommand."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("-v", "--verbose", action="count", default=0, help="more detail")
    p.add_argument(
        "-q", "--quiet", action="store_true", help="warnings and errors only, no progress bars"
    )
    return p


def _figures(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", default="png", choices=FORMATS, help="figure file format")
    p.add_argument("--dpi", type=positive, default=150, help="figure resolution (dots per inch)")


def _signing(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--signing-key-file",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing key: a file holding 64 hex digits or a passphrase (SHA-256, "
        "as MAVProxy); or the QUADMRAC_SIGNING_KEY variable",
    )
    p.add_argument(
        "--signing-key",
        default=None,
        help="the key on the command line (visible in ps: prefer --signing-key-file)",
    )
    p.add_argument("--require-signing", action="store_true", help="drop unsigned frames (counted)")


def _faults(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--faults",
        default=None,
        metavar="PROFILE",
        help=f"fault profile (file or bundled name): {what}",
    )


def _rt(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument(
        "--rt",
        default=None,
        choices=("auto", "fifo", "nice", "off"),
        help="real-time scheduling, as PX4 on Linux: auto = SCHED_FIFO where permitted, "
        f"else nice -10 (default: {default})",
    )


def build_parser() -> argparse.ArgumentParser:
    common = _common()
    p = argparse.ArgumentParser(
        prog="quadmrac",
        description="Decentralized robust MRAC (e-modification) of a quadrotor over MAVLink.",
    )
    p.add_argument("--version", action="version", version=f"quadmrac {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser(
        "reproduce", parents=[common], help="every experiment of the paper: tables and figures"
    )
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--config", default=None, help="experiment TOML (default: paper.toml)")
    r.add_argument("--no-figures", action="store_true", help="tables only")
    _figures(r)
    r.set_defaults(func=commands.reproduce)

    c = sub.add_parser(
        "calibrate", parents=[common], help="grid-fit the unstated setup to the paper's Table 1"
    )
    c.add_argument("--config", default=None, help="experiment TOML (default: paper.toml)")
    c.add_argument("--top", type=int, default=10, help="how many candidates to print")
    c.set_defaults(func=commands.calibrate)

    s = sub.add_parser(
        "sim",
        parents=[common],
        help="the MAVLink vehicle (a PX4 SITL stand-in) over UDP, TCP or a serial line",
    )
    s.add_argument(
        "--bind",
        default="0.0.0.0:14580",
        help="the offboard link: its local HOST:PORT (or udpin:HOST:PORT, udp://HOST:PORT), "
        "or a stream as a PX4 on hardware has: tcpin:HOST:PORT (listen), tcp:HOST:PORT "
        "(connect), /dev/ttyX[,BAUD] or serial:///dev/ttyX[:BAUD]",
    )
    s.add_argument(
        "--remote",
        default=None,
        help="UDP --bind only: HOST:PORT the offboard link sends to first (default "
        "127.0.0.1:14540; 'none': wait to be heard)",
    )
    s.add_argument(
        "--gcs",
        default="127.0.0.1:14550",
        help="HOST:PORT the ground-station link (bound on 18570, as PX4 SITL) sends to first, "
        "where QGroundControl listens; 'none': no such link",
    )
    s.add_argument("--clock", default="realtime", choices=("realtime", "lockstep"))
    _rt(s, "auto with --clock realtime, off in lockstep")
    s.add_argument("--backend", default="paper", choices=("paper", "jsbsim"))
    s.add_argument("--config", default=None, help="vehicle TOML or bundled name (default: px4)")
    s.add_argument("--tlog", default=None, help="write every byte in and out to this tlog")
    s.add_argument(
        "--truth", default=None, help="write the plant's true state at each ATTITUDE (CSV) here"
    )
    s.add_argument("--duration", type=seconds, default=None, help="stop after S simulated s")
    s.add_argument(
        "--report", default=None, help="write the end-of-run report (JSON) here; '-': stdout"
    )
    _signing(s)
    _faults(s, "its sensor and plant faults")
    s.set_defaults(func=commands.sim)

    f = sub.add_parser("fly", parents=[common], help="the MRAC offboard controller over MAVLink")
    f.add_argument(
        "--connect",
        default="udpin:0.0.0.0:14540",
        help="where the vehicle is: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
        "tcpin:HOST:PORT, /dev/ttyX[,BAUD], or MAVSDK's udpin://, udp://:PORT, tcp://, serial://",
    )
    f.add_argument(
        "--output",
        default=None,
        choices=("auto", "actuator", "rates", "attitude"),
        help="setpoints (default auto: rates on PX4 >= 1.14, from its AUTOPILOT_VERSION)",
    )
    f.add_argument("--transport", default="pymavlink", choices=("pymavlink", "mavsdk"))
    _rt(f, "off")
    f.add_argument("--config", default=None, help="controller TOML or bundled name (default: px4)")
    f.add_argument("--tlog", default=None, help="write every byte in and out to this tlog")
    f.add_argument("--duration", type=seconds, default=None, help="flight seconds")
    f.add_argument("--summary", default=None, help="write summary.json here")
    f.add_argument("--trace", default=None, help="write the per-sample trace (CSV) here")
    f.add_argument(
        "--gcs-allow",
        default=None,
        metavar="SYSID[,SYSID...]",
        help="ground stations allowed to change the MRAC's parameters (default: the first heard)",
    )
    _signing(f)
    _faults(f, "its link faults, on this controller's socket")
    f.set_defaults(func=commands.fly)

    rp = sub.add_parser(
        "replay",
        parents=[common],
        help="run a flight log through the MRAC (--out) or re-send a tlog as a vehicle (--stream)",
    )
    rp.add_argument(
        "file", help="the log: tlog, PX4 ULog or ArduPilot DataFlash (told by its bytes)"
    )
    rp.add_argument("--out", default=None, help="output directory (CSV, summary, plots)")
    rp.add_argument("--sysid", type=int, default=None, help="vehicle (default: first autopilot)")
    rp.add_argument("--config", default=None, help="controller TOML (default: demo.toml)")
    rp.add_argument(
        "--reference",
        default="auto",
        choices=("auto", "level", "recorded", "config"),
        help="what the MRAC tracks: the log's attitude setpoints where a session has them "
        "(auto, recorded), level at the recorded heading, or the config's commands from arming",
    )
    rp.add_argument(
        "--strict", action="store_true", help="refuse a vehicle that is no multirotor or a slow log"
    )
    rp.add_argument("--stream", action="store_true", help="re-send the vehicle's frames over UDP")
    rp.add_argument("--connect", default=None, help="--stream target, udpout:HOST:PORT")
    rp.add_argument("--speed", type=positive, default=1.0, help="--stream: X times real time")
    _figures(rp)
    rp.set_defaults(func=commands.replay)

    # quadmrac log info|convert FILE (cli/logcmd.py)
    lg = sub.add_parser("log", help="a flight log: what it holds (info), its samples as a table")
    lgs = lg.add_subparsers(dest="log_command", required=True, metavar="SUBCOMMAND")
    for name, helptext in (
        ("info", "format, vehicle, duration, sessions, messages/topics and their rates"),
        ("convert", "attitude, rates, altitude and setpoints in replay's CSV columns"),
    ):
        lp = lgs.add_parser(name, parents=[common], help=helptext)
        lp.add_argument("file", help="tlog, PX4 ULog or ArduPilot DataFlash (told by its bytes)")
        lp.add_argument("--sysid", type=int, default=None, help="tlog: the vehicle to read")
        lp.set_defaults(func=getattr(logcmd, name))
    lgs.choices["info"].add_argument("--json", action="store_true", help="print it as JSON")
    lgs.choices["convert"].add_argument("--to", required=True, choices=("csv", "parquet"))
    lgs.choices["convert"].add_argument(
        "--out", default=None, help="output file (default: FILE's name with .csv/.parquet, here)"
    )

    d = sub.add_parser(
        "demo", parents=[common], help="simulator + controller on loopback: the paper's scenario"
    )
    d.add_argument("--out", default="demo_out", help="output directory")
    d.add_argument("--config", default=None, help="experiment TOML (default: demo.toml)")
    d.add_argument("--realtime", action="store_true", help="wall-clock time instead of lockstep")
    _rt(d, "auto for both programs with --realtime, off in lockstep")
    d.add_argument(
        "--backend", default="paper", choices=("paper", "jsbsim"), help="the vehicle's plant"
    )
    d.add_argument("--duration", type=seconds, default=None, help="flight seconds")
    d.add_argument("--no-compare", action="store_true", help="skip the batch-run comparison")
    _figures(d)
    _faults(d, "link faults on the controller, sensor/plant faults in the simulator")
    d.set_defaults(func=commands.demo)

    fa = sub.add_parser(
        "faults",
        parents=[common],
        help="fault injection: a faulty proxy (--profile; UDP, TCP or serial sides), or the "
        "fault report",
    )
    fa.add_argument("--profile", default=None, help="fault profile (file or bundled name)")
    fa.add_argument(
        "--listen",
        default="127.0.0.1:14540",
        help="the vehicle side: HOST:PORT the vehicle sends to (PX4 SITL's offboard link: "
        "14540), or a stream to the vehicle: tcp:HOST:PORT, tcpin:HOST:PORT, /dev/ttyX[,BAUD]",
    )
    fa.add_argument(
        "--controller",
        default="127.0.0.1:14541",
        help="the controller side: HOST:PORT the controller listens on, or a stream: "
        "tcpin:HOST:PORT (the controller connects: fly --connect tcp:), tcp:HOST:PORT, "
        "/dev/ttyX[,BAUD]",
    )
    fa.add_argument(
        "--controller-side",
        default=None,
        help="local HOST:PORT facing the controller (default: a free loopback port)",
    )
    fa.add_argument(
        "--vehicle", default=None, help="UDP --listen: HOST:PORT of the vehicle, to speak first"
    )
    fa.add_argument("--seed", type=int, default=None, help="override the profile's seed")
    fa.add_argument("--duration", type=seconds, default=None, help="stop after S wall seconds")
    fa.add_argument(
        "--report", default=None, help="write the link statistics (JSON) here; '-': stdout"
    )
    fsub = fa.add_subparsers(dest="faults_command", metavar="SUBCOMMAND")
    fr = fsub.add_parser("report", parents=[common], help="the fault matrix: profiles x laws")
    fr.add_argument("--out", required=True, help="output directory")
    fr.add_argument("--config", default=None, help="experiment TOML (default: fault_matrix.toml)")
    fr.add_argument("--duration", type=seconds, default=30.0, help="flight seconds per run")
    fr.add_argument(
        "--laws",
        default=None,
        help="comma-separated laws, NAME or NAME@GAMMA_SCALE (default: the six, and plain "
        "MRAC and smooth dead-zone at Γ/5)",
    )
    fr.add_argument("--jobs", type=int, default=2, help="worker processes (1: in this process)")
    fr.add_argument("--scheduler", default=None, help="tcp://HOST:PORT: fly on that Dask cluster")
    fr.add_argument(
        "--airframe-seeds",
        type=int,
        default=8,
        help="seeds per airframe case (the F450, a rotor at 70 %%, mass and inertia off by "
        "30 %%; extended law, paper's law, non-adaptive); 0: none",
    )
    _figures(fr)
    fa.set_defaults(func=commands.faults)

    sweepcmd.add_parser(sub, common, _figures)  # quadmrac sweep [plot] (cli/sweepcmd.py)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.command, args.verbose, args.quiet)
    try:
        return int(args.func(args))
    except QuadmracError as exc:
        LOG.error("%s", exc)
        return 2
    except KeyboardInterrupt:
        print(f"quadmrac {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
