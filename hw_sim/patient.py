"""The patient's arm under the therapist's hands: an admittance about the intended motion (the closed loop).

The patient intends the (impaired) motion q_int(t) of `hw_sim.kinematics`. The
therapist's applied torque τ moves the arm away from it: per joint j,

    I_j δ̈_j + B_j δ̇_j + K_j δ_j = τ_j(q, q̇) − τ_expected,j(q),    q = q_int + δ,

a mass-spring-damper admittance (joint inertia I from the segment masses, the
patient's own joint stiffness K and damping B). τ_expected is the weight support
the patient has learnt to expect from this therapist (the pair's un-jittered
support), which the intended motion already leans on; everything else the
therapist does — guidance toward the nominal path, damping, corrective pushes,
a trial's stronger or weaker support — changes q. So kinematics and torques are
causally linked as in a real session, and the ground truth is the torque
evaluated at the arm's actual state.

The loop is solved by a fixed-point iteration on whole trials: the therapist's
torque is evaluated on the current estimate of q, its linear part (stiffness
and damping about the path) is moved to the left-hand side, and the linear
per-joint ODE is solved exactly for piecewise-constant input (zero-order-hold
discretisation, `scipy.signal.cont2discrete`, then `lfilter`) from the static
equilibrium of the first sample. Each iteration is vectorised over the trial.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hw_sim import patient_kernel
from hw_sim.design import N_JOINTS

# Joint inertia (kg·m²) for a 70 kg, 1.70 m adult: the distal segments' masses (de Leva 1996
# fractions, as daq.body uses) at their distances from each joint axis, rounded. Scaled by
# mass × height² per subject. Trunk and clavicle joints carry the whole arm (and the trunk).
BASE_INERTIA_KG_M2 = np.array([4.0, 4.0, 1.2, 0.12, 0.12, 0.18, 0.18, 0.02, 0.07, 0.003])
# The patient's own joint stiffness (N·m/rad) while moving: tens of N·m/rad at the trunk (seated,
# braced), about 10-20 at shoulder and elbow, a few at the forearm — the order of magnitude reported
# for the moving human arm (e.g. Gomi & Kawato 1997 for shoulder and elbow); the simulation's
# assumption, scaled per persona.
BASE_STIFFNESS_NM_PER_RAD = np.array([80.0, 80.0, 40.0, 30.0, 30.0, 15.0, 15.0, 8.0, 10.0, 2.0])
DAMPING_RATIO = 0.7
# Weak muscles are compliant: P1 (severe weakness) yields most to the therapist.
PERSONA_STIFFNESS = {"P1": (0.35, 0.55), "P2": (0.6, 0.8), "P3": (0.8, 1.0)}
PASSES = 1  # a second pass changes q by < 0.02 rad (measured on pair 1 of seed 0): not worth its time
SLOW_STEP = 5  # the slowly varying terms are evaluated on every 5th sample (50 ms) and interpolated


@dataclass(frozen=True)
class ArmAdmittance:
    """A patient's arm about the intended motion: inertia (10,) kg·m², stiffness (10,) N·m/rad, damping (10,)."""

    inertia: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray

    def as_dict(self) -> dict[str, list[float]]:
        return {
            "inertia_kg_m2": np.asarray(self.inertia).tolist(),
            "stiffness_nm_per_rad": np.asarray(self.stiffness).tolist(),
            "damping_nms_per_rad": np.asarray(self.damping).tolist(),
        }


def draw_admittance(persona: str, rng: np.random.Generator, height_m: float, mass_kg: float) -> ArmAdmittance:
    """A patient's admittance: inertia scaled from the anthropometrics, stiffness per persona and joint."""
    inertia = BASE_INERTIA_KG_M2 * (mass_kg / 70.0) * (height_m / 1.70) ** 2
    lo, hi = PERSONA_STIFFNESS[persona]
    stiffness = BASE_STIFFNESS_NM_PER_RAD * rng.uniform(lo, hi) * np.exp(rng.normal(0.0, 0.15, N_JOINTS))
    damping = 2.0 * DAMPING_RATIO * np.sqrt(stiffness * inertia)
    return ArmAdmittance(inertia, stiffness, damping)


def simulate(
    adm: ArmAdmittance,
    q_int: np.ndarray,
    qdot_int: np.ndarray,
    slow: np.ndarray,
    stiffness: np.ndarray,
    damping: np.ndarray,
    path: np.ndarray,
    push_postures: np.ndarray,
    push_gain: np.ndarray,
    push_width: float,
    dt: float,
    compiled: bool | None = None,
) -> np.ndarray:
    """One pass of the closed loop: the arm's q (N, 10) under the therapist's torque, stepped at dt.

    The fast terms of the policy (guidance toward the nearest point of `path`, damping, corrective
    pushes toward `push_postures`; hw_sim.therapist.policy_terms) are evaluated at every step on the
    arm's current state; `slow` (N, 10) is the rest, evaluated beforehand: weight and object support
    less what the patient expects, and what the cuffs cannot apply of the fast terms (both vary
    slowly with the posture). Backward Euler on the linear part (the patient's and the therapist's
    stiffness and damping), so any joint inertia is stable at the 100 Hz grid.

    compiled: step in hw_sim.patient_kernel's compiled loop (None: when this process loaded it, as the
    cohort writer does — a single session does not pay numba's import; False: this numpy loop, the
    reference the kernel is tested against).
    """
    n = q_int.shape[0]
    kk = adm.stiffness + stiffness
    bb = adm.damping + damping
    inv_i = dt / adm.inertia
    denom = 1.0 + inv_i * bb + dt * inv_i * kk
    delta = np.zeros(N_JOINTS)
    vel = np.zeros(N_JOINTS)
    q_out = np.empty_like(q_int)
    m = path.shape[0]
    k_near = int(np.argmin(((path - q_int[0]) ** 2).sum(1)))
    two_w2 = 2.0 * push_width**2
    base = slow - damping * qdot_int  # the parts that do not depend on the arm's deviation
    kernel = patient_kernel.loaded() if compiled is None else patient_kernel.load() if compiled else None
    if compiled and kernel is None:
        raise RuntimeError("hw_sim.patient.simulate(compiled=True): numba is not installed")
    if kernel is not None:
        c = np.ascontiguousarray
        f64 = np.float64
        q_c = c(q_int, dtype=f64)
        q_out = np.empty_like(q_c)
        kernel(
            q_c,
            c(base, dtype=f64),
            *(c(np.broadcast_to(np.asarray(v, dtype=f64), (N_JOINTS,))) for v in (stiffness, kk, inv_i, denom)),
            c(path, dtype=f64),
            c(push_postures, dtype=f64),
            c(np.broadcast_to(np.asarray(push_gain, dtype=f64), (N_JOINTS,))),
            float(two_w2),
            float(dt),
            q_out,
        )
        return q_out
    for i in range(n):
        q = q_int[i] + delta
        # the nearest path point moves slowly: search around the last one, the whole path at the window's edge
        lo, hi = max(0, k_near - 12), min(m, k_near + 13)
        k_near = lo + int(np.argmin(((path[lo:hi] - q) ** 2).sum(1)))
        if (k_near == lo and lo > 0) or (k_near == hi - 1 and hi < m):
            k_near = int(np.argmin(((path - q) ** 2).sum(1)))
        diff = push_postures - q  # (P, 10)
        push = push_gain * (np.exp(-(diff**2).sum(1) / two_w2) @ diff)
        force = stiffness * (path[k_near] - q_int[i]) + push + base[i]  # the torque but for -K δ - D δ̇
        if i == 0:  # start at rest at the first sample's static equilibrium (no transient at trial start)
            for _ in range(4):
                delta = force / kk
                diff = push_postures - (q_int[0] + delta)
                push = push_gain * (np.exp(-(diff**2).sum(1) / two_w2) @ diff)
                force = stiffness * (path[k_near] - q_int[0]) + push + base[0]
        vel = (vel + inv_i * (force - kk * delta)) / denom
        delta = delta + dt * vel
        q_out[i] = q_int[i] + delta
    return q_out


def upsample(x: np.ndarray, n: int, step: int) -> np.ndarray:
    """Linear interpolation of x (ceil(n / step), ...) taken at every step-th sample back to n samples."""
    pos = np.arange(n) / step
    i0 = np.minimum(pos.astype(np.int64), x.shape[0] - 1)
    i1 = np.minimum(i0 + 1, x.shape[0] - 1)
    f = (pos - i0).reshape((n,) + (1,) * (x.ndim - 1))
    return (1.0 - f) * x[i0] + f * x[i1]


def projection_matrices(jacobians: np.ndarray, torque_length_m: float = 0.05, rcond: float = 0.02) -> np.ndarray:
    """(N, 10, 10) the projections of hw_sim.wrenches.reachable_torques (the torques the cuffs can apply)."""
    jac = np.asarray(jacobians, dtype=np.float64)
    n = jac.shape[0]
    scale = np.tile(np.array([1.0] * 3 + [torque_length_m] * 3), 3)
    a = np.swapaxes(jac.reshape(n, 18, N_JOINTS), 1, 2) * scale
    values, vectors = np.linalg.eigh(a @ np.swapaxes(a, 1, 2))
    keep = values >= rcond**2 * values[:, -1:]
    v = vectors * keep[:, None, :]
    return v @ np.swapaxes(v, 1, 2)
