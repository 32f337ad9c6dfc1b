"""The study's outcome measures: a reconstruction against the therapist's own variability in a variation.

For one variation ζ the therapist's R repetitions, aligned to a common length
J (``tau_reps: (R, J, D)``), define per sample j and DOF d

* the band ``[lo, hi] = [min_r τ_r, max_r τ_r]``,
* the mid-range ``m = (hi + lo) / 2`` and half-width ``h = hi − m``.

A reconstruction ``tau_hat: (J, D)`` is then scored per DOF (paper, section 3,
Outcome Measures):

* normalised average reconstruction error ``ε = mean_j |τ̂ − m| / h``: 0 on the
  mid-range, 1 on a bound, > 1 outside the band;
* normalised peak torque difference ``Δτ_peak = |τ̂_peak − m_peak| / (max_r τ_r,peak − m_peak)``
  with ``m_peak = (max_r τ_r,peak + min_r τ_r,peak) / 2``;
* coverage ``C = 100 · mean_j [lo ≤ τ̂ ≤ hi]`` (%).

Definitions the paper leaves open, fixed here:

* **peak**: the signed value of the sample with the largest magnitude of that
  DOF's torque over the trial (the strongest push, whichever its direction).
* **zero-width band**: where the band is narrower than ``floor``, the
  half-width is taken as ``floor``; ``floor = rel_floor · (the DOF's largest
  |τ| over the repetitions)``, at least ``abs_floor`` N·m (defaults 1e-3 and
  1e-6). So a sample where all repetitions agree still scores a finite
  error, proportional to how far τ̂ is from them. Coverage uses the band as is
  (with a tolerance of the same floor, so τ̂ equal to agreeing repetitions is covered).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learners.errors import DemonstrationError

REL_FLOOR = 1e-3
ABS_FLOOR = 1e-6


@dataclass(frozen=True)
class TherapistBand:
    """The therapist's variability in one variation. lo, hi, mid: (J, D); peak_lo/hi/mid: (D,); floor: (D,)."""

    lo: np.ndarray
    hi: np.ndarray
    mid: np.ndarray
    peak_lo: np.ndarray
    peak_hi: np.ndarray
    peak_mid: np.ndarray
    floor: np.ndarray

    @property
    def n_samples(self) -> int:
        return self.mid.shape[0]


def signed_peak(tau: np.ndarray) -> np.ndarray:
    """Per DOF, the signed value of the largest-magnitude sample. tau: (..., J, D) -> (..., D)."""
    tau = np.asarray(tau, dtype=np.float64)
    idx = np.argmax(np.abs(tau), axis=-2)
    return np.take_along_axis(tau, idx[..., None, :], axis=-2)[..., 0, :]


def therapist_band(tau_reps: np.ndarray, rel_floor: float = REL_FLOOR, abs_floor: float = ABS_FLOOR) -> TherapistBand:
    """The band of R aligned repetitions. tau_reps: (R, J, D) N·m, R >= 2."""
    tau_reps = np.asarray(tau_reps, dtype=np.float64)
    if tau_reps.ndim != 3 or tau_reps.shape[0] < 2 or tau_reps.shape[1] < 1:
        raise DemonstrationError(
            f"therapist band: expected (R >= 2, J >= 1, D) aligned repetitions, got {tau_reps.shape}"
        )
    if not np.all(np.isfinite(tau_reps)):
        raise DemonstrationError("therapist band: repetitions contain NaN or infinite values")
    lo = tau_reps.min(axis=0)
    hi = tau_reps.max(axis=0)
    peaks = signed_peak(tau_reps)  # (R, D)
    floor = np.maximum(rel_floor * np.abs(tau_reps).max(axis=(0, 1)), abs_floor)
    return TherapistBand(
        lo=lo,
        hi=hi,
        mid=(hi + lo) / 2,
        peak_lo=peaks.min(axis=0),
        peak_hi=peaks.max(axis=0),
        peak_mid=(peaks.max(axis=0) + peaks.min(axis=0)) / 2,
        floor=floor,
    )


@dataclass(frozen=True)
class OutcomeMeasures:
    """Per DOF (D,): epsilon, delta_peak (dimensionless), coverage (%)."""

    epsilon: np.ndarray
    delta_peak: np.ndarray
    coverage: np.ndarray

    def dof_mean(self) -> dict[str, float]:
        """Averaged over the DOFs, as the study does before its statistics."""
        return {
            "epsilon": float(np.mean(self.epsilon)),
            "delta_peak": float(np.mean(self.delta_peak)),
            "coverage": float(np.mean(self.coverage)),
        }


def outcome_measures(tau_hat: np.ndarray, band: TherapistBand) -> OutcomeMeasures:
    """Score a reconstruction tau_hat (J, D) against a band of the same length."""
    tau_hat = np.asarray(tau_hat, dtype=np.float64)
    if tau_hat.shape != band.mid.shape:
        raise DemonstrationError(
            f"outcome measures: reconstruction shape {tau_hat.shape} != band shape {band.mid.shape}"
        )
    if not np.all(np.isfinite(tau_hat)):
        raise DemonstrationError("outcome measures: reconstruction contains NaN or infinite values")
    half = np.maximum(band.hi - band.mid, band.floor)
    epsilon = np.mean(np.abs(tau_hat - band.mid) / half, axis=0)
    peak_half = np.maximum(band.peak_hi - band.peak_mid, band.floor)
    delta_peak = np.abs(signed_peak(tau_hat) - band.peak_mid) / peak_half
    tol = np.where(band.hi - band.lo < band.floor, band.floor, 0.0)
    inside = (tau_hat >= band.lo - tol) & (tau_hat <= band.hi + tol)
    coverage = 100.0 * np.mean(inside, axis=0)
    return OutcomeMeasures(epsilon=epsilon, delta_peak=delta_peak, coverage=coverage)
