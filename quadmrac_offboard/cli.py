"""The ``quadmrac`` command line."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from quadmrac_offboard.errors import QuadmracError


def _reproduce(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from quadmrac_offboard.config import load_config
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
    from quadmrac_offboard.config import load_config
    from quadmrac_offboard.experiments.calibrate import SEEDS, TABLE1, calibrate, mean_norms

    base = load_config(args.config)
    scored = calibrate(base)
    print(f"objective over the mean of seeds {list(SEEDS)}; Table 1: {TABLE1}")
    for score, cand, ms in scored[: args.top]:
        vals = "  ".join(f"{ax} ‖e‖ {e:.2f} ‖Θ̃‖ {th:.2f}" for ax, (e, th) in mean_norms(ms).items())
        print(f"{score:8.4f}  {cand}  {vals}")
    return 0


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
