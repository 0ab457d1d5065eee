"""What LLVM made of the lane kernel: packed (SIMD) against scalar float64 instructions
per compiled function of quadmrac_offboard/experiments/lane_kernel.py (issue 23).

Run: python benchmarks/lanes_asm.py  (compiles afresh into a temporary numba cache, since
numba shows no assembly for cached code: a few minutes). Counts, per function, the packed
float64 arithmetic (vaddpd/vmulpd/...) by register width (xmm: 2 doubles, ymm: 4 with AVX2,
zmm: 8 with AVX-512, where LLVM's host CPU has it), the scalar arithmetic on one double
(vaddsd/vmulsd/...), and libm calls.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
from typing import Any

os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="lanes_asm_")

import numpy as np

_ARITH = r"(add|sub|mul|div|sqrt|max|min|blendv|and|cmp\w*|fmadd\w*)"


WIDTHS = ("xmm", "ymm", "zmm")


def counts(asm: str) -> tuple[dict[str, int], int, int]:
    """(packed double ops by register width, scalar double ops, sin/cos calls) in an
    assembly listing."""
    packed = dict.fromkeys(WIDTHS, 0)
    scalar = 0
    for line in asm.splitlines():
        op = line.strip().split(None, 1)
        if not op:
            continue
        if re.fullmatch(rf"v{_ARITH}pd", op[0]):
            # the widest register named is the operation's width (a compare into a mask
            # register, k0-k7, names only the sources)
            regs = re.findall(r"%?([xyz]mm)\d+", line)
            if regs:
                packed[max(regs, key=WIDTHS.index)] += 1
        elif re.fullmatch(rf"v{_ARITH}sd", op[0]):
            scalar += 1
    calls = len(re.findall(r"call\w*\s+\S*(sin|cos)\b", asm))
    return packed, scalar, calls


def main() -> None:
    from quadmrac_offboard.common.config import load_config
    from quadmrac_offboard.experiments import lane_kernel as lk
    from quadmrac_offboard.experiments.kernel import SCRATCH_SHAPE, WORK_SHAPE
    from quadmrac_offboard.experiments.simulate import lane_arguments, prepare
    from sim_bridge.disturbances import N_DR

    cfg = load_config().replace(run__dt_s=0.001, run__control_period_s=0.001, run__duration_s=0.1)
    ris = [prepare(cfg.replace(run__seed=s)) for s in range(lk.LANES)]
    a = lane_arguments(ris, [tuple(ris[0].ctrl.axp[:, 7])], True)
    args: tuple[Any, ...] = (
        *a[:9],
        a[9][0],
        bool(a[10][0]),
        a[11],
        a[12],
        np.zeros(lk.G_SIZE),
        np.zeros((lk.LANES, N_DR)),
        np.zeros(WORK_SHAPE),
        np.zeros(SCRATCH_SHAPE),
        np.zeros(lk.LANES, np.uint64),
        np.zeros(lk.LANES, np.uint64),
        np.zeros(2, np.int64),
    )
    lk.run_lane_group(*args)
    import llvmlite.binding as ll  # type: ignore[import-untyped]

    print(f"LANES = {lk.LANES}; host CPU {ll.get_host_cpu_name()}; float64 arithmetic per function")
    print(
        f"{'function':<18} {'packed xmm':>10} {'ymm':>6} {'zmm':>6} {'scalar':>7} "
        f"{'sin/cos calls':>13}"
    )
    for name in (
        "_plant_lanes",
        "_roll_lanes",
        "_pitch_lanes",
        "_yaw_lanes",
        "_control_lanes",
        "_track_lanes",
        "_sample_lanes",
        "run_lane_group",
    ):
        f = getattr(lk, name)
        if not f.signatures:
            print(f"{name:<18} (not compiled)")
            continue
        p, s, c = counts(f.inspect_asm(f.signatures[0]))
        print(f"{name:<18} {p['xmm']:>10} {p['ymm']:>6} {p['zmm']:>6} {s:>7} {c:>13}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
