"""Real-time scheduling of the control thread: a period that must start within a millisecond on a loaded host.

On Linux a thread under ``SCHED_FIFO`` runs before every normal thread the moment it wakes, so
the 500 Hz loop's period error no longer depends on what else the machine runs (the perception
process, a browser, a build). ur-rtde's own control interface offers the same (its
``rt_priority``). The loop sleeps most of each period, and the kernel keeps 5 % of every
second for normal threads (``sched_rt_runtime_us``), so a runaway loop cannot freeze the
machine. Setting it needs root or ``CAP_SYS_NICE``; without either, the run goes on under the
normal scheduler and says so.
"""

from __future__ import annotations

import contextlib
import gc
import os
from typing import Iterator


@contextlib.contextmanager
def realtime_thread(priority: int | None) -> Iterator[str]:
    """Run the calling thread under ``SCHED_FIFO`` at ``priority`` (1–99) inside the block.

    Yields what the thread got, in words: ``"SCHED_FIFO 20"``, or ``"normal"`` with the reason
    when it was not asked for or not allowed. The thread's policy is restored afterwards.

    Examples
    --------
    >>> with realtime_thread(None) as got:
    ...     got
    'normal'
    """
    if priority is None:
        yield "normal"
        return
    if not hasattr(os, "sched_setscheduler"):
        yield "normal (SCHED_FIFO is Linux only)"
        return
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # 0: this thread
    except PermissionError:
        yield ("normal (control.realtime_priority needs root or CAP_SYS_NICE: run as root, or grant it with "
               "`setcap cap_sys_nice+ep` on the Python binary, or leave it out)")
        return
    try:
        yield f"SCHED_FIFO {priority}"
    finally:
        os.sched_setscheduler(0, before[0], before[1])


@contextlib.contextmanager
def frozen_heap() -> Iterator[int]:
    """Keep the objects that exist now out of the garbage collector's full passes inside the block.

    CPython's oldest-generation collection walks every tracked object: with MuJoCo, OpenCV and
    the web console loaded that is 50–90 ms (measured on this host), one pause longer than the
    control watchdog's 50 ms, which ended a console-driven twin run in FAULT
    ``watchdog_missed``. Everything set up before the loop is moved to the permanent
    generation (``gc.freeze``), so a collection during the run walks only what the run made.
    Yields the number of objects frozen; they are returned to the collector afterwards.
    Freezing is a list splice, not a collection: no pause where it is entered (garbage
    already there waits for the end of the block).

    Examples
    --------
    >>> import gc
    >>> with frozen_heap() as n:
    ...     n > 0 and gc.get_freeze_count() > 0
    True
    >>> gc.get_freeze_count()
    0
    """
    gc.freeze()
    try:
        yield gc.get_freeze_count()
    finally:
        gc.unfreeze()


def try_realtime_process(priority: int) -> bool:
    """Put the calling thread (and the threads it starts afterwards) under ``SCHED_FIFO`` for good.

    Returns whether it was allowed; without root or ``CAP_SYS_NICE`` nothing changes.
    """
    if not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return False
    return True


__all__ = ["frozen_heap", "realtime_thread", "try_realtime_process"]
