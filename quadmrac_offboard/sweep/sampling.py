"""The points of a block: its grid's product, times a seeded Latin hypercube.

A point is the ordered list of (field, value) assignments that make it: the block's fixed
fields, one step of every grid axis (the first axis varies slowest), then one row of the
hypercube. With both, every grid point gets the same hypercube rows (the random axes are
compared at equal draws). The hypercube comes from ``numpy.random.default_rng`` seeded by
the spec's ``seed`` and the block's index: the same spec gives the same points anywhere.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from quadmrac_offboard.sweep.fields import FieldPath
from quadmrac_offboard.sweep.spec import Block

Assignments = tuple[tuple[FieldPath, Any], ...]


def latin_hypercube(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """n points in [0, 1)^d, one in each of the n strata of every dimension (McKay et al.
    1979): a random permutation of the strata per dimension, a uniform draw inside each."""
    u = np.empty((n, d))
    for j in range(d):
        u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return u


def block_points(block: Block, seed: int, index: int) -> list[Assignments]:
    """Every point of ``block`` (the ``index``-th of the spec) as its assignments."""
    rows: list[tuple[tuple[FieldPath, Any], ...]] = [()]
    if block.random:
        rng = np.random.default_rng([seed, index])
        u = latin_hypercube(block.samples, len(block.random), rng)
        rows = [
            tuple(
                (ax.field, _plain(ax.dist.value(float(u[i, j]))))
                for j, ax in enumerate(block.random)
            )
            for i in range(block.samples)
        ]
    steps = [[tuple(zip(ax.fields, step, strict=True)) for step in ax.values] for ax in block.grid]
    points: list[Assignments] = []
    for combo in itertools.product(*steps):
        grid_part = tuple(a for step in combo for a in step)
        for row in rows:
            points.append(block.fixed + grid_part + row)
    return points


def _plain(v: Any) -> Any:
    """numpy scalars as Python numbers (TOML-like values all the way down)."""
    return v.item() if isinstance(v, np.generic) else v
