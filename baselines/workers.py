"""Process pools that are safe with numba's thread pools, report a stuck worker, and end with their parent.

:func:`worker_pool` is the pool of the evaluation, the stress test and ``training.compare``;
:func:`sigterm_as_exit` turns SIGTERM into an exception so that a terminated CLI cleans up its pool (and its
staging folder) on the way out.

**No fork of a threaded parent.** The workers are never forked from the process that made the pool: that process
has usually run numba's parallel kernels already (the travel-time tables, ``@njit(parallel=True)``), whose
thread pool (OpenMP under the ``omp`` layer, TBB) does not survive a fork: a forked worker then waits forever
on a futex in its first parallel kernel, or GNU OpenMP kills it ("fork() called from a process already using GNU
OpenMP"). The workers start from a fork server instead (:data:`START_METHOD`: ``"forkserver"``, ``"spawn"``
where there is none), a clean single-threaded process started once (with :data:`PRELOAD` imported, so that a
worker starts in well under a second), so every numba threading layer (``omp``, ``tbb``, ``workqueue``) works.
The jobs and their results are pickled, as they always were; a job's function must be importable by the worker
(a module-level function of a module). A script run by path is not run again in the workers (as ``spawn`` would,
to find what it defines), so a script may call the evaluation at its top level; a job that refers to something
the script defines starts its workers with the script, which then needs the ``if __name__ == "__main__":`` guard.

**A stuck worker is reported, never waited on.** :meth:`WorkerPool.as_completed` watches the job each worker
runs: a worker that uses no CPU for ``stall_seconds`` (:data:`STALL_SECONDS`, the environment variable
``FLOWCOV_WORKER_STALL_SECONDS``; a deadlocked worker sleeps on a lock, a working one computes) raises
:class:`WorkerStalledError` naming the job, its worker and how long, and so does a job past ``timeout`` s of wall
time (none by default, ``FLOWCOV_WORKER_TIMEOUT``); a worker that dies raises :class:`WorkerDiedError` naming the
job it was running. The pool is then stopped (its workers terminated).

**Workers end with their parent.** On Linux the kernel kills a worker when the process that forked it dies
(``prctl(PR_SET_PDEATHSIG)``; the fork server itself exits when the pool's process does), and everywhere a daemon
thread ends it once the pool's process is gone.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "worker_pool",
    "WorkerPool",
    "WorkerStalledError",
    "WorkerDiedError",
    "START_METHOD",
    "STALL_SECONDS",
    "sigterm_as_exit",
    "process_alive",
]

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>

#: How the workers start: from a fork server where the platform has one (Linux, macOS), else spawned. Never
#: ``"fork"``: a fork of a process whose numba (OpenMP, TBB) threads have started hangs or is killed.
START_METHOD = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"

#: Modules the fork server imports once, so that a worker forked from it starts with them loaded.
PRELOAD = ("numpy", "scipy.spatial", "numba", "flowcov_env", "baselines.episodes", "baselines.references")


def _seconds_from_environment(name: str, default: float | None) -> float | None:
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{name} must be a number of seconds (0: off), got {text!r}") from None
    if not value >= 0 or value == float("inf"):
        raise ValueError(f"{name} must be a finite number of seconds ≥ 0 (0: off), got {text!r}")
    return value or None


#: Seconds a worker may run a job without using any CPU before the job is reported stalled (a deadlock: a
#: working worker computes). ``FLOWCOV_WORKER_STALL_SECONDS`` overrides it; 0 turns the watch off.
STALL_SECONDS = 120.0

#: CPU seconds a worker must use for its job to count as progressing (its parent-watching thread uses a few
#: milliseconds a minute).
PROGRESS_CPU_SECONDS = 0.05

#: How often the pool checks its workers, s.
POLL_SECONDS = 0.5


class WorkerStalledError(TimeoutError):
    """A worker made no progress on its job (no CPU for ``stall_seconds``) or ran past ``timeout``; names the job."""


class WorkerDiedError(RuntimeError):
    """A worker died (killed, out of memory, a crash in compiled code) while running a job; names the job."""


def process_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (one of another user counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of process ``pid`` (all its threads), s; None when it cannot be read."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as stream:
            fields = stream.read().rsplit(b")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime (fields 14, 15)
    except (OSError, IndexError, ValueError):
        pass
    try:
        import psutil

        times = psutil.Process(pid).cpu_times()
        return float(times.user + times.system)
    except Exception:  # noqa: BLE001 - no psutil, no such process, no access: unknown
        return None


# ------------------------------------------------------------------------------------------------ in the worker
_STARTED: Any = None  # the queue on which a worker says which job it starts


def _end_with_parent(parent: int, started: Any = None, forked_by_server: bool = False) -> None:
    """Pool initializer: one BLAS thread, the queue of started jobs, and this worker ends when ``parent`` (the
    process that made the pool) does.

    On Linux the kernel kills the worker when the process that forked it dies (``prctl(PR_SET_PDEATHSIG)``:
    the pool's process, or the fork server, which exits with it); everywhere a daemon thread also ends it once
    it is re-parented or ``parent`` is gone (the parent dead before this ran, no prctl).
    """
    global _STARTED
    from baselines.episodes import single_blas_thread

    _STARTED = started
    single_blas_thread()
    ppid = os.getppid()
    if sys.platform.startswith("linux") and (ppid == parent or forked_by_server):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        if os.getppid() != ppid:  # the parent died before the prctl took
            os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent, ppid), name="watch-parent", daemon=True).start()


def _watch_parent(parent: int, ppid: int) -> None:
    while os.getppid() == ppid and process_alive(parent):
        time.sleep(0.2)
    os._exit(1)


def _run_job(key: int, payload: bytes) -> Any:
    """In the worker: tell the pool that job ``key`` starts here, then run it (``payload``: the pickled
    function, arguments and keyword arguments).
    """
    if _STARTED is not None:
        _STARTED.put((key, os.getpid()))
    function, args, kwargs = pickle.loads(payload)
    return function(*args, **kwargs)


# ------------------------------------------------------------------------------------------------ the main module
_LOCAL = threading.local()


def _install_main_filter() -> None:
    """Wrap ``multiprocessing.spawn.get_preparation_data`` (once) so that, while this thread starts a worker with
    ``_LOCAL.without_main`` set, the worker does not run the main script again (``init_main_from_path``).

    A worker started by ``spawn`` or a fork server re-runs the main script (as ``__mp_main__``) so that functions
    defined there can be unpickled; a script that calls the evaluation at its top level, without an
    ``if __name__ == "__main__":`` guard, would then run it again in every worker, and fail. The pools here run
    library functions, so they start their workers without the script (unless a job refers to ``__main__``).
    Any other use of multiprocessing is unchanged.
    """
    from multiprocessing import spawn

    if getattr(spawn.get_preparation_data, "_flowcov_filter", False):
        return
    original = spawn.get_preparation_data

    def get_preparation_data(name: str, *args: Any, **kwargs: Any) -> dict[str, Any]:
        data = original(name, *args, **kwargs)
        if getattr(_LOCAL, "without_main", False):
            data.pop("init_main_from_path", None)
        return data

    get_preparation_data._flowcov_filter = True  # type: ignore[attr-defined]
    spawn.get_preparation_data = get_preparation_data


def _main_is_a_script() -> bool:
    """Whether ``__main__`` is a script run by path (``python script.py``), not a module (``python -m``)."""
    main = sys.modules.get("__main__")
    by_name = getattr(getattr(main, "__spec__", None), "name", None) is not None
    return not by_name and getattr(main, "__file__", None) is not None


# ------------------------------------------------------------------------------------------------ in the parent
@dataclass
class _Job:
    label: str
    pid: int | None = None
    started: float = 0.0  # time.monotonic() when it started in its worker
    cpu: float | None = None  # the worker's CPU time at the last sign of progress
    progressed: float = 0.0  # time.monotonic() of that sign


@dataclass
class _Watch:
    """What the pool knows of its jobs: which worker runs which, and since when it has shown progress."""

    jobs: dict[int, _Job] = field(default_factory=dict)
    lock: threading.RLock = field(default_factory=threading.RLock)
    event: float = field(default_factory=time.monotonic)  # when a job last started or ended
    cpu: float | None = None  # the workers' CPU time at the last sign of progress while no job runs
    progressed: float = field(default_factory=time.monotonic)  # when that was


def _describe(function: Callable[..., Any], args: tuple, kwargs: dict[str, Any]) -> str:
    def short(value: Any) -> str:
        text = repr(value)
        return text if len(text) <= 60 else text[:57] + "..."

    inside = ", ".join([*map(short, args), *(f"{k}={short(v)}" for k, v in kwargs.items())])
    return f"{getattr(function, '__qualname__', repr(function))}({inside})"


class WorkerPool:
    """A :class:`~concurrent.futures.ProcessPoolExecutor` of workers started safely (module docstring), whose
    :meth:`as_completed` reports a job that makes no progress. Made by :func:`worker_pool`.

    Attributes:
        executor: the executor.
        stall_seconds: seconds without CPU after which a running job is reported stalled (None: never).
        timeout: seconds of wall time after which a running job is reported (None: never).
    """

    def __init__(self, workers: int, stall_seconds: float | None, timeout: float | None) -> None:
        context = multiprocessing.get_context(START_METHOD)
        if START_METHOD == "forkserver":
            _preload_fork_server(context)
        self.stall_seconds = stall_seconds
        self.timeout = timeout
        self._watch = _Watch()
        self._keys: dict[Future, int] = {}
        self._without_main: bool | None = None
        _install_main_filter()
        self._next = 0
        self._started = context.SimpleQueue()
        self._stop = threading.Event()
        self._listener = threading.Thread(target=self._listen, name="pool-jobs-started", daemon=True)
        self._listener.start()
        self.executor = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=_end_with_parent,
            initargs=(os.getpid(), self._started, START_METHOD == "forkserver"),
        )

    def _listen(self) -> None:
        """Record which worker starts which job (a thread: the queue is drained whether or not anyone waits)."""
        while not self._stop.is_set():
            try:
                if self._started.empty():
                    self._stop.wait(0.05)
                    continue
                key, pid = self._started.get()
            except (EOFError, OSError, ValueError):
                return
            now = time.monotonic()
            with self._watch.lock:
                self._watch.event = now
                job = self._watch.jobs.get(key)
                if job is not None:
                    job.pid, job.started, job.progressed, job.cpu = pid, now, now, cpu_seconds(pid)

    def submit(self, function: Callable[..., Any], /, *args: Any, label: str | None = None, **kwargs: Any) -> Future:
        """Run ``function(*args, **kwargs)`` in a worker; ``label`` names the job in the pool's errors (default:
        the call, shortened).
        """
        payload = pickle.dumps((function, args, kwargs), protocol=pickle.HIGHEST_PROTOCOL)
        if self._without_main is None:  # decided at the first job, before any worker starts
            self._without_main = _main_is_a_script() and b"__main__" not in payload
        key, self._next = self._next, self._next + 1
        with self._watch.lock:
            self._watch.jobs[key] = _Job(label or _describe(function, args, kwargs))
        _LOCAL.without_main = self._without_main
        try:
            future = self.executor.submit(_run_job, key, payload)  # starts a worker while there are fewer than asked
        finally:
            _LOCAL.without_main = False
        self._keys[future] = key
        future.add_done_callback(self._forget)
        return future

    def _forget(self, future: Future) -> None:
        if not future.cancelled() and isinstance(future.exception(), BrokenProcessPool):
            return  # kept: the error names the job the dead worker was running
        key = self._keys.get(future)
        with self._watch.lock:
            self._watch.jobs.pop(key, None)
            self._watch.event = time.monotonic()

    def label(self, future: Future) -> str:
        """The label of the job of ``future``."""
        with self._watch.lock:
            job = self._watch.jobs.get(self._keys.get(future, -1))
        return job.label if job is not None else "?"

    def as_completed(self, futures: Iterable[Future]) -> Iterator[Future]:
        """The ``futures`` (of this pool) as they complete, as :func:`concurrent.futures.as_completed`; meanwhile
        the running jobs are watched.

        Raises:
            WorkerStalledError: a worker used no CPU on its job for ``stall_seconds``, or the job ran past
                ``timeout`` (the message names the job and the worker).
            WorkerDiedError: a worker died running a job (the message names it), from the first future that
                fails for it.
        """
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=POLL_SECONDS, return_when=FIRST_COMPLETED)
            for future in done:
                error = future.exception()
                if isinstance(error, BrokenProcessPool):
                    raise WorkerDiedError(self._died_message(future)) from error
                yield future
            if pending:
                self._check(pending)

    def _died_message(self, future: Future) -> str:
        with self._watch.lock:
            running = [job for job in self._watch.jobs.values() if job.pid is not None]
        dead = [job for job in running if not process_alive(job.pid)] or running
        names = "; ".join(f"{job.label} (worker {job.pid})" for job in dead) or self.label(future)
        return (
            f"a worker process died while running {names}: killed, out of memory or a crash in compiled code; "
            "the pool was stopped"
        )

    def _check(self, pending: set[Future]) -> None:
        now = time.monotonic()
        with self._watch.lock:
            running = [job for job in self._watch.jobs.values() if job.pid is not None]
            for job in running:
                if self.timeout is not None and now - job.started > self.timeout:
                    raise WorkerStalledError(
                        f"job {job.label} has run {now - job.started:.0f} s in worker {job.pid}, past the timeout "
                        f"of {self.timeout:g} s; the pool was stopped (FLOWCOV_WORKER_TIMEOUT)"
                    )
                if self.stall_seconds is None:
                    continue
                cpu = cpu_seconds(job.pid)
                if cpu is None or job.cpu is None or cpu - job.cpu >= PROGRESS_CPU_SECONDS:
                    job.cpu, job.progressed = cpu, now
                elif now - job.progressed > self.stall_seconds:
                    raise WorkerStalledError(
                        f"job {job.label} made no progress for {now - job.progressed:.0f} s in worker {job.pid} (it "
                        "used no CPU: a deadlock, e.g. a thread pool broken by a fork); the pool was stopped "
                        f"(FLOWCOV_WORKER_STALL_SECONDS = {self.stall_seconds:g} s)"
                    )
            if running or self.stall_seconds is None:
                self._watch.cpu = None  # measured afresh when no job runs again
                return
            # Jobs wait and none runs: the workers are starting (importing, busy) or stuck before their first job.
            watch = self._watch
            times = [cpu_seconds(process.pid) for process in self.processes]
            cpu = sum(times) if times and None not in times else None
            if cpu is None or watch.cpu is None or cpu - watch.cpu >= PROGRESS_CPU_SECONDS:
                watch.cpu, watch.progressed = cpu, now
            elif now - max(watch.event, watch.progressed) > self.stall_seconds:
                first = min(pending, key=lambda future: self._keys.get(future, 0))
                raise WorkerStalledError(
                    f"no worker started a job for {now - max(watch.event, watch.progressed):.0f} s and the workers "
                    f"used no CPU ({len(pending)} jobs waiting, the first {self.label(first)}): stuck before their "
                    f"first job; the pool was stopped (FLOWCOV_WORKER_STALL_SECONDS = {self.stall_seconds:g} s)"
                )

    @property
    def processes(self) -> list[Any]:
        """The worker processes (``multiprocessing`` process objects)."""
        return list((getattr(self.executor, "_processes", None) or {}).values())

    def close(self, wait: bool) -> None:
        """Shut the executor down (``wait``: after its jobs), then stop listening for started jobs."""
        self.executor.shutdown(wait=wait, cancel_futures=not wait)
        self._stop.set()
        self._listener.join(timeout=5)


_PRELOADED = False


def _preload_fork_server(context: Any) -> None:
    """Have the fork server import :data:`PRELOAD` when it starts (once per process; it is started at the first
    pool, and by then the preload cannot change).
    """
    global _PRELOADED
    if not _PRELOADED:
        context.set_forkserver_preload(list(PRELOAD))
        _PRELOADED = True


@contextmanager
def worker_pool(workers: int, stall_seconds: float | None = None, timeout: float | None = None) -> Iterator[WorkerPool]:
    """A :class:`WorkerPool` of ``workers`` processes (module docstring): started from a fork server, watched for
    stuck jobs in :meth:`WorkerPool.as_completed`, ended with this process. On any exception here
    (KeyboardInterrupt, SystemExit from SIGTERM under :func:`sigterm_as_exit`, :class:`WorkerStalledError`) the
    workers are terminated at once instead of finishing their jobs.

    Args:
        workers: processes (≥ 1).
        stall_seconds: a job whose worker uses no CPU this long is reported (default ``STALL_SECONDS``, or
            ``FLOWCOV_WORKER_STALL_SECONDS``; 0 or None from the environment: never).
        timeout: a job running this long (wall time) is reported (default ``FLOWCOV_WORKER_TIMEOUT``, else never).
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer ≥ 1, got {workers!r}")
    for name, value in (("stall_seconds", stall_seconds), ("timeout", timeout)):
        if value is not None and not (isinstance(value, (int, float)) and 0 < value < float("inf")):
            raise ValueError(f"{name} must be None or a finite number of seconds > 0, got {value!r}")
    if stall_seconds is None:
        stall_seconds = _seconds_from_environment("FLOWCOV_WORKER_STALL_SECONDS", STALL_SECONDS)
    if timeout is None:
        timeout = _seconds_from_environment("FLOWCOV_WORKER_TIMEOUT", None)
    pool = WorkerPool(workers, stall_seconds or None, timeout or None)
    try:
        yield pool
    except BaseException:
        processes = pool.processes
        pool.close(wait=False)
        for process in processes:
            process.terminate()
        for process in processes:
            process.join(timeout=5)
        raise
    pool.close(wait=True)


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
