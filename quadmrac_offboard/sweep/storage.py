"""A sweep's output directory: the manifest, the spec, and one Parquet file per chunk.

::

    DIR/manifest.json       the plan: digest, runner, seeds, chunks, columns (written once)
    DIR/spec.toml           the spec as given
    DIR/runs/chunk-000012.parquet   the rows of chunk 12 (one per run)
    DIR/sweep.json          written when every chunk is in: counts, timing

Only the process that started the sweep writes here (workers send their rows back), so the
directory needs no shared file system. A chunk file is written beside its final name,
flushed to disk and renamed over it: it is there whole or not at all, and a chunk is done
exactly when its file is. ``DIR/runs`` is a Parquet dataset (``pyarrow.parquet.read_table``,
``pandas.read_parquet``, ``dask.dataframe.read_parquet`` read it as one table); files
starting with ``.`` (a write cut short) are ignored by those readers and removed here.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from quadmrac_offboard.common.errors import QuadmracError
from quadmrac_offboard.sweep.plan import PLAN_FORMAT, Plan
from quadmrac_offboard.sweep.runners import ID_COLUMNS, result_columns

if TYPE_CHECKING:
    import pyarrow as pa

MANIFEST = "manifest.json"
RUNS = "runs"
FORMAT = f"quadmrac-sweep/{PLAN_FORMAT}"


class SweepStoreError(QuadmracError):
    """The output directory holds something other than this sweep."""


def _arrow() -> Any:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover - the sweep extra is missing
        raise QuadmracError(
            "quadmrac sweep writes Parquet: pip install 'quadmrac[sweep]' (pyarrow)"
        ) from None
    return pa, pq


def _arrow_type(pa: Any, kind: str) -> Any:
    return {
        "bool": pa.bool_(),
        "int64": pa.int64(),
        "float64": pa.float64(),
        "string": pa.string(),
        "json": pa.string(),
    }[kind]


def columns_of(plan: Plan) -> dict[str, str]:
    """Every column of the dataset and its type: ids, block, the point's fields, results."""
    cols: dict[str, str] = dict(ID_COLUMNS)
    cols["block"] = "string"
    for c, kind in plan.field_columns.items():
        if c in cols:
            raise QuadmracError(f"{plan.spec.path}: a field column is named {c!r}")
        cols[c] = kind
    for c, kind in result_columns(plan.runner).items():
        cols.setdefault(c, kind)
    return cols


def chunk_name(i: int) -> str:
    return f"chunk-{i:06d}.parquet"


class SweepStore:
    """The output directory of one plan."""

    def __init__(self, out: str | Path, plan: Plan) -> None:
        self.out = Path(out)
        self.plan = plan
        self.runs = self.out / RUNS
        self.columns = columns_of(plan)
        pa, _ = _arrow()
        self.schema = pa.schema([(c, _arrow_type(pa, k)) for c, k in self.columns.items()])

    # ------------------------------------------------------------------ manifest
    def manifest(self) -> dict[str, Any]:
        p = self.plan
        return {
            "format": FORMAT,
            "name": p.spec.name,
            "description": p.spec.settings.description,
            "digest": p.digest,
            "runner": p.runner,
            "config": str(p.spec.config_path),
            "n_points": len(p.points),
            "seeds": list(p.seeds),
            "n_runs": p.n_runs,
            "chunks": [list(c) for c in p.chunks],
            "fields": p.field_columns,
            "columns": self.columns,
        }

    def open(self, restart: bool = False) -> set[int]:
        """Create the directory for this plan, or check it continues it; the chunks done.

        A directory holding a different sweep is refused (``restart``: its chunks are
        removed and this sweep starts over there)."""
        self.out.mkdir(parents=True, exist_ok=True)
        self.runs.mkdir(exist_ok=True)
        mpath = self.out / MANIFEST
        if mpath.exists():
            try:
                old = json.loads(mpath.read_text())
            except (OSError, ValueError) as exc:
                raise SweepStoreError(f"{mpath}: unreadable manifest ({exc})") from None
            if old.get("digest") != self.plan.digest:
                if not restart:
                    raise SweepStoreError(
                        f"{self.out} holds another sweep ({old.get('name')!r}, a different "
                        "spec, base config or code of the plan): use a new --out, or remove it"
                    )
                for f in self.runs.glob("*.parquet"):
                    f.unlink()
                (self.out / "sweep.json").unlink(missing_ok=True)
                mpath.unlink()
        if not mpath.exists():
            _atomic_write(mpath, (json.dumps(self.manifest(), indent=1) + "\n").encode())
            _atomic_write(self.out / "spec.toml", self.plan.spec.text.encode())
        for stale in self.runs.glob(".*"):
            stale.unlink(missing_ok=True)  # a write cut short by an interrupt
        return self.done()

    def done(self) -> set[int]:
        """Chunks whose file is complete (the right number of rows)."""
        _, pq = _arrow()
        out: set[int] = set()
        for i, (a, b) in enumerate(self.plan.chunks):
            f = self.runs / chunk_name(i)
            if not f.exists():
                continue
            try:
                ok = pq.read_metadata(f).num_rows == b - a
            except Exception:  # a damaged file is redone
                ok = False
            if ok:
                out.add(i)
            else:
                f.unlink()
        return out

    # ------------------------------------------------------------------ chunks
    def table(self, chunk: int, rows: list[dict[str, Any]]) -> pa.Table:
        """A chunk's rows with the point's fields, in the dataset's schema."""
        pa, _ = _arrow()
        full = []
        for r in rows:
            point = self.plan.points[r["point"]]
            row = dict(r)
            row["block"] = point.block
            for c, v in point.values.items():
                row[c] = json.dumps(v) if self.columns[c] == "json" else v
            full.append(row)
        return pa.Table.from_pylist(full, schema=self.schema)

    def write(
        self, chunk: int, rows: list[dict[str, Any]], meta: dict[str, Any] | None = None
    ) -> Path:
        """Write one chunk's file atomically."""
        _, pq = _arrow()
        a, b = self.plan.chunks[chunk]
        runs = [r["run"] for r in rows]
        if sorted(runs) != list(range(a, b)):
            raise SweepStoreError(
                f"chunk {chunk}: rows for runs {runs[:3]}..., expected {a}-{b - 1}"
            )
        t = self.table(chunk, sorted(rows, key=lambda r: r["run"]))
        if meta:
            t = t.replace_schema_metadata({"quadmrac": json.dumps(meta)})
        final = self.runs / chunk_name(chunk)
        tmp = self.runs / f".{final.name}.{os.getpid()}.tmp"
        with open(tmp, "wb") as fh:
            pq.write_table(t, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, final)
        return final

    def finish(self, info: dict[str, Any]) -> None:
        doc = {"name": self.plan.spec.name, "digest": self.plan.digest, **info}
        doc["finished_utc"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        _atomic_write(self.out / "sweep.json", (json.dumps(doc, indent=1) + "\n").encode())


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def read_manifest(out: str | Path) -> dict[str, Any]:
    p = Path(out) / MANIFEST
    if not p.is_file():
        raise QuadmracError(f"{out}: no {MANIFEST} (not a sweep's output directory)")
    doc: dict[str, Any] = json.loads(p.read_text())
    return doc


def read_results(out: str | Path, complete: bool = False) -> pa.Table:
    """The dataset of a sweep's output directory, sorted by run (``complete``: refuse a
    sweep with chunks missing)."""
    pa, pq = _arrow()
    man = read_manifest(out)
    runs = Path(out) / RUNS
    files = sorted(runs.glob("chunk-*.parquet"))
    if complete and len(files) < len(man["chunks"]):
        raise QuadmracError(
            f"{out}: {len(files)} of {len(man['chunks'])} chunks done: run the sweep again "
            "with the same --out to finish it"
        )
    if not files:
        schema = pa.schema([(c, _arrow_type(pa, k)) for c, k in man["columns"].items()])
        return schema.empty_table()
    t = pa.concat_tables([pq.read_table(f) for f in files])
    return t.sort_by("run").replace_schema_metadata(None)


def run_walls(out: str | Path) -> dict[int, float]:
    """Per run, its chunk's compute time divided among its runs (from the files' metadata)."""
    _, pq = _arrow()
    man = read_manifest(out)
    walls: dict[int, float] = {}
    for i, (a, b) in enumerate(man["chunks"]):
        f = Path(out) / RUNS / chunk_name(i)
        if not f.exists():
            continue
        meta = pq.read_schema(f).metadata or {}
        info = json.loads(meta.get(b"quadmrac", b"{}"))
        for r in range(a, b):
            walls[r] = float(info.get("compute_s", float("nan"))) / (b - a)
    return walls
