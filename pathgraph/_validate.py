"""Argument checks shared by the public functions (one place for the messages)."""

from __future__ import annotations

import math
import re

import numpy as np

from pathgraph.errors import InputError


def finite_array(
    value, name: str, *, shape: tuple | None = None, ndim: int | None = None, error: type[InputError] = InputError
) -> np.ndarray:
    """``value`` as a float array, or ``error`` naming ``name`` if it is not numeric, finite and shaped."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise error(f"{name} must be numeric, got {value!r}") from None
    if ndim is not None and arr.ndim != ndim:
        raise error(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    if shape is not None:
        if arr.shape != tuple(shape):
            raise error(f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{name} must be finite, got {arr.tolist() if arr.size < 20 else 'non-finite entries'}")
    return arr


def positive_int(value, name: str) -> int:
    """``value`` as an int >= 1, or an InputError."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name} must be a positive integer, got {value!r}")
    if value < 1:
        raise InputError(f"{name} must be a positive integer, got {value}")
    return int(value)


def optional_positive_int(value, name: str) -> int | None:
    """None, or ``value`` as an int >= 1; else an InputError saying both are allowed."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{name} must be a positive integer or None, got {value!r}")
    return int(value)


def robot(value, name: str = "robot"):
    """``value`` if it is a :class:`pathgraph.Robot`, else an InputError naming ``name``."""
    from pathgraph.geometry.robot import Robot  # lazily: robot.py imports this module

    if not isinstance(value, Robot):
        raise InputError(f"{name} must be a pathgraph.Robot, got {type(value).__name__}")
    return value


def speed_interval(value, name: str) -> tuple[float, float]:
    """A path-speed interval (lo, hi) with 0 <= lo <= hi; hi may be +inf."""
    try:
        lo, hi = value
        lo, hi = float(lo), float(hi)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a pair (lo, hi) of path speeds, got {value!r}") from None
    if not (lo == lo and hi == hi) or lo == math.inf:  # NaN fails x == x
        raise InputError(f"{name} must be finite numbers (hi may be inf), got ({lo}, {hi})")
    if lo < 0:
        raise InputError(f"{name} must have lo >= 0 (path speeds are non-negative), got ({lo}, {hi})")
    if lo > hi:
        raise InputError(f"{name} is empty: lo = {lo} > hi = {hi}")
    return lo, hi


_NUMERIC_STR = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")  # PyYAML 1.1 leaves "1e-5" a string


def finite_number(value, name: str) -> float:
    """``value`` as a finite float (a numeric string counts; bool and None do not), else an InputError."""
    if isinstance(value, bool) or value is None:
        raise InputError(f"{name} must be a number, got {value!r}")
    if isinstance(value, str):
        if not _NUMERIC_STR.match(value.strip()):
            raise InputError(f"{name} must be a number, got {value!r}")
        value = float(value)
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise InputError(f"{name} must be finite, got {x}")
    return x


def positive_number(value, name: str) -> float:
    """``value`` as a finite float > 0, else an InputError."""
    x = finite_number(value, name)
    if x <= 0:
        raise InputError(f"{name} must be positive, got {value!r}")
    return x
