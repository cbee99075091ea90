"""Process pools whose workers never outlive the stage that started them.

A `concurrent.futures.ProcessPoolExecutor` worker whose parent is killed (`kill -9`,
the OOM killer, a closed terminal) is orphaned and goes on running its task: it
keeps a CPU busy and may go on writing files the next run must not see. Every
worker of `process_pool` therefore

- asks the kernel to SIGKILL it when its parent dies (Linux `prctl(PR_SET_PDEATHSIG)`),
  checking right after that the parent is still the stage (it may have died before);
- and, where that is unavailable (not Linux) or the parent is a fork server rather than
  the stage, watches the stage's pid from a daemon thread and exits at once when it is gone.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing.context import BaseContext

PR_SET_PDEATHSIG = 1
WATCH_S = 0.5  # how often a worker checks that the stage is alive (the fallback path)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _set_pdeathsig() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch(stage_pid: int) -> None:
    while True:
        if os.getppid() == 1 or not _alive(stage_pid):
            os._exit(1)  # the stage is gone: stop now, no cleanup that could write anything
        time.sleep(WATCH_S)


def die_with_parent(stage_pid: int) -> None:
    """A worker initializer: this process ends when `stage_pid` (the stage) does."""
    direct = os.getppid() == stage_pid
    if direct and _set_pdeathsig() and os.getppid() == stage_pid:
        return  # the kernel kills us with the parent (and the parent was alive after the request)
    if not _alive(stage_pid) or (direct and os.getppid() != stage_pid):
        os._exit(1)
    threading.Thread(target=_watch, args=(stage_pid,), name="die-with-parent", daemon=True).start()


def process_pool(max_workers: int, mp_context: BaseContext | None = None) -> ProcessPoolExecutor:
    """A process pool whose workers die with this process (see the module doc); mp_context: how they start (the platform's default)."""
    return ProcessPoolExecutor(max_workers=max_workers, mp_context=mp_context, initializer=die_with_parent, initargs=(os.getpid(),))
