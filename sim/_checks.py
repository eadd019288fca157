"""Validation helpers of the ``sim`` front doors (closed loop, controllers, fields).

Each returns a clean float64 value or raises a ``TypeError``/``ValueError`` whose message
starts with the name of the offending argument.
"""

from __future__ import annotations

import math
import numbers

import numpy as np


def as_real_array(value, name: str) -> np.ndarray:
    """``value`` as a finite float64 array of any shape."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged sequences and the like
        raise TypeError(f"{name} must be an array of real numbers") from exc
    if arr.dtype == bool or not (
        np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
    ):
        raise TypeError(f"{name} must be an array of real numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def as_vector(value, name: str, size: int | None = None) -> np.ndarray:
    """``value`` as a finite float64 vector (of shape (size,) when given)."""
    arr = as_real_array(value, name)
    if arr.ndim != 1 or (size is not None and arr.shape != (size,)):
        expected = f"({size},)" if size is not None else "(n,)"
        raise ValueError(f"{name} must have shape {expected}, got {arr.shape}")
    return arr


def as_real(value, name: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    """``value`` as a finite float, optionally > 0 or >= 0."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    if positive and not value > 0.0:
        raise ValueError(f"{name} must be > 0, got {value}")
    if nonnegative and not value >= 0.0:
        raise ValueError(f"{name} must be >= 0, got {value}")
    return value


def as_count(value, name: str, *, minimum: int = 1) -> int:
    """``value`` as an int >= minimum."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def whole_substeps(period: float, step: float) -> int | None:
    """``period / step`` as a count of whole steps (>= 1), or None where it is not one to a
    relative 1e-9 (which accepts 0.05/0.01 = 5.000000000000001 and rejects anything a user
    could mean as a different period) or does not fit a float (1e10 / 1e-300)."""
    with np.errstate(over="ignore"):
        ratio = np.float64(period) / np.float64(step)
    if not np.isfinite(ratio) or ratio < 0.5:
        return None
    substeps = round(float(ratio))
    return substeps if abs(ratio - substeps) <= 1e-9 * max(1.0, ratio) else None
