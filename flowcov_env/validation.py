"""Checks shared by the frozen config dataclasses: field types from the annotations, then ranges.

Every config calls :func:`check_fields` first in its ``__post_init__``: it walks the dataclass fields with
their resolved type hints and refuses, with a :class:`FieldTypeError` (a ``TypeError``) naming the field,
anything of the wrong type, and with a :class:`FieldValueError` (a ``ValueError``) NaN, inf and sequences of
the wrong length; accepted values are coerced in place (``np.int64(4)`` → ``4``, a list → a tuple of floats).
The class then states its ranges with :func:`require`, :func:`require_positive` and
:func:`require_non_negative`. Messages read ``DensityConfig.weights[0] must be a finite number ≥ 0, got nan``;
a config whose messages need another prefix defines ``_field_label`` (``ScenarioConfig``: ``scenario 'x': ``),
and an error raised inside a nested section is re-labelled by :meth:`FieldError.within`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import types
import typing
from collections.abc import Iterable
from typing import Any, Literal, Union

import numpy as np

__all__ = [
    "FieldError",
    "FieldTypeError",
    "FieldValueError",
    "NotAnIntegerError",
    "check_fields",
    "check_values",
    "check_value",
    "require",
    "require_positive",
    "require_non_negative",
    "require_finite",
]


class FieldError(Exception):
    """A config field that fails its check; ``path`` names it relative to the config (``weights[0]``)."""

    def __init__(self, message: str, path: str = "") -> None:
        super().__init__(message)
        self.path = path

    def __reduce__(self) -> tuple[type[FieldError], tuple[str, str]]:
        return type(self), (str(self), self.path)

    def within(self, label: str, section: str) -> FieldError:
        """The same error raised inside the nested ``section``: ``<label><section>.<path>: <message>``."""
        path = f"{section}.{self.path}" if self.path else section
        return type(self)(f"{label}{path}: {self}", path)


class FieldTypeError(FieldError, TypeError):
    """A field of the wrong type."""


class FieldValueError(FieldError, ValueError):
    """A field of the right type but an impossible value (NaN, inf, out of range, wrong length)."""


class NotAnIntegerError(FieldTypeError, ValueError):
    """A non-integral number for an integer field: a ``TypeError``, and a ``ValueError`` as it was before
    (the way numpy's ``AxisError`` is both a ``ValueError`` and an ``IndexError``).
    """


def _label(config: Any) -> str:
    """The message prefix of ``config``'s fields: its ``_field_label`` or ``ClassName.``."""
    label = getattr(config, "_field_label", None)
    return label if isinstance(label, str) else f"{type(config).__name__}."


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _is_bool(value: Any) -> bool:
    return isinstance(value, (bool, np.bool_))


_PLURALS: dict[Any, str] = {float: "real numbers", int: "integers", str: "strings", bool: "booleans"}


def _describe(annotation: Any) -> str:
    """A short English name of what ``annotation`` accepts."""
    if annotation is float:
        return "a real number"
    if annotation is int:
        return "an integer"
    if annotation is bool:
        return "True or False"
    if annotation is str:
        return "a string"
    if isinstance(annotation, type):
        return f"a {annotation.__name__}"
    return str(annotation)


def check_value(annotation: Any, value: Any, path: str, label: str, finite: bool = True) -> Any:
    """``value`` checked against the type ``annotation`` and coerced (see the module docstring).

    ``path`` names the value in messages, after ``label``; ``finite=False`` lets floats be ±inf (never NaN).
    """

    def type_error(expected: str, error: type[FieldError] = FieldTypeError) -> FieldError:
        return error(f"{label}{path} must be {expected}, got {value!r}", path)

    origin = typing.get_origin(annotation)
    if annotation is Any:
        return value
    if annotation is bool:
        if not _is_bool(value):
            raise type_error("True or False")
        return bool(value)
    if annotation is int:
        if _is_bool(value) or not isinstance(value, numbers.Integral):
            if isinstance(value, numbers.Real) and not _is_bool(value):
                raise type_error("an integer", NotAnIntegerError)
            raise type_error("an integer")
        return int(value)
    if annotation is float:
        if _is_bool(value) or not isinstance(value, numbers.Real):
            raise type_error("a real number")
        number = float(value)
        if math.isnan(number) or (finite and math.isinf(number)):
            raise type_error("a finite number" if finite else "a number (not NaN)", FieldValueError)
        return number
    if annotation is str:
        if not isinstance(value, str):
            raise type_error("a string")
        return str(value)
    if origin is Literal:
        choices = typing.get_args(annotation)
        if not isinstance(value, tuple(type(c) for c in choices)) or _is_bool(value):
            raise type_error(f"one of {choices}")
        if value not in choices:
            raise type_error(f"one of {choices}", FieldValueError)
        return value
    if origin in (Union, types.UnionType):
        options = typing.get_args(annotation)
        if value is None and type(None) in options:
            return None
        others = [option for option in options if option is not type(None)]
        if len(others) != 1:
            raise NotImplementedError(f"check_value cannot check the union {annotation!r} ({label}{path})")
        try:
            return check_value(others[0], value, path, label, finite)
        except FieldTypeError:
            raise type_error(f"None or {_describe(others[0])}") from None
    if origin is tuple:
        return _check_tuple(typing.get_args(annotation), value, path, label, finite)
    if isinstance(annotation, type):
        if not isinstance(value, annotation):
            raise type_error(f"a {annotation.__name__}")
        return value
    raise NotImplementedError(f"check_value cannot check the annotation {annotation!r} ({label}{path})")


def _check_tuple(args: tuple[Any, ...], value: Any, path: str, label: str, finite: bool) -> tuple[Any, ...]:
    """A tuple, list or 1-D array of the annotated length, each element checked with its index in the path."""
    variable = len(args) == 2 and args[1] is Ellipsis
    kinds = set(args) - {Ellipsis}
    what = "a sequence" if variable else f"a sequence of {len(args)}"
    if len(kinds) == 1:
        what += f" {_PLURALS.get(args[0], 'items')}"
    if isinstance(value, np.ndarray):
        if value.ndim != 1:
            raise FieldValueError(f"{label}{path} must be {what} (1-D), got an array of shape {value.shape}", path)
        items: list[Any] = list(value)
    elif isinstance(value, (tuple, list)):
        items = list(value)
    else:
        raise FieldTypeError(f"{label}{path} must be {what} (a tuple or list), got {value!r}", path)
    if not variable and len(items) != len(args):
        raise FieldValueError(f"{label}{path} must be {what}, got {len(items)} values: {value!r}", path)
    element_types = [args[0]] * len(items) if variable else list(args)
    return tuple(
        check_value(element_type, item, f"{path}[{index}]", label, finite)
        for index, (element_type, item) in enumerate(zip(element_types, items, strict=True))
    )


def check_values(cls: type, values: dict[str, Any], label: str | None = None) -> dict[str, Any]:
    """``values`` for fields of the dataclass ``cls`` (an override), checked and coerced by their annotations."""
    hints = _hints(cls)
    label = f"{cls.__name__}." if label is None else label
    return {name: check_value(hints[name], value, name, label) for name, value in values.items()}


def check_fields(config: Any, allow_infinite: Iterable[str] = ()) -> None:
    """Check every field of the dataclass instance ``config`` against its annotation; coerce it in place.

    ``allow_infinite`` names float fields (or tuples of floats) that may be ±inf (NaN is always refused).
    """
    hints = _hints(type(config))
    label = _label(config)
    infinite_ok = set(allow_infinite)
    for f in dataclasses.fields(config):
        value = check_value(hints[f.name], getattr(config, f.name), f.name, label, finite=f.name not in infinite_ok)
        object.__setattr__(config, f.name, value)


def require(config: Any, condition: bool, path: str, requirement: str, value: Any = dataclasses.MISSING) -> None:
    """Raise ``FieldValueError`` ``<label><path> must be <requirement>, got <value>`` unless ``condition``.

    ``value`` defaults to the field ``path`` of ``config``.
    """
    if not condition:
        shown = getattr(config, path) if value is dataclasses.MISSING else value
        raise FieldValueError(f"{_label(config)}{path} must be {requirement}, got {shown!r}", path)


def _require_each(config: Any, names: tuple[str, ...], ok: Any, requirement: str) -> None:
    """:func:`require` ``ok(x)`` of every named field, element by element for tuples."""
    for name in names:
        value = getattr(config, name)
        if isinstance(value, tuple):
            for index, item in enumerate(value):
                require(config, ok(item), f"{name}[{index}]", requirement, item)
        else:
            require(config, ok(value), name, requirement)


def require_positive(config: Any, *names: str) -> None:
    """Every named field (or element of a tuple field) is > 0."""
    _require_each(config, names, lambda x: x > 0, "> 0")


def require_non_negative(config: Any, *names: str) -> None:
    """Every named field (or element of a tuple field) is ≥ 0."""
    _require_each(config, names, lambda x: x >= 0, "≥ 0")


def require_finite(config: Any, names: tuple[str, ...], strictly_positive: bool = True) -> None:
    """Every field in ``names`` is a finite number > 0 (``strictly_positive``) or ≥ 0."""
    bound = "> 0" if strictly_positive else "≥ 0"
    for name in names:
        value = getattr(config, name)
        ok = (
            isinstance(value, numbers.Real)
            and not _is_bool(value)
            and math.isfinite(value)
            and (value > 0 if strictly_positive else value >= 0)
        )
        require(config, ok, name, f"a finite number {bound}")
