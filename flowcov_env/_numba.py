"""Numba, when it is there: one place that decides whether the compiled kernels are used.

``numba`` is a core dependency of ``flowcov_env``; the package still imports and runs without it (every
kernel has a numpy reference path, slower by one to two orders of magnitude). Set the environment
variable ``FLOWCOV_NUMBA=0`` before importing to force the numpy paths (the tests compare both).

Kernels are compiled on first use and cached on disk (``cache=True``, next to the sources or in
``NUMBA_CACHE_DIR``), so only the first process on a machine pays the compile time.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

__all__ = ["HAVE_NUMBA", "njit", "prange", "kernels_enabled"]

try:  # pragma: no cover - exercised by the environment, not by a test
    if os.environ.get("FLOWCOV_NUMBA", "1").strip().lower() in ("0", "false", "no", "off"):
        raise ImportError("disabled by FLOWCOV_NUMBA")
    import numba as _numba

    HAVE_NUMBA = True
    prange = _numba.prange

    def njit(*args: Any, **kwargs: Any) -> Any:
        """``numba.njit`` with ``cache=True`` and numpy's error model (x/0 is ±inf or nan, as in the numpy
        references, and no division check stands in the way of vectorisation) by default.
        """
        kwargs.setdefault("cache", True)
        kwargs.setdefault("error_model", "numpy")
        return _numba.njit(*args, **kwargs)

except ImportError:  # pragma: no cover
    HAVE_NUMBA = False
    prange = range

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
