"""The subcommands of ``quadmrac``. Each checks what it was given (cli/checks.py) before
it computes or connects anything, then calls into the package."""

from __future__ import annotations

import argparse
import json
import logging
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from quadmrac_offboard.cli import checks
from quadmrac_offboard.cli.console import progress_bar, progress_wanted
from quadmrac_offboard.common.errors import QuadmracError

if TYPE_CHECKING:
    from quadmrac_offboard.common.stream_relay import RelayThread

LOG = logging.getLogger(__name__)
SIM_REMOTE = "127.0.0.1:14540"  # where a UDP --bind sends first, as PX4 SITL's offboard link


def _config_path(text: str | None, default: str) -> Path:
    from quadmrac_offboard.common.config import bundled_config_path, resolve_config

    return resolve_config(text) if text else bundled_config_path(default)


def _profile(args: argparse.Namespace) -> Any:
    """--faults PROFILE (a file or a bundled profile's name) as a FaultProfile, or None."""
    if not getattr(args, "faults", None):
        return None
    from quadmrac_offboard.common.fault_profile import load_profile, resolve_profile

    return load_profile(resolve_profile(args.faults))


SIGNING_ENV = "QUADMRAC_SIGNING_KEY"


def _signing(args: argparse.Namespace) -> dict[str, Any]:
    """The signing key (--signing-key-file, the QUADMRAC_SIGNING_KEY variable, or
    --signing-key, which ps shows to every user) and --require-signing, as the codec's
    keyword arguments. The key itself is never printed."""
    import os

    from quadmrac_offboard.common.codec import Signing, signing_key

    text: str | None = None
    if args.signing_key_file:
        path = checks.input_file(args.signing_key_file, "--signing-key-file")
        text = path.read_text()
    elif args.signing_key is not None:
        LOG.warning(
            "--signing-key: the key is visible to every user in ps; prefer "
            "--signing-key-file or %s",
            SIGNING_ENV,
        )
        text = args.signing_key
    elif os.environ.get(SIGNING_ENV):
        text = os.environ[SIGNING_ENV]
    if text is None:
        if args.require_signing:
            raise checks.UsageError(
                f"--require-signing needs a key (--signing-key-file, {SIGNING_ENV}, --signing-key)"
            )
        return {}
    try:
        key = signing_key(text)
    except ValueError as exc:
        raise checks.UsageError(str(exc).replace(text.strip(), "<key>")) from None
    if not args.require_signing:
        LOG.warning(
            "signing: frames sent are signed; unsigned frames received are still accepted "
            "(checked only once a sender has signed): add --require-signing to refuse them"
        )
    return {"signing": Signing(key), "require_signed": bool(args.require_signing)}


def _hostport(text: str, flag: str) -> tuple[str, int]:
    from quadmrac_offboard.common.links import parse_hostport

    try:
        host, port = parse_hostport(text, flag)
    except ValueError as exc:
        raise checks.UsageError(str(exc)) from None
    return checks.resolvable(host, flag), port


def _udp_or_stream(text: str, flag: str) -> Any:
    """HOST:PORT or a connection string of either style: a UDP one (udpin:HOST:PORT,
    udp://:PORT...) as its (host, port), a stream (tcp, tcpin, serial) as its LinkSpec."""
    from quadmrac_offboard.common.links import is_link_string

    if is_link_string(text):
        spec = _link(text, flag)
        return (spec.host, spec.port) if spec.kind in ("udpin", "udpout") else spec
    return _hostport(text, flag)


def _udp_addr(text: str, flag: str, why: str) -> tuple[str, int]:
    """A UDP address as HOST:PORT or as a UDP connection string, for the links that stay
    UDP (the simulator's --remote and --gcs, the proxy's --vehicle and --controller-side);
    ``why`` completes the error for a stream."""
    got = _udp_or_stream(text, flag)
    if not isinstance(got, tuple):
        raise checks.UsageError(f"{flag} {text}: expected a UDP address, not {got.kind}: {why}")
    return got


def _link(text: str, flag: str) -> Any:
    from quadmrac_offboard.common.links import parse_link

    try:
        spec = parse_link(text, flag)
    except ValueError as exc:
        raise checks.UsageError(str(exc)) from None
    if spec.kind != "serial":
        checks.resolvable(spec.host, flag)
    return spec


def _write_report(report: dict[str, Any], where: str | None) -> None:
    text = json.dumps(report, indent=2)
    if where == "-":
        print(text)
    elif where:
        Path(where).write_text(text + "\n")


# ---------------------------------------------------------------- reproduce, calibrate
def reproduce(args: argparse.Namespace) -> int:
    from quadmrac_offboard.common.config import load_config
    from quadmrac_offboard.experiments import figures, paper

    out = checks.output_dir(args.out)
    base = load_config(_config_path(args.config, "paper.toml"))
    t0 = time.perf_counter()
    n_total = len(paper.RUNS) + (0 if args.no_figures else figures.N_FIGURES)
    with progress_bar(
        progress_wanted(args.quiet), total=n_total, desc="reproduce", unit="step"
    ) as bar:

        def tick(name: str) -> None:
            bar.set_postfix_str(name)
            bar.update(1)

        rep = paper.run_all(base, progress=tick)
        if not args.no_figures:
            figures.paper_figures(rep.results, out, progress=tick, fmt=args.format, dpi=args.dpi)
    wall = time.perf_counter() - t0
    doc = paper.write_outputs(base, rep, out, wall)
    print(paper.tables_markdown(doc).split("## Every run")[0])
    LOG.info("wrote %s, %s and figures in %.1f s", out / "tables.json", out / "tables.md", wall)
    return 0


def calibrate(args: argparse.Namespace) -> int:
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

    base = load_config(_config_path(args.config, "paper.toml"))
    t0 = time.perf_counter()
    with progress_bar(
        progress_wanted(args.quiet), total=n_candidates(), desc="calibrate", unit="cand"
    ) as bar:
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


# ---------------------------------------------------------------- services: sim, faults proxy
def _promote(policy: str) -> str:
    """Ask for real-time scheduling (common/rt_sched.py); say what was obtained when it
    is less than what was asked."""
    from quadmrac_offboard.common.rt_sched import promote

    got = promote(policy)
    if policy != "off" and not got.startswith("SCHED_FIFO" if policy != "nice" else "nice"):
        LOG.warning("--rt %s: running %s", policy, got)
    else:
        LOG.debug("scheduling: %s", got)
    return got


def _serve(
    run: Callable[[], Awaitable[dict[str, Any]]],
    stop: Callable[[], None],
    args: argparse.Namespace,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run a service until it ends or SIGINT/SIGTERM; return its report (with ``extra``
    added before it is written)."""
    import asyncio
    import signal

    async def serve() -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop)
        return await run()

    report = asyncio.run(serve())
    report.update(extra or {})
    _write_report(report, args.report)
    return report


def _stream_verb(relay: Any) -> str:
    """How a banner says where a relay's stream link is, as the user typed it."""
    spec = relay.spec
    if spec.listens:
        return f"listening on {spec.text}"
    if spec.kind != "tcp":
        return f"on {spec.text}"
    if relay.stream.connected:
        return f"connected to {spec.text}"
    return f"calling {spec.text} (not up yet: retrying)"


def sim(args: argparse.Namespace) -> int:
    from quadmrac_offboard.common.config import load_config
    from quadmrac_offboard.common.stream_relay import RelayThread

    checks.output_file(None if args.report == "-" else args.report, "--report")
    checks.output_file(args.tlog, "--tlog")
    checks.output_file(args.truth, "--truth")
    link = _udp_or_stream(args.bind, "--bind")
    remote: tuple[str, int] | None = None
    if isinstance(link, tuple):
        text = SIM_REMOTE if args.remote is None else args.remote
        why = "a stream offboard link goes in --bind"
        remote = None if text == "none" else _udp_addr(text, "--remote", why)
    elif args.remote is not None:
        raise checks.UsageError(
            f"--remote {args.remote}: with the stream --bind {args.bind} the vehicle talks "
            "over that stream alone; leave --remote out"
        )
    why = "the ground-station link is UDP, as PX4 SITL's"
    gcs = None if args.gcs == "none" else _udp_addr(args.gcs, "--gcs", why)
    cfg = load_config(_config_path(args.config, "px4.toml"))
    profile = _profile(args)
    if profile is not None and profile.has_link_faults:
        LOG.warning(
            "%s: the link faults are applied by the controller (fly --faults) or the proxy "
            "(quadmrac faults), not here",
            args.faults,
        )
    relay: RelayThread | None = None
    bind = link
    if not isinstance(link, tuple):
        # The vehicle's UDP core is unchanged: it binds a free loopback port and the relay,
        # in a thread of its own, carries each frame between that port and the stream.
        relay = RelayThread(link)
        bind, remote = ("127.0.0.1", 0), relay.bind()
    try:
        return _run_sim(args, cfg, profile, bind, remote, gcs, relay)
    finally:
        if relay is not None:
            relay.stop()


def _run_sim(
    args: argparse.Namespace,
    cfg: Any,
    profile: Any,
    bind: tuple[str, int],
    remote: tuple[str, int] | None,
    gcs: tuple[str, int] | None,
    relay: RelayThread | None,
) -> int:
    from sim_bridge.server import SimServer

    # after the relay's thread started: every thread of the process gets the policy
    scheduling = _promote(args.rt or ("auto" if args.clock == "realtime" else "off"))
    try:
        server = SimServer(
            cfg,
            bind=bind,
            remote=remote,
            clock=args.clock,
            backend=args.backend,
            tlog=args.tlog,
            truth=args.truth,
            duration_s=args.duration,
            faults=profile,
            gcs=gcs,
            **_signing(args),
        )
    except ValueError as exc:
        raise checks.UsageError(str(exc)) from None

    async def run() -> dict[str, Any]:
        try:
            await server.open()
            if relay is not None:  # blocks this loop (10 s at most): it serves nothing yet
                relay.connect(server.endpoint.local)
        except OSError as exc:
            raise checks.UsageError(f"--bind {args.bind}: {exc.strerror or exc}") from None
        where = server.gcs_local
        if relay is None:
            offboard = f"listening on {args.bind}, sending to {args.remote or SIM_REMOTE}"
        else:
            local = server.endpoint.local
            offboard = f"{_stream_verb(relay.relay)} (relayed to {local[0]}:{local[1]})"
        LOG.info(
            "%s plant, %s clock, %s; ground-station link %s; Ctrl-C to stop",
            args.backend,
            args.clock,
            offboard,
            "off" if where is None else f"on {where[0]}:{where[1]} sending to {args.gcs}",
        )
        rep: dict[str, Any] = await server.run()
        if relay is not None:
            rep["links"]["onboard"]["stream"] = relay.relay.report()
        return rep

    rep = _serve(run, server.stop, args, {"scheduling": scheduling})
    LOG.info(
        "%.1f s simulated; %d frames in, %d out; %d flight(s)",
        rep["sim_time_s"],
        rep["rx_frames"],
        rep["tx_frames"],
        rep["flights"],
    )
    return 0


def faults(args: argparse.Namespace) -> int:
    if args.faults_command == "report":
        from quadmrac_offboard.faults.report import run_report

        checks.output_dir(args.out)
        args.config = str(_config_path(args.config, "fault_matrix.toml"))
        args.progress = progress_wanted(args.quiet)
        return run_report(args)
    if not args.profile:
        raise checks.UsageError(
            "faults needs --profile PROFILE (the proxy) or the report subcommand"
        )
    import dataclasses

    from quadmrac_offboard.common.fault_profile import load_profile, resolve_profile
    from quadmrac_offboard.common.stream_relay import StreamRelay
    from quadmrac_offboard.faults.runtime import FaultProxy

    checks.output_file(None if args.report == "-" else args.report, "--report")
    profile = load_profile(resolve_profile(args.profile))
    if args.seed is not None:
        profile = dataclasses.replace(profile, seed=args.seed)
    vside = _udp_or_stream(args.listen, "--listen")
    ctl = _udp_or_stream(args.controller, "--controller")
    # A stream side is relayed onto a loopback UDP port of the proxy: the fault pipes see
    # one datagram per frame, and the address flags of that side have nothing to say.
    relays: dict[str, StreamRelay] = {}
    for flag, side, partner in (
        ("--listen", vside, ("--vehicle", args.vehicle)),
        ("--controller", ctl, ("--controller-side", args.controller_side)),
    ):
        if isinstance(side, tuple):
            continue
        if partner[1]:
            raise checks.UsageError(
                f"{partner[0]} {partner[1]}: {flag} is the stream {side.text}, which "
                f"needs no UDP address; leave {partner[0]} out"
            )
        relays[flag] = StreamRelay(side)
    why = "a stream vehicle goes in --listen"
    vehicle = _udp_addr(args.vehicle, "--vehicle", why) if args.vehicle else None
    why = "a stream controller goes in --controller"
    proxy = FaultProxy(
        profile,
        vehicle_side=vside if isinstance(vside, tuple) else ("127.0.0.1", 0),
        controller=ctl if isinstance(ctl, tuple) else ("127.0.0.1", 0),
        vehicle=vehicle,
        controller_side=(
            _udp_addr(args.controller_side, "--controller-side", why)
            if args.controller_side
            else ("127.0.0.1", 0)
        ),
    )
    if profile.has_vehicle_faults:
        LOG.warning(
            "%s: sensor and plant faults are the simulator's (sim --faults); the proxy "
            "applies the link part",
            args.profile,
        )

    async def run() -> dict[str, Any]:
        try:
            await _open_proxy(args, proxy, relays)
            local = proxy.controller_ep.local
            LOG.info(
                "profile %s (seed %d); vehicle side %s, controller %s; Ctrl-C to stop",
                profile.name,
                profile.seed,
                _side(args.listen, relays.get("--listen")),
                _side(args.controller, relays.get("--controller"), f" from {local[0]}:{local[1]}"),
            )
            rep = await proxy.run(args.duration)
        finally:
            for relay in relays.values():
                relay.close()
            proxy.close()
        rep["streams"] = {flag: relay.report() for flag, relay in relays.items()}
        return rep

    _serve(run, proxy.stop, args)
    return 0


async def _open_proxy(args: argparse.Namespace, proxy: Any, relays: dict[str, Any]) -> None:
    """Bind the proxy's sockets and open its stream sides: a relay's UDP port is the
    proxy's vehicle or controller address, and the proxy's socket on that side its peer."""
    flag, text = "--listen", args.listen
    try:
        if "--listen" in relays:
            proxy.vehicle = await relays["--listen"].bind()
        if "--controller" in relays:
            proxy.controller = await relays["--controller"].bind()
        await proxy.start()
        if "--listen" in relays:
            await relays["--listen"].connect(proxy.vehicle_ep.local)
        if "--controller" in relays:
            flag, text = "--controller", args.controller
            await relays["--controller"].connect(proxy.controller_ep.local)
    except OSError as exc:
        raise checks.UsageError(f"{flag} {text}: {exc.strerror or exc}") from None


def _side(text: str, relay: Any, udp_note: str = "") -> str:
    return text + udp_note if relay is None else _stream_verb(relay)


# ---------------------------------------------------------------- fly, replay, demo
def fly(args: argparse.Namespace) -> int:
    import asyncio

    from quadmrac_offboard.common.config import load_config
    from quadmrac_offboard.offboard.app import FlyApp, write_summary

    summary = checks.output_file(args.summary, "--summary")
    trace = checks.output_file(args.trace, "--trace")
    checks.output_file(args.tlog, "--tlog")
    link = _link(args.connect, "--connect")
    overrides: dict[str, Any] = {}
    if args.output:
        overrides["offboard"] = {"output": args.output}
    if args.gcs_allow:
        try:
            allow = [int(x) for x in args.gcs_allow.split(",") if x.strip()]
        except ValueError:
            raise checks.UsageError(
                f"--gcs-allow: expected system ids like 255,254, got {args.gcs_allow!r}"
            ) from None
        overrides.setdefault("offboard", {})["gcs_allow"] = allow
    cfg = load_config(_config_path(args.config, "px4.toml"), overrides or None)
    profile = _profile(args)
    app_cls: Any = FlyApp
    extra: dict[str, Any] = {}
    if profile is not None:
        if profile.has_vehicle_faults:
            LOG.warning(
                "%s: its sensor and plant faults are applied by the simulator (sim --faults), "
                "not here",
                args.faults,
            )
        extra["link_faults"] = profile
    if args.transport == "mavsdk":
        from quadmrac_offboard.offboard.mavsdk_link import MavsdkFlyApp

        app_cls = MavsdkFlyApp
        if profile is not None and profile.has_link_faults:
            raise checks.UsageError(
                "--faults with --transport mavsdk: MAVSDK owns its socket; put the proxy "
                "(quadmrac faults --profile FILE) between it and the vehicle instead"
            )
        extra = {}
    try:
        app = app_cls(
            cfg,
            connect=link,
            tlog=args.tlog,
            duration_s=args.duration,
            progress=progress_wanted(args.quiet),
            trace=trace,
            keep_trace=False,
            **_signing(args),
            **extra,
        )
    except ValueError as exc:
        raise checks.UsageError(str(exc)) from None
    scheduling = _promote(args.rt or "off")
    try:
        doc = asyncio.run(app.run(handle_signals=True))
    except OSError as exc:
        raise QuadmracError(f"--connect {args.connect}: {exc.strerror or exc}") from None
    doc["scheduling"] = scheduling
    if summary is not None:
        write_summary(doc, summary)
    if doc["interrupted"]:
        what = doc["hand_over"]["confirmed"] if doc.get("hand_over") else None
        LOG.warning("interrupted%s", f" (vehicle in {what})" if what else "")
        if doc["error"]:
            LOG.error("%s", doc["error"])
        return 130
    if doc["error"]:
        LOG.error("%s", doc["error"])
        return 1
    return 0


def replay(args: argparse.Namespace) -> int:
    from quadmrac_offboard.common.config import load_config
    from quadmrac_offboard.replay import run_replay, stream

    path = checks.input_file(args.file, "FILE")
    if args.stream:
        if not args.connect:
            raise checks.UsageError("--stream needs --connect udpout:HOST:PORT")
        spec = _link(args.connect, "--connect")
        if spec.kind not in ("udpout", "tcp", "serial"):
            raise checks.UsageError(
                f"--connect: --stream sends, so use udpout:HOST:PORT, tcp:HOST:PORT or a "
                f"serial port, not {spec.kind}"
            )
        stream(str(path), spec, args.speed, args.sysid, args.quiet)
        return 0
    if not args.out:
        raise checks.UsageError("replay needs --out DIR (or --stream --connect URL)")
    out = checks.output_dir(args.out)
    cfg = load_config(_config_path(args.config, "demo.toml"))
    return run_replay(
        cfg,
        str(path),
        out,
        args.sysid,
        progress_wanted(args.quiet),
        args.reference,
        fmt=args.format,
        dpi=args.dpi,
        strict=args.strict,
    )


def demo(args: argparse.Namespace) -> int:
    from quadmrac_offboard.cli.demo import run_demo

    checks.output_dir(args.out)
    return run_demo(args)
