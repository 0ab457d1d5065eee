"""``quadmrac sweep --spec FILE --out DIR`` and ``quadmrac sweep plot DIR``.

The parser's lines are here (``add_parser``); the work is in quadmrac_offboard/sweep/.
Nothing heavy is imported until a subcommand runs (``quadmrac --help`` loads no Dask).
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from quadmrac_offboard.cli import checks
from quadmrac_offboard.cli.console import progress_bar, progress_wanted

LOG = logging.getLogger(__name__)


def add_parser(
    sub: Any, common: argparse.ArgumentParser, figures: Callable[[argparse.ArgumentParser], None]
) -> None:
    sw = sub.add_parser(
        "sweep",
        parents=[common],
        help="Monte Carlo sweeps on Dask (--spec FILE --out DIR), and their heat maps (plot)",
    )
    sw.add_argument("--spec", default=None, help="sweep spec (TOML file or bundled name)")
    sw.add_argument("--out", default=None, help="output directory (resumed if it holds the sweep)")
    sw.add_argument(
        "--scheduler",
        default="local",
        help="local: a Dask cluster on this machine's cores (default); tcp://HOST:PORT: an "
        "existing Dask scheduler; none: every run in this process, without Dask",
    )
    sw.add_argument(
        "--workers", type=int, default=None, help="local cluster: worker processes (default: cores)"
    )
    sw.add_argument(
        "--restart",
        action="store_true",
        help="if --out holds a different sweep, delete its results and start this one there",
    )
    ssub = sw.add_subparsers(dest="sweep_command", metavar="SUBCOMMAND")
    pl = ssub.add_parser(
        "plot", parents=[common], help="heat maps over two axes: median and worst over seeds"
    )
    pl.add_argument("dir", help="a sweep's output directory")
    pl.add_argument("--x", default=None, help="field on the x axis (default: the first axis)")
    pl.add_argument("--y", default=None, help="field on the y axis (default: the second axis)")
    pl.add_argument(
        "--facet", default=None, help="one panel per value of this field (default: the third axis)"
    )
    pl.add_argument(
        "--metric",
        action="append",
        default=None,
        help="column to map (repeatable; default: true_e_rms and theta_hat_peak)",
    )
    pl.add_argument("--out", default=None, help="where the images go (default: DIR/plots)")
    pl.add_argument("--title", default=None, help="figure title prefix (default: the sweep's name)")
    pl.add_argument(
        "--broken-above",
        type=float,
        default=None,
        metavar="RAD",
        help="mark runs whose true tracking error is at least this as broken, like diverged ones",
    )
    figures(pl)
    sw.set_defaults(func=sweep)


def _bar(quiet: bool) -> tuple[Any, Callable[[int, int], None]]:
    """A bar of runs with tqdm's ETA; runs done before this call (a resumed sweep) are its
    ``initial``, so they do not count in the rate."""
    bar = progress_bar(progress_wanted(quiet), total=0, desc="sweep", unit="run")
    first = [True]

    def progress(done: int, total: int) -> None:
        if first[0]:
            first[0] = False
            bar.reset(total=total)
            bar.initial = done
        bar.n = done
        bar.refresh()

    return bar, progress


def sweep(args: argparse.Namespace) -> int:
    if args.sweep_command == "plot":
        return plot(args)
    if not args.spec or not args.out:
        raise checks.UsageError("sweep needs --spec FILE and --out DIR (or: sweep plot DIR)")
    if args.workers is not None and args.workers < 1:
        raise checks.UsageError(f"--workers: expected a count >= 1, got {args.workers}")
    if args.workers is not None and args.scheduler != "local":
        LOG.warning("--workers sizes a local cluster; %s has its own workers", args.scheduler)
    from quadmrac_offboard.sweep.engine import run_plan
    from quadmrac_offboard.sweep.plan import make_plan
    from quadmrac_offboard.sweep.spec import load_spec, resolve_spec

    spec = load_spec(resolve_spec(args.spec))
    out = checks.output_dir(args.out)
    plan = make_plan(spec)
    LOG.info(
        "%s: %d points x %d seeds = %d runs in %d chunks (%s runner)",
        spec.name,
        len(plan.points),
        len(plan.seeds),
        plan.n_runs,
        len(plan.chunks),
        plan.runner,
    )
    bar, progress = _bar(args.quiet)
    with bar:
        o = run_plan(
            plan,
            out,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=progress,
            restart=args.restart,
        )
    rate = o.simulated_s / o.engine_wall_s if o.engine_wall_s > 0 and o.simulated_s else 0.0
    if o.chunks_computed == 0:
        print(f"{o.n_runs} runs: all done already in {out} (nothing run)")
    else:
        print(
            f"{o.n_runs} runs in {o.n_chunks} chunks: {o.chunks_computed} computed now"
            + (f" ({o.chunks_before} done before)" if o.chunks_before else "")
            + f", {o.wall_s:.1f} s wall, {rate:,.0f} simulated s per wall s on "
            f"{o.workers} worker(s) ({o.scheduler})"
        )
    print(f"wrote {out / 'runs'} (one Parquet row per run), {out / 'manifest.json'}")
    return 0


def plot(args: argparse.Namespace) -> int:
    from quadmrac_offboard.sweep.plots import plot_sweep

    d = Path(args.dir)
    if not (d / "manifest.json").is_file():
        raise checks.UsageError(f"sweep plot {d}: not a sweep's output directory (no manifest)")
    out = checks.output_dir(args.out) if args.out else checks.output_dir(d / "plots")
    files = plot_sweep(
        d,
        out,
        x=args.x,
        y=args.y,
        facet=args.facet,
        metrics=args.metric,
        fmt=args.format,
        dpi=args.dpi,
        title=args.title,
        broken_above=args.broken_above,
    )
    for f in files:
        print(f"wrote {f}")
    return 0
