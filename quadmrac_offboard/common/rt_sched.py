"""Real-time scheduling for the processes that keep a wall clock (the real-time vehicle,
the controller beside it).

PX4 on Linux starts its tasks with SCHED_FIFO and falls back, with a warning, where the
kernel refuses it (platforms/posix/src/px4/common/tasks.cpp: px4_task_spawn_cmd sets
SCHED_DEFAULT, SCHED_FIFO on posix, on the thread's attributes and creates the thread
again without them on EPERM). The same here, for
the whole process: under the GIL the thread that keeps the clock is the thread that does
the tick's work, so one process-wide policy is the one that matters. Where SCHED_FIFO is
refused the fallback is the lowest nice value allowed; where that is refused too, the
process stays as it was. What was obtained is returned as a line for the report.

The spin-waits that are left (the last 100 µs before a tick, the lockstep busy poll) are
bounded, and Linux throttles real-time tasks to ``sched_rt_runtime_us`` of each second
(95 % by default), so a FIFO process cannot lock a core up.
"""

from __future__ import annotations

import contextlib
import os

POLICIES = ("auto", "fifo", "nice", "off")
FIFO_PRIORITY = 40  # below threaded interrupt handlers (50): the network still comes first
NICE = -10


def _fifo(priority: int) -> str | None:
    """SCHED_FIFO at ``priority``, or the reason it was refused."""
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO not on this platform"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return f"SCHED_FIFO refused ({exc.strerror or exc})"
    # Linux applies a policy to one thread: the threads started at import (by libraries)
    # get it too, or one of them holding the GIL at normal priority would stall the clock
    # behind the load (priority inversion). Threads started later inherit it.
    for tid in _threads():
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    return None


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return []


def _nice(value: int) -> str | None:
    try:
        os.setpriority(os.PRIO_PROCESS, 0, value)
    except (OSError, AttributeError) as exc:
        return f"nice {value} refused ({getattr(exc, 'strerror', None) or exc})"
    for tid in _threads():  # per thread on Linux too
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, tid, value)
    return None


def promote(policy: str, priority: int = FIFO_PRIORITY) -> str:
    """Raise this process's scheduling as ``policy`` asks (one of POLICIES) and say what
    it got: ``auto`` is SCHED_FIFO where permitted, else nice -10 where permitted, else
    nothing; ``fifo`` and ``nice`` ask for that one only."""
    if policy not in POLICIES:
        raise ValueError(f"scheduling {policy!r}: one of {', '.join(POLICIES)}")
    if policy == "off":
        return "normal (not asked)"
    why: list[str] = []
    if policy in ("auto", "fifo"):
        err = _fifo(priority)
        if err is None:
            return f"SCHED_FIFO priority {priority}"
        why.append(err)
    if policy in ("auto", "nice"):
        err = _nice(NICE)
        if err is None:
            return f"nice {NICE}" + (f" ({why[0]})" if why else "")
        why.append(err)
    return "normal (" + "; ".join(why) + ")"


def current() -> str:
    """This process's policy as a word and its priority or nice value, for reports."""
    if hasattr(os, "sched_getscheduler") and os.sched_getscheduler(0) == os.SCHED_FIFO:
        return f"SCHED_FIFO priority {os.sched_getparam(0).sched_priority}"
    return f"normal, nice {os.getpriority(os.PRIO_PROCESS, 0)}"
