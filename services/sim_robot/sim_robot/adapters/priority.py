"""The CPU priority of the simulation's own threads.

Linux keeps a nice value per thread (``setpriority`` on a thread id), so a robot's motion,
camera and planner threads can run below its action servers, which answer langnav at the
process's priority: on a host shared with langnav, the simulated robots' computation then
yields to langnav's while a goal is still accepted at once, as a real robot's own computer
would accept it.
"""

from __future__ import annotations

import logging
import os
import sys
import threading

log = logging.getLogger(__name__)

MAX_NICE = 19


def lower_this_thread(increment: int) -> None:
    """Raise the calling thread's nice value by ``increment`` (capped at 19); 0 leaves it.

    Linux only: elsewhere a thread id given to ``setpriority`` is taken for a process id.
    """
    if increment <= 0:
        return
    if not sys.platform.startswith("linux"):
        log.warning("background_nice is for Linux; this thread keeps its priority")
        return
    tid = threading.get_native_id()
    try:
        nice = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(MAX_NICE, nice + increment))
    except OSError as exc:
        log.warning(
            "thread %s keeps its priority (nice +%d refused: %s)",
            threading.current_thread().name,
            increment,
            exc,
        )
