"""Input checking for the body model: finite numbers, q of shape (10,) or (N, 10); BodyModelError otherwise."""

from __future__ import annotations

from typing import Any

import numpy as np

from daq.errors import BodyModelError
from daq.samples import N_JOINTS


def as_q(q: Any, name: str = "q") -> np.ndarray:
    """q (10,) or (N, 10) radians as float64, checked finite (a float64 array passes without a copy)."""
    if isinstance(q, np.ndarray) and q.dtype == np.float64:
        arr = q  # the hot path: no copy, no conversion
    else:
        arr = as_float_array(q, name)
    if arr.ndim not in (1, 2) or arr.shape[-1] != N_JOINTS:
        raise BodyModelError(f"{name}: expected shape (10,) or (N, 10) radians, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise BodyModelError(f"{name}: expected finite joint angles, got NaN or inf")
    return arr


def as_float_array(value: Any, name: str) -> np.ndarray:
    """Any array-like of finite numbers as a float array."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise BodyModelError(f"{name}: expected numbers, got {type(value).__name__}") from exc
    if not np.all(np.isfinite(arr)):
        raise BodyModelError(f"{name}: expected finite numbers, got NaN or inf")
    return arr


def as_scalar(value: Any, name: str) -> float:
    """One finite number."""
    arr = as_float_array(value, name)
    if arr.shape != ():
        raise BodyModelError(f"{name}: expected one number, got shape {arr.shape}")
    return float(arr)
