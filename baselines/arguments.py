"""Argparse types that name the option in their error, shared by the CLIs of the evaluation and the training.

An argparse ``type`` raising :class:`argparse.ArgumentTypeError` makes the parser exit with status 2 and a
message naming the option (``argument --seeds: must be an integer ≥ 1, got 0``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
from collections.abc import Sequence
from typing import Any, NoReturn

__all__ = [
    "EVAL_EXTRA_HINT",
    "positive_int",
    "nonnegative_int",
    "finite_float",
    "json_object",
    "policy_names",
    "missing_modules",
    "key_value",
    "parse_key_values",
]

#: What the eval extra brings that the CLIs need: imageio, for the GIFs.
EVAL_EXTRA_HINT = "pip install 'flowcov_env[eval]'"


def _bounded_int(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be an integer ≥ {minimum}, got {value}")
    return value


def positive_int(text: str) -> int:
    """Argparse type: an integer ≥ 1 (the error names the option)."""
    return _bounded_int(text, 1)


def nonnegative_int(text: str) -> int:
    """Argparse type: an integer ≥ 0."""
    return _bounded_int(text, 0)


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"non-finite number {text}")
    return value


def finite_float(text: str) -> float:
    """Argparse type: a finite number (``nan``, ``inf`` refused)."""
    try:
        return _finite_float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}") from None


def _refuse_constant(name: str) -> NoReturn:
    raise ValueError(f"non-finite number {name}")


def json_object(text: str) -> dict[str, Any]:
    """Argparse type: a JSON object (``{...}``) whose numbers are all finite (``NaN``, ``Infinity``, 1e999 refused)."""
    try:
        value = json.loads(text, parse_constant=_refuse_constant, parse_float=_finite_float)
    except ValueError as error:  # json.JSONDecodeError is a ValueError
        raise argparse.ArgumentTypeError(f"not a JSON object of finite numbers ({error}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object {{...}}, got a {type(value).__name__}: {text!r}")
    return value


def policy_names(text: str) -> list[str]:
    """Argparse type: comma-separated names of :data:`baselines.episodes.POLICY_FACTORIES`, each once."""
    from baselines.episodes import POLICY_FACTORIES

    names = [name.strip() for name in text.split(",")]
    if "" in names:
        raise argparse.ArgumentTypeError(f"empty policy name in {text!r}; known: {','.join(POLICY_FACTORIES)}")
    unknown = [name for name in names if name not in POLICY_FACTORIES]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown policies {unknown}; known: {','.join(POLICY_FACTORIES)}")
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise argparse.ArgumentTypeError(f"policies named twice: {repeated}")
    return names


def missing_modules(animation: bool) -> list[str]:
    """The optional modules a run needs that do not import here: imageio when it writes a GIF (the eval extra's)."""
    needed = ["imageio"] if animation else []
    missing = []
    for name in needed:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    return missing


def parse_key_values(items: Sequence[str] | None) -> dict[str, Any]:
    """``["a=1", "b={c: 2}"]`` → ``{"a": 1, "b": {"c": 2}}``; each value parsed by ``yaml.safe_load``."""
    import yaml  # the train extra's; the evaluation's own options need no YAML

    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"expected key=value, got {item!r}")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as error:
            raise ValueError(f"{key.strip()}: the value {value!r} is not YAML ({error})") from None
    return out


def key_value(text: str) -> str:
    """Argparse type: ``KEY=VALUE`` whose value ``yaml.safe_load`` reads (returned as given)."""
    try:
        parse_key_values([text])
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text
