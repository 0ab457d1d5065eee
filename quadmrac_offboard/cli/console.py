"""What the command line says on stderr: ``logging`` for every subcommand (``-v`` adds
detail, ``-q`` keeps only warnings and errors: one meaning of quiet everywhere) and
progress bars, drawn only on a terminal (a log file gets no ``\\r`` updates)."""

from __future__ import annotations

import logging
import sys
from typing import Any

# The packages whose loggers the command line shows (module loggers are __name__).
PACKAGES = ("quadmrac_offboard", "sim_bridge")


class _Format(logging.Formatter):
    def __init__(self, command: str) -> None:
        super().__init__()
        self.prefix = f"quadmrac {command}: " if command else "quadmrac: "

    def format(self, record: logging.LogRecord) -> str:
        kind = "" if record.levelno < logging.WARNING else f"{record.levelname.lower()}: "
        return f"{self.prefix}{kind}{record.getMessage()}"


class _AboveTheBars(logging.Handler):
    """Writes each line through tqdm, which lifts any progress bar out of its way."""

    def emit(self, record: logging.LogRecord) -> None:
        from tqdm import tqdm

        try:
            tqdm.write(self.format(record), file=sys.stderr)
        except Exception:  # a closed stderr must not end the run
            self.handleError(record)


def setup_logging(command: str, verbose: int = 0, quiet: bool = False) -> None:
    """Log to stderr: INFO by default, DEBUG with -v, WARNING with -q."""
    level = logging.WARNING if quiet else (logging.DEBUG if verbose else logging.INFO)
    handler = _AboveTheBars()
    handler.setFormatter(_Format(command))
    for name in PACKAGES:
        log = logging.getLogger(name)
        log.handlers[:] = [handler]
        log.setLevel(level)
        log.propagate = False


def progress_wanted(quiet: bool) -> bool:
    """Progress bars only on a terminal, and not with -q."""
    return not quiet and sys.stderr.isatty()


def progress_bar(enabled: bool, **kw: Any) -> Any:
    """A tqdm bar on stderr, or a disabled one (same interface, draws nothing)."""
    from tqdm import tqdm

    return tqdm(file=sys.stderr, disable=not enabled, **kw)
