"""Monte Carlo sweeps: a TOML spec (grid and Latin-hypercube axes over any config,
fault-profile and plant-uncertainty field, N seeds per point) run in chunks on Dask, one
Parquet row per run, resumable, and plotted as heat maps.

Modules, in the order a sweep passes through them:

- ``fields``: field paths (``mrac.sigma``, ``mrac.gamma[0]``, ``mrac.gamma*``,
  ``faults.link.loss``, ``uncertainty.inertia``, ``tag.level``) and how a value is set.
- ``uncertainty``: the true vehicle against the nominal one the controller is designed for.
- ``spec``: the spec file, checked field by field (errors name the file and the field).
- ``sampling``: grid products, linked axes and the seeded Latin hypercube.
- ``plan``: every point built and validated, the runs (point x seed) and their chunks.
- ``chunks``: what a task carries to a worker and back, and how big a chunk is.
- ``runners``: what a worker does with a chunk: the batch kernel or the virtual-clock flight.
- ``storage``: the output directory: manifest, atomic per-chunk Parquet files, the dataset.
- ``engine``: in this process, on a local Dask cluster, or on an existing one.
- ``plots``: heat maps over two axes (median and worst over seeds), divergence marked.

Nothing here imports dask or pyarrow at module level: ``engine`` and ``storage`` import
them when a sweep runs (the ``sweep`` extra: ``pip install 'quadmrac[sweep]'``).
"""

from __future__ import annotations
