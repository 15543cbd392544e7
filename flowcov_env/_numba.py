"""Numba, when it is there: one place that decides whether the compiled kernels are used.

``numba`` is a core dependency of ``flowcov_env``; the package still imports and runs without it (every
kernel has a numpy reference path, slower by one to two orders of magnitude). Set the environment
variable ``FLOWCOV_NUMBA=0`` before importing to force the numpy paths (the tests compare both).

Kernels are compiled on first use and cached on disk (``cache=True``), so only the first process on a
machine pays the compile time (4–20 s for a scenario's kernels on two cores; ``python -m flowcov_env.compile``
pays it at set-up for every scenario, with a progress bar). The cache is where numba puts it: in
``NUMBA_CACHE_DIR`` when that is set, else in the ``__pycache__`` folders beside the sources when they are
writable (an editable install, or site-packages writable by the user), else in numba's per-user folder
(``~/.cache/numba``). The first compile of a process that finds no cached kernel logs one line on the
``flowcov_env`` logger (a warning, so it shows without any logging set-up), and each kernel's compile
time at INFO level.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from typing import Any

__all__ = ["HAVE_NUMBA", "njit", "prange", "kernels_enabled", "KERNELS", "cache_location", "compile_log"]

logger = logging.getLogger("flowcov_env")

#: Every dispatcher :func:`njit` made, in definition order.
KERNELS: list[Any] = []

#: The kernels that could not be cached (no writable cache folder: NUMBA_CACHE_DIR, __pycache__ or ~/.cache).
_UNCACHED: list[str] = []

#: The notice logged before the first compile of a process (``{cached}``: where the kernels are cached).
NOTICE = (
    "flowcov_env: compiling the numba kernels for their first run (up to 20 s per scenario; {cached}). "
    "`python -m flowcov_env.compile` compiles them all ahead, with progress."
)


def _cache_path(dispatcher: Any) -> str | None:
    """The folder where numba caches ``dispatcher`` (None when it is not cached)."""
    return getattr(getattr(dispatcher, "_cache", None), "cache_path", None)


try:  # pragma: no cover - exercised by the environment, not by a test
    if os.environ.get("FLOWCOV_NUMBA", "1").strip().lower() in ("0", "false", "no", "off"):
        raise ImportError("disabled by FLOWCOV_NUMBA")
    import numba as _numba
    from numba.core import event as _event

    HAVE_NUMBA = True
    prange = _numba.prange

    def njit(*args: Any, **kwargs: Any) -> Any:
        """``numba.njit`` with ``cache=True`` and numpy's error model (x/0 is ±inf or nan, as in the numpy
        references, and no division check stands in the way of vectorisation) by default; every dispatcher is
        kept in :data:`KERNELS`.
        """
        kwargs.setdefault("cache", True)
        kwargs.setdefault("error_model", "numpy")

        def keep(dispatcher: Any) -> Any:
            KERNELS.append(dispatcher)
            return dispatcher

        bare = len(args) == 1 and callable(args[0]) and not isinstance(args[0], (str, list, tuple))
        signatures = () if bare else args

        def decorate(function: Callable[..., Any]) -> Any:
            try:
                return keep(_numba.njit(*signatures, **kwargs)(function))
            except RuntimeError as error:  # no writable cache folder anywhere (numba: "no locator available")
                if not kwargs.get("cache") or "locator" not in str(error):
                    raise
                if not _UNCACHED:
                    logger.warning("flowcov_env: no writable numba cache folder: the kernels compile in every process")
                _UNCACHED.append(function.__name__)
                return keep(_numba.njit(*signatures, **{**kwargs, "cache": False})(function))

        return decorate(args[0]) if bare else decorate

    class _CompileLog(_event.Listener):
        """Numba's compile events for flowcov_env's kernels: the notice before the first one of the process,
        and the compile time of each kernel compiled from scratch (a cache hit is no event).
        """

        def __init__(self) -> None:
            self.depth = 0
            self.announced = False
            self.started = 0.0
            self.current: str | None = None
            self.compiled: dict[str, float] = {}
            self.hooks: list[Callable[[str, float | None], None]] = []

        def on_start(self, event: Any) -> None:
            self.depth += 1
            dispatcher = event.data["dispatcher"]
            if self.depth > 1 or not getattr(dispatcher.py_func, "__module__", "").startswith("flowcov_env"):
                return
            self.current, self.started = dispatcher.py_func.__name__, time.perf_counter()
            if not self.announced:
                self.announced = True
                where = cache_location()
                cached = f"cached in {where} afterwards" if where else "not cached: no writable cache folder"
                logger.warning(NOTICE.format(cached=cached))
            for hook in self.hooks:
                hook(self.current, None)

        def on_end(self, event: Any) -> None:
            self.depth -= 1
            if self.depth or self.current is None:
                return
            name, seconds = self.current, time.perf_counter() - self.started
            self.current = None
            self.compiled[name] = self.compiled.get(name, 0.0) + seconds
            logger.info("flowcov_env: compiled %s in %.1f s", name, seconds)
            for hook in self.hooks:
                hook(name, seconds)

    compile_log: _CompileLog | None = _CompileLog()
    _event.register("numba:compile", compile_log)

except ImportError:  # pragma: no cover
    HAVE_NUMBA = False
    prange = range
    compile_log = None

    def njit(*args: Any, **kwargs: Any) -> Any:
        """No numba: return the plain Python function (the kernels are then not called)."""
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]

        def wrap(function: Callable[..., Any]) -> Callable[..., Any]:
            return function

        return wrap


def kernels_enabled() -> bool:
    """True when the compiled kernels are available (numba importable and not disabled)."""
    return HAVE_NUMBA


def cache_location() -> str | None:
    """Where numba caches this install's kernels: a folder, or the ``__pycache__`` folders of a source tree
    (None when they are not cached).
    """
    paths = {path for path in map(_cache_path, KERNELS) if path}
    if not paths:
        return None
    if all(os.path.basename(path) == "__pycache__" for path in paths):
        return f"the __pycache__ folders under {os.path.commonpath([os.path.dirname(p) for p in paths])}"
    return os.path.commonpath(list(paths))
