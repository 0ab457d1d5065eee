"""``quadmrac log info FILE`` and ``quadmrac log convert FILE --to csv|parquet``.

Both read any log replay reads (tlog, PX4 ULog, ArduPilot DataFlash; the format told by
the bytes) into the same sessions replay steps through. ``info`` says what the file holds;
``convert`` writes what replay would step on (time, the measurement, the recorded
setpoints and actuator controls) in replay's CSV columns (control/trace.py), the columns
the controller fills left NaN, so a converted log and a replay line up column by column.
Parquet needs pyarrow (``pip install 'quadmrac[parquet]'``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

from quadmrac_offboard.cli import checks

PARQUET_HINT = "--to parquet needs pyarrow: pip install 'quadmrac[parquet]' (or pyarrow)"
_FORMAT_NAMES = {"ulog": "PX4 ULog", "dataflash": "ArduPilot DataFlash", "tlog": "MAVLink tlog"}


def _read(args: argparse.Namespace) -> Any:
    from quadmrac_offboard.replay import read_any

    path = checks.input_file(args.file, "FILE")
    return read_any(path, args.sysid)


def info_doc(log: Any) -> dict[str, Any]:
    """What a log holds, as plain data (``log info --json``)."""
    from quadmrac_offboard.common.config import bundled_config_path, load_config
    from quadmrac_offboard.replay import rate_warning, session_rate, vehicle_warning

    v = log.vehicle
    rates = [session_rate(s) for s in log.sessions]
    period = load_config(bundled_config_path("demo.toml")).run.control_period_s
    warnings = [w for w in (vehicle_warning(log), rate_warning(log, rates, period)) if w]
    sessions = []
    for k, s in enumerate(log.sessions):
        dt = s.t_s[1:] - s.t_s[:-1]
        sessions.append(
            {
                "index": k,
                "time_boot_start_s": float(s.t_s[0]),
                "time_boot_end_s": float(s.t_s[-1]),
                "duration_s": s.duration_s,
                "samples": len(s),
                "attitude_rate_hz": rates[k],
                "armed_s": float(dt[s.armed[:-1]].sum()),
                "modes": [[round(t, 3), m] for t, m in s.modes],
                "sources": s.sources,
                "wall_start": None if math.isnan(s.wall_t0_s) else s.wall_t0_s,
            }
        )
    return {
        "file": log.path,
        "format": log.format,
        "bytes": Path(log.path).stat().st_size,
        "vehicle": {
            "autopilot": v.autopilot,
            "type": v.vehicle_type,
            "detail": v.detail,
            "sysid": v.sysid,
            "compid": v.compid,
        },
        "duration_s": log.duration_s,
        "sessions": sessions,
        "topics": {
            name: {"count": t.count, "rate_hz": t.rate_hz, "instances": t.instances}
            for name, t in log.topics.items()
        },
        "damage": log.damage,
        "notes": log.notes,
        "warnings": warnings,
        "reader": log.reader,
    }


def _rate(r: float) -> str:
    return f"{r:8.1f} Hz" if math.isfinite(r) else "       - "


def info_text(doc: dict[str, Any]) -> str:
    v = doc["vehicle"]
    who = f"system {v['sysid']}" if v["sysid"] is not None else "system unknown"
    if v.get("compid") is not None:
        who += f" component {v['compid']}"
    lines = [
        f"{doc['file']}: {_FORMAT_NAMES[doc['format']]}, {doc['bytes'] / 1e6:.2f} MB",
        f"vehicle: {v['autopilot']} {v['type']} ({v['detail'] or 'no detail'}), {who}",
        f"duration: {doc['duration_s']:.1f} s in {len(doc['sessions'])} session(s)",
    ]
    for s in doc["sessions"]:
        modes = ", ".join(m for _, m in s["modes"][:8]) or "unknown"
        if len(s["modes"]) > 8:
            modes += f", ... ({len(s['modes'])} in all)"
        lines.append(
            f"  session {s['index']}: time since boot {s['time_boot_start_s']:.3f}-"
            f"{s['time_boot_end_s']:.3f} s ({s['duration_s']:.1f} s), {s['samples']} attitude "
            f"samples at {s['attitude_rate_hz']:.1f} Hz, armed {s['armed_s']:.1f} s; "
            f"modes: {modes}"
        )
        lines.append("    from: " + ", ".join(f"{k} {src}" for k, src in s["sources"].items()))
    lines.append("damage: " + (json.dumps(doc["damage"]) if doc["damage"] else "none"))
    lines.extend(f"note: {n}" for n in doc["notes"])
    lines.extend(f"replay would warn: {w}" for w in doc["warnings"])
    topics = doc["topics"]
    where = "the vehicle's clock" if doc["format"] == "tlog" and doc["sessions"] else "log time"
    lines.append(f"{len(topics)} topics/messages (count and rate of the first instance, {where}):")
    width = max((len(n) for n in topics), default=10)
    for name, t in topics.items():
        inst = f"  x{t['instances']}" if t["instances"] > 1 else ""
        lines.append(f"  {name:<{width}} {t['count']:9d} {_rate(t['rate_hz'])}{inst}")
    return "\n".join(lines)


def info(args: argparse.Namespace) -> int:
    doc = info_doc(_read(args))
    print(json.dumps(doc, indent=2) if args.json else info_text(doc))
    return 0


def write_parquet(path: Path, rows: Any, meta: dict[str, Any]) -> None:
    """The rows under replay's column names (float64), the log's description as the
    file's key-value metadata (``quadmrac``: JSON)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from quadmrac_offboard.control.trace import TRACE_COLUMNS

    tab = pa.table({c: rows[:, i] for i, c in enumerate(TRACE_COLUMNS)})
    tab = tab.replace_schema_metadata({"quadmrac": json.dumps(meta)})
    pq.write_table(tab, path)


def convert(args: argparse.Namespace) -> int:
    src = checks.input_file(args.file, "FILE")
    ext = ".csv" if args.to == "csv" else ".parquet"
    out_path = Path(args.out) if args.out else Path(src.stem + ext)
    if out_path.resolve() == src.resolve():
        raise checks.UsageError(f"--out {out_path}: is the input file")
    out = checks.output_file(out_path, "--out")
    assert out is not None
    if args.to == "parquet":
        try:
            import pyarrow.parquet  # noqa: F401
        except ImportError:
            raise checks.UsageError(PARQUET_HINT) from None
    from quadmrac_offboard.replay import log_rows, session_offsets
    from quadmrac_offboard.results import write_trace_csv

    log = _read(args)
    if not log.sessions:
        raise checks.UsageError(f"{src}: no attitude samples in the log; nothing to convert")
    rows = log_rows(log)
    if args.to == "csv":
        write_trace_csv(out, rows)
    else:
        offsets = session_offsets(log.sessions)
        meta = {
            "file": log.path,
            "format": log.format,
            "vehicle": dataclasses.asdict(log.vehicle),
            "sessions": [
                {"t_start_s": off, "time_boot_start_s": float(s.t_s[0]), "samples": len(s)}
                for s, off in zip(log.sessions, offsets, strict=True)
            ],
            "damage": log.damage,
        }
        write_parquet(out, rows, meta)
    print(
        f"wrote {out}: {len(rows)} rows ({len(log.sessions)} session(s), "
        f"{log.duration_s:.1f} s) from {log.path} ({_FORMAT_NAMES[log.format]})"
    )
    return 0
