"""Checks shared by the frozen config dataclasses: a field that must be a finite number above a bound."""

from __future__ import annotations

import math
import numbers
from typing import Any

__all__ = ["require_finite"]


def require_finite(config: Any, names: tuple[str, ...], strictly_positive: bool = True) -> None:
    """Raise ``ValueError`` naming the class and field unless every field in ``names`` is finite and > 0
    (``strictly_positive``) or ≥ 0.
    """
    for name in names:
        value = getattr(config, name)
        ok = (
            isinstance(value, numbers.Real)
            and math.isfinite(value)
            and (value > 0 if strictly_positive else value >= 0)
        )
        if not ok:
            bound = "> 0" if strictly_positive else "≥ 0"
            raise ValueError(f"{type(config).__name__}.{name} must be a finite number {bound}, got {value!r}")
