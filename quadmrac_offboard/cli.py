"""The ``quadmrac`` command line."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

from quadmrac_offboard.common.errors import QuadmracError


def _reproduce(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from quadmrac_offboard.common.config import load_config
    from quadmrac_offboard.experiments import figures, paper

    base = load_config(args.config)
    out = Path(args.out)
    t0 = time.perf_counter()
    n_total = len(paper.RUNS) + (0 if args.no_figures else figures.N_FIGURES)
    with tqdm(
        total=n_total, desc="reproduce", unit="step", file=sys.stderr, disable=args.quiet
    ) as bar:

        def tick(name: str) -> None:
            bar.set_postfix_str(name)
            bar.update(1)

        rep = paper.run_all(base, progress=tick)
        if not args.no_figures:
            figures.paper_figures(rep.results, out, progress=tick)
    wall = time.perf_counter() - t0
    doc = paper.write_outputs(base, rep, out, wall)
    print(paper.tables_markdown(doc).split("## Every run")[0])
    print(f"wrote {out / 'tables.json'}, {out / 'tables.md'} and figures in {wall:.1f} s")
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from quadmrac_offboard.common.config import load_config
    from quadmrac_offboard.experiments.calibrate import (
        CONFIRM_SEEDS,
        N_CONFIRM,
        SEEDS,
        TABLE1,
        calibrate,
        mean_norms,
        n_candidates,
    )

    base = load_config(args.config)
    t0 = time.perf_counter()
    with tqdm(total=n_candidates(), desc="calibrate", unit="cand", file=sys.stderr) as bar:
        scored = calibrate(base, progress=bar.update)
    print(f"Table 1: {TABLE1}")
    print(
        f"screened on seeds {SEEDS[0]}-{SEEDS[-1]}; the best {N_CONFIRM} again on seeds "
        f"{CONFIRM_SEEDS[0]}-{CONFIRM_SEEDS[-1]} and ranked by the mean over all "
        f"{len(SEEDS) + len(CONFIRM_SEEDS)} ({time.perf_counter() - t0:.0f} s)"
    )
    for score, cand, ms in scored[: args.top]:
        vals = "  ".join(f"{ax} ‖e‖ {e:.2f} ‖Θ̃‖ {th:.2f}" for ax, (e, th) in mean_norms(ms).items())
        print(f"{score:8.4f}  n={len(ms):2d}  {cand}  {vals}")
    return 0


def _signing(args: argparse.Namespace) -> dict[str, Any]:
    """--signing-key / --require-signing as the codec's keyword arguments."""
    from quadmrac_offboard.common.codec import Signing, signing_key

    if args.signing_key is None:
        if args.require_signing:
            raise QuadmracError("--require-signing needs --signing-key")
        return {}
    key = signing_key(args.signing_key)
    return {"signing": Signing(key), "require_signed": bool(args.require_signing)}


def _add_signing(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--signing-key",
        default=None,
        help="MAVLink 2 signing: 64 hex digits, or a passphrase (SHA-256, as MAVProxy)",
    )
    p.add_argument("--require-signing", action="store_true", help="drop unsigned frames (counted)")


def _profile(args: argparse.Namespace) -> Any:
    """--faults FILE as a FaultProfile (None without the flag)."""
    if not getattr(args, "faults", None):
        return None
    from quadmrac_offboard.common.fault_profile import load_profile

    return load_profile(args.faults)


def _add_faults(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--faults", default=None, metavar="PROFILE", help=f"fault profile TOML: {what}")


def _sim(args: argparse.Namespace) -> int:

    from quadmrac_offboard.common.config import load_config
    from quadmrac_offboard.common.udp import parse_hostport
    from sim_bridge.server import SimServer

    cfg = load_config(args.config)
    profile = _profile(args)
    if profile is not None and profile.has_link_faults:
        print(
            f"quadmrac sim: {args.faults}: the link faults are applied by the controller "
            "(fly --faults) or the proxy (quadmrac faults), not here",
            file=sys.stderr,
        )
    try:
        bind = parse_hostport(args.bind, "--bind")
        remote = None if args.remote == "none" else parse_hostport(args.remote, "--remote")
        server = SimServer(
            cfg,
            bind=bind,
            remote=remote,
            clock=args.clock,
            backend=args.backend,
            tlog=args.tlog,
            duration_s=args.duration,
            faults=profile,
            **_signing(args),
        )
    except ValueError as exc:
        raise QuadmracError(str(exc)) from None
    print(
        f"quadmrac sim: {args.backend} plant, {args.clock} clock, listening on {args.bind}, "
        f"sending to {args.remote}; Ctrl-C to stop",
        file=sys.stderr,
    )

    return _serve(server.run, server.stop, f"--bind {args.bind}", args)


def _serve(
    run: Callable[[], Awaitable[dict[str, Any]]],
    stop: Callable[[], None],
    where: str,
    args: argparse.Namespace,
) -> int:
    """Run a service until it ends or SIGINT/SIGTERM; print (or --report) its report."""
    import asyncio
    import json
    import signal

    async def serve() -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop)
        return await run()

    try:
        report = asyncio.run(serve())
    except OSError as exc:
        raise QuadmracError(f"{where}: {exc.strerror or exc}") from None
    text = json.dumps(report, indent=2)
    if args.report:
        Path(args.report).write_text(text + "\n")
    if not args.quiet:
        print(text)
    return 0


def _fly(args: argparse.Namespace) -> int:
    import asyncio

    from quadmrac_offboard.common.config import load_config
    from quadmrac_offboard.offboard.app import FlyApp, write_summary

    overrides: dict[str, object] = {}
    if args.output:
        overrides["offboard"] = {"output": args.output}
    cfg = load_config(args.config, overrides or None)
    profile = _profile(args)
    app_cls: Any = FlyApp
    extra: dict[str, Any] = {}
    if profile is not None:
        if profile.has_vehicle_faults:
            print(
                f"quadmrac fly: {args.faults}: its sensor and plant faults are applied by "
                "the simulator (sim --faults), not here",
                file=sys.stderr,
            )
        extra["link_faults"] = profile
    if args.transport == "mavsdk":
        from quadmrac_offboard.offboard.mavsdk_link import MavsdkFlyApp

        app_cls = MavsdkFlyApp
        if profile is not None and profile.has_link_faults:
            raise QuadmracError(
                "--faults with --transport mavsdk: MAVSDK owns its socket; put the proxy "
                "(quadmrac faults --profile FILE) between it and the vehicle instead"
            )
        extra = {}
    try:
        app = app_cls(
            cfg,
            connect=args.connect,
            tlog=args.tlog,
            duration_s=args.duration,
            progress=not args.quiet,
            **_signing(args),
            **extra,
        )
    except ValueError as exc:
        raise QuadmracError(str(exc)) from None
    try:
        doc = asyncio.run(app.run())
    except OSError as exc:
        raise QuadmracError(f"--connect {args.connect}: {exc.strerror or exc}") from None
    if args.summary:
        write_summary(doc, args.summary)
    if args.trace:
        app.write_trace(args.trace)
    if doc["error"]:
        print(f"quadmrac fly: {doc['error']}", file=sys.stderr)
        return 1
    return 0


def _replay(args: argparse.Namespace) -> int:
    from quadmrac_offboard.common.config import bundled_config_path, load_config
    from quadmrac_offboard.replay import run_replay, stream

    if not Path(args.file).is_file():
        raise QuadmracError(f"{args.file}: no such file")
    if args.stream:
        if not args.connect:
            raise QuadmracError("--stream needs --connect udpout:HOST:PORT")
        from quadmrac_offboard.offboard.app import parse_url

        kind, addr = parse_url(args.connect)
        if kind != "udpout":
            raise QuadmracError(f"--connect: --stream sends, so use udpout:HOST:PORT, not {kind}")
        stream(args.file, addr, args.speed, args.sysid, args.quiet)
        return 0
    if not args.out:
        raise QuadmracError("replay needs --out DIR (or --stream --connect URL)")
    cfg = load_config(args.config or bundled_config_path("demo.toml"))
    return run_replay(cfg, args.file, Path(args.out), args.sysid, args.quiet, args.reference)


def _faults(args: argparse.Namespace) -> int:
    if args.faults_command == "report":
        from quadmrac_offboard.faults.report import run_report

        return run_report(args)
    if not args.profile:
        raise QuadmracError("faults needs --profile FILE (the proxy) or the report subcommand")

    from quadmrac_offboard.common.fault_profile import load_profile
    from quadmrac_offboard.common.udp import parse_hostport
    from quadmrac_offboard.faults.runtime import FaultProxy

    profile = load_profile(args.profile)
    if args.seed is not None:
        import dataclasses

        profile = dataclasses.replace(profile, seed=args.seed)
    try:
        proxy = FaultProxy(
            profile,
            vehicle_side=parse_hostport(args.listen, "--listen"),
            controller=parse_hostport(args.controller, "--controller"),
            vehicle=parse_hostport(args.vehicle, "--vehicle") if args.vehicle else None,
            controller_side=(
                parse_hostport(args.controller_side, "--controller-side")
                if args.controller_side
                else ("127.0.0.1", 0)
            ),
        )
    except ValueError as exc:
        raise QuadmracError(str(exc)) from None
    if profile.has_vehicle_faults:
        print(
            f"quadmrac faults: {args.profile}: sensor and plant faults are the simulator's "
            "(sim --faults); the proxy applies the link part",
            file=sys.stderr,
        )

    async def run() -> dict[str, Any]:
        await proxy.start()
        print(
            f"quadmrac faults: profile {profile.name} (seed {profile.seed}); vehicle side "
            f"{args.listen}, controller {args.controller} from "
            f"{proxy.controller_ep.local[0]}:{proxy.controller_ep.local[1]}; Ctrl-C to stop",
            file=sys.stderr,
            flush=True,
        )
        return await proxy.run(args.duration)

    return _serve(run, proxy.stop, f"--listen {args.listen}", args)


def _demo(args: argparse.Namespace) -> int:
    from quadmrac_offboard.demo import run_demo

    return run_demo(args)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="quadmrac", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("reproduce", help="run every experiment of the paper; tables and figures")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--config", default=None, help="experiment TOML (default: configs/paper.toml)")
    r.add_argument("--no-figures", action="store_true", help="tables only")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_reproduce)
    c = sub.add_parser("calibrate", help="grid-fit the unstated setup to the paper's Table 1")
    c.add_argument("--config", default=None, help="experiment TOML (default: configs/paper.toml)")
    c.add_argument("--top", type=int, default=10, help="how many candidates to print")
    c.set_defaults(func=_calibrate)
    s = sub.add_parser("sim", help="the MAVLink vehicle (a PX4 SITL stand-in) over UDP")
    s.add_argument("--bind", default="0.0.0.0:14580", help="local HOST:PORT to listen on")
    s.add_argument(
        "--remote", default="127.0.0.1:14540", help="HOST:PORT to send to first ('none': wait)"
    )
    s.add_argument("--clock", default="realtime", choices=("realtime", "lockstep"))
    s.add_argument("--backend", default="paper", choices=("paper", "jsbsim"))
    s.add_argument("--config", default=None, help="experiment TOML (default: configs/paper.toml)")
    s.add_argument("--tlog", default=None, help="write every byte in and out to this tlog")
    s.add_argument("--duration", type=float, default=None, help="stop after S simulated seconds")
    s.add_argument("--report", default=None, help="write the end-of-run report (JSON) here")
    s.add_argument("--quiet", action="store_true", help="do not print the report")
    _add_signing(s)
    _add_faults(s, "its sensor and plant faults")
    s.set_defaults(func=_sim)
    f = sub.add_parser("fly", help="the MRAC offboard controller over MAVLink")
    f.add_argument(
        "--connect", default="udpin:0.0.0.0:14540", help="udpin:HOST:PORT or udpout:HOST:PORT"
    )
    f.add_argument("--output", default=None, choices=("actuator", "rates", "attitude"))
    f.add_argument("--transport", default="pymavlink", choices=("pymavlink", "mavsdk"))
    f.add_argument("--config", default=None, help="experiment TOML (default: configs/paper.toml)")
    f.add_argument("--tlog", default=None, help="write every byte in and out to this tlog")
    f.add_argument(
        "--duration", type=float, default=None, help="flight seconds (default: run.duration_s)"
    )
    f.add_argument("--summary", default=None, help="write summary.json here")
    f.add_argument("--trace", default=None, help="write the per-sample trace (CSV) here")
    f.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_signing(f)
    _add_faults(f, "its link faults, on this controller's socket")
    f.set_defaults(func=_fly)
    rp = sub.add_parser(
        "replay", help="run a tlog through the MRAC (--out) or re-send it as a vehicle (--stream)"
    )
    rp.add_argument("file", help="the tlog to read")
    rp.add_argument("--out", default=None, help="output directory (CSV, summary, plots)")
    rp.add_argument("--sysid", type=int, default=None, help="vehicle (default: first autopilot)")
    rp.add_argument("--config", default=None, help="controller TOML (default: configs/demo.toml)")
    rp.add_argument(
        "--reference",
        default="auto",
        choices=("auto", "level", "config"),
        help="what the MRAC tracks: the log's ATTITUDE_TARGET (auto), level, or the config's "
        "command profile from arming",
    )
    rp.add_argument("--stream", action="store_true", help="re-send the vehicle's frames over UDP")
    rp.add_argument("--connect", default=None, help="--stream target, udpout:HOST:PORT")
    rp.add_argument("--speed", type=float, default=1.0, help="--stream: X times real time")
    rp.add_argument("--quiet", action="store_true", help="no progress bar")
    rp.set_defaults(func=_replay)
    d = sub.add_parser("demo", help="simulator + controller on loopback: the paper's scenario")
    d.add_argument("--out", default="demo_out", help="output directory")
    d.add_argument("--config", default=None, help="experiment TOML (default: configs/demo.toml)")
    d.add_argument("--realtime", action="store_true", help="wall-clock time instead of lockstep")
    d.add_argument(
        "--backend", default="paper", choices=("paper", "jsbsim"), help="the vehicle's plant"
    )
    d.add_argument("--duration", type=float, default=None, help="flight seconds")
    d.add_argument("--no-compare", action="store_true", help="skip the batch-run comparison")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_faults(d, "link faults on the controller, sensor/plant faults in the simulator")
    d.set_defaults(func=_demo)
    fa = sub.add_parser(
        "faults", help="fault injection: a faulty UDP proxy (--profile), or the fault report"
    )
    fa.add_argument("--profile", default=None, help="fault profile TOML (configs/faults/)")
    fa.add_argument(
        "--listen",
        default="127.0.0.1:14540",
        help="HOST:PORT the vehicle sends to (PX4 SITL's offboard link: 14540)",
    )
    fa.add_argument(
        "--controller", default="127.0.0.1:14541", help="HOST:PORT the controller listens on"
    )
    fa.add_argument(
        "--controller-side",
        default=None,
        help="local HOST:PORT facing the controller (default: a free loopback port)",
    )
    fa.add_argument("--vehicle", default=None, help="HOST:PORT of the vehicle, to speak first")
    fa.add_argument("--seed", type=int, default=None, help="override the profile's seed")
    fa.add_argument("--duration", type=float, default=None, help="stop after S wall seconds")
    fa.add_argument("--report", default=None, help="write the link statistics (JSON) here")
    fa.add_argument("--quiet", action="store_true", help="do not print the statistics")
    fsub = fa.add_subparsers(dest="faults_command")
    fr = fsub.add_parser("report", help="the fault matrix: profiles x update laws")
    fr.add_argument("--out", required=True, help="output directory")
    fr.add_argument("--config", default=None, help="experiment TOML (default: demo.toml)")
    fr.add_argument("--duration", type=float, default=30.0, help="flight seconds per run")
    fr.add_argument(
        "--laws",
        default=None,
        help="comma-separated laws, NAME or NAME@GAMMA_SCALE (default: the six, and plain "
        "MRAC and smooth dead-zone at Γ/5)",
    )
    fr.add_argument("--jobs", type=int, default=2, help="worker processes")
    fr.add_argument("--quiet", action="store_true", help="no progress bar")
    fa.set_defaults(func=_faults)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except QuadmracError as exc:
        print(f"quadmrac: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
