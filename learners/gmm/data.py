"""Task-parameterised data: one array plus per-segment frame offsets (A = I), and input checks."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from learners.gmm.gaussians import MAX_ABS, GMMError


@dataclass
class ShiftedData:
    """Frame data with identity frames: frame p of sample i is data_i − offsets[seg(i), p].

    data: (N, F); offsets: (S, P, F); lengths: (S,) samples per segment (in order,
    summing to N); time: optional (N,) phase for the time-based initialisation
    (default: each segment's own sample order scaled to [0, 1]).
    """

    data: np.ndarray
    offsets: np.ndarray
    lengths: np.ndarray
    time: Any = None
    starts: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.data = np.ascontiguousarray(check_data(self.data, "ShiftedData: data"))
        self.offsets = np.asarray(self.offsets, dtype=np.float64)
        self.lengths = np.asarray(self.lengths, dtype=np.int64).reshape(-1)
        n, f = self.data.shape
        if self.offsets.ndim != 3 or self.offsets.shape[2] != f or self.offsets.shape[0] != self.lengths.shape[0]:
            raise GMMError(f"ShiftedData: expected offsets (S, P, {f}) with S = len(lengths), got {self.offsets.shape}")
        if self.lengths.sum() != n or np.any(self.lengths < 1):
            raise GMMError(f"ShiftedData: segment lengths must be positive and sum to {n}")
        self.starts = np.concatenate([[0], np.cumsum(self.lengths)[:-1]]).astype(np.int64)
        check_data(self.offsets.reshape(-1, f), "ShiftedData: offsets")
        if self.time is None:
            self.time = np.concatenate([np.linspace(0.0, 1.0, m) for m in self.lengths])
        else:
            self.time = np.asarray(self.time, dtype=np.float64).reshape(-1)
            if self.time.shape != (n,):
                raise GMMError(f"ShiftedData: expected time ({n},), got {self.time.shape}")

    @classmethod
    def from_frames(cls, X_frames: Any, time: Any = None) -> ShiftedData:
        """From explicit frame data X_frames (P, N, F): frame 0 is the base, runs of equal shifts are segments."""
        X = np.asarray(X_frames, dtype=np.float64)
        if X.ndim != 3 or X.shape[1] < 1:
            raise GMMError(f"fit_tpgmm: expected X_frames (P, N, F), got {X.shape}")
        if not np.all(np.isfinite(X)):
            raise GMMError("fit_tpgmm: X_frames contains NaN or infinite values")
        base = X[0]
        shifts = (base[None] - X).transpose(1, 0, 2)  # (N, P, F): X^(p) = base − shift
        change = np.any(np.abs(np.diff(shifts, axis=0)) > 1e-12 * (1.0 + np.abs(shifts[1:])), axis=(1, 2))
        starts = np.concatenate([[0], np.nonzero(change)[0] + 1])
        lengths = np.diff(np.concatenate([starts, [base.shape[0]]]))
        return cls(base, shifts[starts], lengths, time=time)

    @property
    def n_frames(self) -> int:
        return self.offsets.shape[1]

    def frames(self) -> np.ndarray:
        """The explicit frame data (P, N, F)."""
        seg = np.repeat(np.arange(self.lengths.size), self.lengths)
        return self.data[None] - self.offsets[seg].transpose(1, 0, 2)


def check_data(X: Any, what: str, n_features: int | None = None) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[0] < 1 or (n_features is not None and X.shape[1] != n_features):
        want = "F" if n_features is None else str(n_features)
        raise GMMError(f"{what}: expected shape (N, {want}), got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise GMMError(f"{what}: contains NaN or infinite values")
    if X.size and np.abs(X).max() > MAX_ABS:
        raise GMMError(f"{what}: values beyond ±{MAX_ABS:g} (their squares overflow)")
    return X
