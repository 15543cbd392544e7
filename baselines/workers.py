"""Process pools whose workers end with their parent, killed or not.

:func:`worker_pool` is the pool of the evaluation and the stress test; :func:`sigterm_as_exit` turns SIGTERM
into an exception so that a terminated CLI cleans up its pool (and its staging folder) on the way out.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from typing import Any

__all__ = ["worker_pool", "sigterm_as_exit", "process_alive"]

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def process_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (one of another user counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _end_with_parent(parent: int) -> None:
    """Pool initializer: one BLAS thread, and this worker ends when ``parent`` (the process that started the
    pool) does.

    On Linux the kernel kills the worker when its parent dies (``prctl(PR_SET_PDEATHSIG)``); everywhere a daemon
    thread also ends it once it is re-parented or ``parent`` is gone (a fork server between them, the parent
    dead before this ran, no prctl).
    """
    from baselines.episodes import single_blas_thread

    single_blas_thread()
    if sys.platform.startswith("linux") and os.getppid() == parent:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    threading.Thread(target=_watch_parent, args=(parent, os.getppid()), name="watch-parent", daemon=True).start()


def _watch_parent(parent: int, ppid: int) -> None:
    while os.getppid() == ppid and process_alive(parent):
        time.sleep(0.2)
    os._exit(1)


@contextmanager
def worker_pool(workers: int) -> Iterator[ProcessPoolExecutor]:
    """A process pool whose workers end with this process (:func:`_end_with_parent`); on any exception
    here (KeyboardInterrupt, SystemExit from SIGTERM under :func:`sigterm_as_exit`) the workers are terminated
    at once instead of finishing their jobs.
    """
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_end_with_parent, initargs=(os.getpid(),))
    try:
        yield pool
    except BaseException:
        processes = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        for process in processes:
            process.join(timeout=5)
        raise
    pool.shutdown(wait=True)


def _terminate(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)


@contextmanager
def sigterm_as_exit() -> Iterator[None]:
    """In the block, SIGTERM raises ``SystemExit(128 + SIGTERM)``, so that :func:`worker_pool` and
    :func:`~baselines.outputs.staged_folder` clean up; the previous handler is put back after it. Off the main
    thread (where no handler can be set) nothing changes.
    """
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if in_main_thread else None
    try:
        yield
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)
