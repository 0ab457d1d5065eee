"""Cheap checks of what a user typed, run before anything is computed: one line naming the
flag, the bad value and what is expected (the CLI exits 2 on them)."""

from __future__ import annotations

import argparse
import math
import os
import socket
import tempfile
from pathlib import Path

from quadmrac_offboard.common.errors import QuadmracError


class UsageError(QuadmracError):
    """A flag's value cannot be used (the message names the flag and what is expected)."""


def seconds(text: str) -> float:
    """argparse type: a duration in seconds, > 0 and finite."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds > 0, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected seconds > 0, got {text!r}")
    return v


def positive(text: str) -> float:
    """argparse type: a number > 0 and finite."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return v


def _writable_dir(d: Path, flag: str, what: str) -> None:
    try:
        fd, probe = tempfile.mkstemp(dir=d, prefix=".quadmrac-probe-")
    except OSError as exc:
        raise UsageError(f"{flag} {what}: cannot write in {d} ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)


def output_dir(path: str | Path, flag: str = "--out") -> Path:
    """An output directory: created (with its parents) if missing; not a file; writable."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{flag} {p}: exists and is not a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{flag} {p}: cannot create it ({exc.strerror})") from None
    _writable_dir(p, flag, str(p))
    return p


def output_file(path: str | Path | None, flag: str) -> Path | None:
    """An output file: its directory must exist and be writable; not a directory."""
    if path is None:
        return None
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{flag} {p}: is a directory, expected a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{flag} {p}: directory {parent} does not exist")
    _writable_dir(parent, flag, str(p))
    return p


def input_file(path: str | Path, flag: str) -> Path:
    """A file to read: it must exist and be a file."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{flag} {p}: is a directory, expected a file")
    if not p.is_file():
        raise UsageError(f"{flag} {p}: no such file")
    if not os.access(p, os.R_OK):
        raise UsageError(f"{flag} {p}: not readable")
    return p


def resolvable(host: str, flag: str) -> str:
    """A host name or address that resolves (names are looked up here, once)."""
    try:
        socket.getaddrinfo(host, None, socket.AF_INET)
    except (socket.gaierror, UnicodeError):
        raise UsageError(f"{flag}: unknown host {host!r}") from None
    return host
