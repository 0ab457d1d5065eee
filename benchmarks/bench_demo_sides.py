"""Each program's work per in-flight period as `quadmrac demo` flies it: two processes,
lockstep, real sockets on loopback.

    python benchmarks/bench_demo_sides.py [--runs 3] [--baseline DIR]

`quadmrac demo` (lockstep, its 50 s flight) runs with each program started through this
file, which times, in place, the calls that handle one datagram of the in-flight phase:
the controller's ``FlyApp._from_vehicle`` for the datagrams its in-flight path takes, the
vehicle's ``SimServer._receive`` for those its own path takes; and, inside them, the
send to the other program (the system call: ``FlyApp._to_vehicle``,
``SimServer._send_batches``). Printed per program: the median wall time of the handling,
of the send in it, and their difference (the program's own work per period, without the
system call), medians over the runs; and the flight's speed (summary.json). A timer costs
about 0.1 µs; nothing else is changed. Each program has a core of its own here, as in the
demo (both busy-poll), which an in-process benchmark (bench_controller_path.py,
bench_vehicle_path.py) does not give them: there the other program's work runs between
two periods in the same process and cools the caches.

``--baseline DIR``: the same measurement of another checkout (``git archive ... | tar -x -C
DIR``), run in turn with this tree's, run after run.
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

OUT_ENV = "QUADMRAC_BENCH_SIDES_OUT"  # where each program writes its timings (JSON)


def _timed(obj: Any, name: str, sink: list[int]) -> None:
    """``obj.name`` wrapped: the wall ns of each call appended to ``sink``."""
    fn = getattr(obj, name)
    clock = time.perf_counter_ns

    def wrapper(*a: Any) -> Any:
        t = clock()
        r = fn(*a)
        sink.append(clock() - t)
        return r

    setattr(obj, name, wrapper)


def _per_period(
    handle: list[int], sends: list[int], taken: list[bool], send_at: list[int]
) -> dict[str, float]:
    """Medians over the datagrams the in-flight path took, the first third left out
    (take-off)."""
    rows = [(h, s) for h, s, t in zip(handle, send_at, taken, strict=True) if t]
    rows = rows[len(rows) // 3 :]
    if not rows:
        return {"periods": 0}
    h = [r[0] / 1000 for r in rows]
    s = [sends[r[1]] / 1000 if r[1] >= 0 else 0.0 for r in rows]
    own = [a - b for a, b in zip(h, s, strict=True)]
    return {
        "periods": len(rows),
        "handle_us": statistics.median(h),
        "send_us": statistics.median(s),
        "own_us": statistics.median(own),
    }


def _instrument(side: str) -> None:
    """Wrap this program's calls (run as the demo's ``sim`` or ``fly``)."""
    handle: list[int] = []
    sends: list[int] = []
    taken: list[bool] = []
    send_at: list[int] = []  # per handled datagram: the index of its send, -1 for none

    def instrument(cls: Any, path_attr: str, send_name: str, handler_name: str) -> None:
        """``cls``'s instances, once built: ``send_name`` timed into ``sends``, each call of
        ``handler_name`` timed into ``handle`` with the index of its send and whether the
        in-flight path (``path_attr``) took it."""
        init = cls.__init__

        def timed_init(self: Any, *a: Any, **k: Any) -> None:
            init(self, *a, **k)
            path = getattr(self, path_attr)
            _timed(self, send_name, sends)
            handler = getattr(self, handler_name)

            def timed_handler(*args: Any) -> None:
                before = path.taken if path is not None else 0
                n = len(sends)
                t = time.perf_counter_ns()
                handler(*args)
                handle.append(time.perf_counter_ns() - t)
                send_at.append(len(sends) - 1 if len(sends) > n else -1)
                taken.append(path is not None and path.taken != before)

            setattr(self, handler_name, timed_handler)

        cls.__init__ = timed_init

    if side == "sim":
        from sim_bridge.server import SimServer

        instrument(SimServer, "steady", "_send_batches", "_receive")
    else:
        from quadmrac_offboard.offboard.app import FlyApp

        instrument(FlyApp, "fast", "_to_vehicle", "_from_vehicle")

    def dump() -> None:
        out = os.environ.get(OUT_ENV)
        if out:
            doc = _per_period(handle, sends, taken, send_at)
            Path(out, f"{side}.json").write_text(json.dumps(doc))

    atexit.register(dump)
    if side == "sim":  # the demo ends the vehicle with SIGTERM: exit through atexit
        import signal

        signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))


def _program(argv: list[str]) -> None:
    """Run as one of the demo's programs: ``--program sim|fly ARGS...``."""
    side = argv[0]
    _instrument(side)
    from quadmrac_offboard import cli

    sys.argv = ["quadmrac", *argv]
    cli.main()


def _demo(tree: Path, out: Path) -> dict[str, Any]:
    """One `quadmrac demo` of the checkout at ``tree``, its programs started by this file."""
    env = dict(os.environ, PYTHONPATH=str(tree), **{OUT_ENV: str(out)})
    me = str(Path(__file__).resolve())
    code = (
        "import sys; import quadmrac_offboard.cli.demo as D; from quadmrac_offboard import cli\n"
        f"D._cli = lambda *a: [sys.executable, {me!r}, '--program', *a]\n"
        f"sys.argv = ['quadmrac', 'demo', '--out', {str(out)!r}, '--quiet', '--no-compare']\n"
        "cli.main()\n"
    )
    subprocess.run(
        [sys.executable, "-c", code], cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL
    )
    summary = json.loads((out / "summary.json").read_text())
    sides = {s: json.loads((out / f"{s}.json").read_text()) for s in ("fly", "sim")}
    return {"speed": summary["speed_vs_real_time"], **sides}


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--program":
        _program(sys.argv[2:])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--baseline", help="another checkout to measure alongside, in turn")
    args = ap.parse_args()
    trees = {"this tree": Path(__file__).resolve().parent.parent}
    if args.baseline:
        trees["baseline"] = Path(args.baseline).resolve()
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in trees}
    for _ in range(args.runs):  # in turn, so both see the same load
        for name, tree in trees.items():
            with tempfile.TemporaryDirectory() as tmp:
                runs[name].append(_demo(tree, Path(tmp)))
    print(f"Python {sys.version.split()[0]}; `quadmrac demo` (lockstep, 50 s), {args.runs} runs")
    for name, rs in runs.items():
        speeds = ", ".join(f"{r['speed']:.1f}" for r in rs)
        print(f"{name}: flight {statistics.median(r['speed'] for r in rs):.1f}x ({speeds})")
        for side, label in (("fly", "controller"), ("sim", "vehicle")):
            got = {k: [r[side].get(k, 0.0) for r in rs] for k in ("handle_us", "send_us", "own_us")}
            med = {k: statistics.median(v) for k, v in got.items()}
            print(
                f"  {label:10}: per in-flight period {med['handle_us']:.1f} µs, of which the "
                f"send {med['send_us']:.1f} µs: its own work {med['own_us']:.1f} µs "
                f"(runs: {', '.join(f'{x:.1f}' for x in got['own_us'])}; "
                f"{rs[0][side].get('periods', 0)} periods)"
            )


if __name__ == "__main__":
    main()
