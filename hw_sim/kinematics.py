"""The patient's kinematics: minimum-jerk sub-movements between task-point postures, then the impairment."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hw_sim.design import (
    ANTIGRAVITY_JOINTS,
    CLAVICLE_ELEVATION,
    DT_S,
    DWELL_S,
    ELBOW_FLEXION,
    FOREARM_PRONATION,
    HOME_ANATOMICAL,
    MOVE_S,
    N_JOINTS,
    POST_ROLL_S,
    PRE_ROLL_S,
    SHOULDER_FLEXION,
    TRUNK_FLEXION,
    TRUNK_LATERAL,
    TaskSpec,
    Variation,
    anatomical,
    nominal_task_postures,
)
from hw_sim.personas import Impairment, PolicyParams


def minimum_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk position profile 10 s^3 - 15 s^4 + 6 s^5 on s in [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 + s * (-15.0 + 6.0 * s))


def _bell(s: np.ndarray) -> np.ndarray:
    """16 s^2 (1-s)^2: a bump that is 1 mid-movement and flat (zero slope) at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return 16.0 * s**2 * (1.0 - s) ** 2


def apply_synergy(q: np.ndarray, impairment: Impairment, load_factor: float = 1.0) -> np.ndarray:
    """P3's shoulder hitching and trunk lean as a pointwise function of shoulder flexion.

    Clavicle elevation and forward trunk flexion grow with the shoulder flexion above
    home (the trunk also bends to the left, away from the arm). q: (..., 10) -> (..., 10).
    Identity for personas without synergy.
    """
    if impairment.hitch_gain == 0.0 and impairment.trunk_gain == 0.0:
        return q
    a = anatomical(np.asarray(q, dtype=np.float64))
    lift = load_factor * np.maximum(0.0, a[..., SHOULDER_FLEXION] - HOME_ANATOMICAL[SHOULDER_FLEXION])
    a[..., CLAVICLE_ELEVATION] += impairment.hitch_gain * lift
    a[..., TRUNK_FLEXION] += impairment.trunk_gain * lift
    a[..., TRUNK_LATERAL] -= 0.5 * impairment.trunk_gain * lift
    return anatomical(a)


def impaired_targets(targets: np.ndarray, impairment: Impairment) -> np.ndarray:
    """Task-point targets (P, 10) after the range limits of P1 (anti-gravity) and P2 (forearm)."""
    out = targets.copy()
    if impairment.persona == "P1":
        cols = list(ANTIGRAVITY_JOINTS)
    elif impairment.persona == "P2":
        cols = [FOREARM_PRONATION]
    else:
        return out
    home = targets[0]
    out[:, cols] = home[cols] + impairment.range_fraction * (targets[:, cols] - home[cols])
    return out


@dataclass(frozen=True)
class Trial:
    """One generated trial on the 100 Hz grid.

    t: (N,) s from the trial start; q, qdot, tau: (N, 10) rad, rad/s, N·m (tau the
    therapist's ground truth); task_points: (P,) sample indices (TP0 = movement
    onset, TPk = arrival at posture k); task_postures: (P, 10) the postures the
    patient reached; nominal_postures: (P, 10) the unimpaired ones the therapist
    guides toward; levels: {factor: level}.
    """

    pair: int
    persona: str
    task: str
    variation: Variation
    levels: dict[str, str]
    repetition: int
    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    tau: np.ndarray
    task_points: np.ndarray
    task_postures: np.ndarray
    nominal_postures: np.ndarray
    object_mass_kg: float = 0.0
    policy: PolicyParams | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return self.t.shape[0]


@dataclass(frozen=True)
class Kinematics:
    """A trial's patient kinematics (see Trial for shapes)."""

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    task_points: np.ndarray
    task_postures: np.ndarray


def _samples(duration_s: float) -> int:
    return max(1, int(round(duration_s / DT_S)))


def patient_kinematics(
    spec: TaskSpec,
    variation: Variation,
    impairment: Impairment | None,
    rng: np.random.Generator,
    variability: float = 1.0,
) -> Kinematics:
    """One trial's kinematics: minimum-jerk sub-movements through the (impaired) task postures.

    impairment None gives the unimpaired movement (a reference for the checks);
    variability scales the trial-to-trial randomness (0 = the nominal trial).
    """
    persona = spec.persona
    nominal = nominal_task_postures(spec, variation)
    n_tp = nominal.shape[0]
    imp = impairment if impairment is not None else Impairment(persona, 1.0, 1.0)

    # Trial-to-trial amplitude: each excursion from home scaled, plus a small posture offset.
    targets = nominal.copy()
    scale = np.exp(rng.normal(0.0, 0.05 * variability, (n_tp, 1)))
    targets = targets[0] + scale * (targets - targets[0])
    sd = np.full((n_tp, 1), 0.03)
    sd[0] = sd[-1] = 0.015
    targets = targets + rng.normal(0.0, 1.0, targets.shape) * sd * variability
    targets = impaired_targets(targets, imp)

    moves = np.array(MOVE_S[persona]) * imp.slowness * np.exp(rng.normal(0, 0.08 * variability, n_tp - 1))
    dwells = np.array(DWELL_S[persona]) * np.exp(rng.normal(0, 0.15 * variability, n_tp - 2))
    n_move = [_samples(d) for d in moves]
    n_dwell = [_samples(d) for d in dwells] + [_samples(POST_ROLL_S)]
    n_pre = _samples(PRE_ROLL_S)
    n = n_pre + sum(n_move) + sum(n_dwell) + 1
    t = np.arange(n) * DT_S

    # Mid-movement path curvature: the hand lifts over the table (elbow, shoulder) and, for P1,
    # the weak arm sags.
    bumps = rng.normal(0.0, 0.03 * variability, (n_tp - 1, N_JOINTS))
    bumps[:, SHOULDER_FLEXION] += 0.06 - imp.sag_rad
    bumps[:, ELBOW_FLEXION] += 0.08

    q = np.empty((n, N_JOINTS))
    q[: n_pre + 1] = targets[0]
    tps = [n_pre]
    i0 = n_pre
    phase = rng.uniform(0, 2 * np.pi)
    for k in range(n_tp - 1):
        m = n_move[k]
        s = np.arange(1, m + 1) / m
        seg = targets[k] + (targets[k + 1] - targets[k]) * minimum_jerk(s)[:, None]
        seg += bumps[k] * _bell(s)[:, None]
        if imp.pronation_lag > 0.0:
            lag = imp.pronation_lag
            s_f = (s - lag) / (1.0 - lag)
            seg[:, FOREARM_PRONATION] = (
                targets[k, FOREARM_PRONATION]
                + (targets[k + 1, FOREARM_PRONATION] - targets[k, FOREARM_PRONATION]) * minimum_jerk(s_f)
                + bumps[k, FOREARM_PRONATION] * _bell(s)
            )
        if imp.tremor_rad > 0.0:
            tt = t[i0 + 1 : i0 + m + 1]
            seg[:, FOREARM_PRONATION] += imp.tremor_rad * np.sin(2 * np.pi * imp.tremor_hz * tt + phase) * _bell(s)
        q[i0 + 1 : i0 + m + 1] = seg
        i0 += m
        tps.append(i0)
        q[i0 + 1 : i0 + n_dwell[k] + 1] = targets[k + 1]
        i0 += n_dwell[k]
    assert i0 == n - 1

    load = 1.0
    if persona == "P3" and variation.levels[0] == "full":
        load = 1.3  # a heavier jug, more compensation
    q = apply_synergy(q, imp, load)
    postures = apply_synergy(targets, imp, load)
    qdot = np.gradient(q, DT_S, axis=0, edge_order=2)
    return Kinematics(t, q, qdot, np.asarray(tps, dtype=np.int64), postures)


def nominal_path(spec: TaskSpec, variation: Variation, samples_per_move: int = 60) -> np.ndarray:
    """The variation's unimpaired task path (the therapist's reference). Returns (M, 10) rad."""
    postures = nominal_task_postures(spec, variation)
    s = np.linspace(0.0, 1.0, samples_per_move)
    parts = [
        postures[k] + (postures[k + 1] - postures[k]) * minimum_jerk(s)[:, None] for k in range(postures.shape[0] - 1)
    ]
    return np.concatenate(parts)
