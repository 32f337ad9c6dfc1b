"""The cohort's pairs: each persona's impairment and each therapist's policy parameters, drawn per pair."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from hw_sim.design import FOREARM_PRONATION, KEY_PAIR, N_JOINTS, TASKS, rng_for
from hw_sim.errors import SimError
from hw_sim.patient import ArmAdmittance, draw_admittance


@dataclass(frozen=True)
class Impairment:
    """A persona's impairment, drawn per pair (values documented in the module docstring)."""

    persona: str
    slowness: float  # duration multiplier
    range_fraction: float  # fraction of the excursion reached on the impaired joints
    sag_rad: float = 0.0  # P1: shoulder flexion drop mid-movement
    pronation_lag: float = 0.0  # P2: fraction of each sub-movement before the forearm follows
    tremor_rad: float = 0.0  # P2: forearm oscillation amplitude
    tremor_hz: float = 5.0
    hitch_gain: float = 0.0  # P3: clavicle elevation per rad of shoulder flexion above home
    trunk_gain: float = 0.0  # P3: trunk flexion per rad of shoulder flexion above home


def draw_impairment(persona: str, rng: np.random.Generator) -> Impairment:
    if persona == "P1":
        return Impairment(
            "P1",
            slowness=rng.uniform(1.7, 2.2),
            range_fraction=rng.uniform(0.55, 0.70),
            sag_rad=rng.uniform(0.06, 0.12),
        )
    if persona == "P2":
        return Impairment(
            "P2",
            slowness=rng.uniform(1.2, 1.4),
            range_fraction=rng.uniform(0.40, 0.60),
            pronation_lag=rng.uniform(0.2, 0.35),
            tremor_rad=rng.uniform(0.01, 0.03),
            tremor_hz=rng.uniform(4.0, 6.0),
        )
    if persona == "P3":
        return Impairment(
            "P3",
            slowness=rng.uniform(1.05, 1.2),
            range_fraction=1.0,
            hitch_gain=rng.uniform(0.25, 0.40),
            trunk_gain=rng.uniform(0.10, 0.20),
        )
    raise SimError(f"persona: expected P1, P2 or P3, got {persona!r}")


@dataclass(frozen=True)
class PolicyParams:
    """A therapist's policy parameters for one pair and task (see the module docstring).

    support_fraction: share of the arm's weight carried; stiffness_nm_per_rad,
    damping_nms_per_rad, push_gain_nm_per_rad: (10,); push_width_rad: reach of
    the corrective pushes around each task posture; object_support_fraction:
    share of the carried object's weight taken at the forearm cuff.
    """

    support_fraction: float
    stiffness_nm_per_rad: np.ndarray
    damping_nms_per_rad: np.ndarray
    push_gain_nm_per_rad: np.ndarray
    push_width_rad: float
    object_support_fraction: float = 0.0

    def jittered(self, rng: np.random.Generator, sd: float = 0.10) -> PolicyParams:
        """The same therapist on another trial: every gain times exp(N(0, sd))."""

        def j(x: Any) -> Any:
            return x * np.exp(rng.normal(0.0, sd, np.shape(x)))

        return PolicyParams(
            support_fraction=float(np.clip(j(self.support_fraction), 0.0, 1.0)),
            stiffness_nm_per_rad=j(self.stiffness_nm_per_rad),
            damping_nms_per_rad=j(self.damping_nms_per_rad),
            push_gain_nm_per_rad=j(self.push_gain_nm_per_rad),
            push_width_rad=float(j(self.push_width_rad)),
            object_support_fraction=float(np.clip(j(self.object_support_fraction), 0.0, 1.0)),
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "support_fraction": self.support_fraction,
            "stiffness_nm_per_rad": np.asarray(self.stiffness_nm_per_rad).tolist(),
            "damping_nms_per_rad": np.asarray(self.damping_nms_per_rad).tolist(),
            "push_gain_nm_per_rad": np.asarray(self.push_gain_nm_per_rad).tolist(),
            "push_width_rad": self.push_width_rad,
            "object_support_fraction": self.object_support_fraction,
        }


# Guidance stiffness by joint (N·m/rad): stiff trunk and shoulder, soft forearm.
_BASE_STIFFNESS = np.array([12.0, 10.0, 8.0, 6.0, 6.0, 10.0, 8.0, 5.0, 6.0, 1.5])
# Which joints each persona's corrective pushes act on (relative emphasis).
_PUSH_EMPHASIS = {
    "P1": np.array([0.0, 0.0, 0.0, 0.2, 0.2, 1.0, 0.6, 0.4, 1.0, 0.2]),
    "P2": np.array([0.0, 0.0, 0.0, 0.1, 0.1, 0.3, 0.3, 0.5, 0.5, 0.4]),
    "P3": np.array([1.0, 1.0, 0.5, 0.5, 1.5, 0.3, 0.3, 0.2, 0.2, 0.3]),
}
_SUPPORT_RANGE = {"P1": (0.50, 0.80), "P2": (0.25, 0.45), "P3": (0.10, 0.25)}


def draw_policy(persona: str, rng: np.random.Generator) -> PolicyParams:
    style = rng.uniform(0.6, 1.5)  # a firm or a light-handed therapist
    per_joint = np.exp(rng.normal(0.0, 0.2, N_JOINTS))
    stiffness = _BASE_STIFFNESS * style * per_joint
    if persona == "P2":
        stiffness[FOREARM_PRONATION] *= 2.0  # guides the forearm the patient cannot control
    damping = stiffness * rng.uniform(0.05, 0.15)
    push = _PUSH_EMPHASIS[persona] * _BASE_STIFFNESS.mean() * rng.uniform(0.8, 2.0)
    return PolicyParams(
        support_fraction=float(rng.uniform(*_SUPPORT_RANGE[persona])),
        stiffness_nm_per_rad=stiffness,
        damping_nms_per_rad=damping,
        push_gain_nm_per_rad=push,
        push_width_rad=float(rng.uniform(0.25, 0.40)),
        object_support_fraction=float(rng.uniform(0.2, 0.5)) if persona == "P3" else 0.0,
    )


@dataclass(frozen=True)
class PairSpec:
    """One therapist-patient pair: the patient's anthropometrics, impairments, therapist policies."""

    index: int  # 1-based
    seed: int
    height_m: float
    mass_kg: float
    impairments: Mapping[str, Impairment]
    policies: Mapping[str, PolicyParams]
    admittances: Mapping[str, ArmAdmittance] | None = None  # None: open loop (the intended motion as is)

    def metadata(self) -> dict[str, str]:
        return {
            "pair": str(self.index),
            "seed": str(self.seed),
            "height_m": f"{self.height_m:.4f}",
            "mass_kg": f"{self.mass_kg:.3f}",
        }


def make_pair(seed: int, index: int) -> PairSpec:
    """Pair `index` (1-based) of the cohort of `seed`."""
    if index < 1:
        raise SimError(f"pair: expected a 1-based index, got {index}")
    rng = rng_for(seed, KEY_PAIR, index)
    height = float(np.clip(rng.normal(1.694, 0.07), 1.50, 1.95))
    bmi = float(np.clip(rng.normal(22.5, 2.5), 17.5, 32.0))
    mass = bmi * height**2
    impairments = {p: draw_impairment(p, rng) for p in TASKS}
    policies = {p: draw_policy(p, rng) for p in TASKS}
    admittances = {p: draw_admittance(p, rng, height, float(mass)) for p in TASKS}  # drawn last: the rest unchanged
    return PairSpec(index, int(seed), height, float(mass), impairments, policies, admittances)


def make_cohort(pairs: int = 14, seed: int = 0) -> tuple[PairSpec, ...]:
    """The cohort: `pairs` therapist-patient pairs (default 14, as in the study)."""
    if pairs < 1:
        raise SimError(f"--pairs: expected a positive number of pairs, got {pairs}")
    return tuple(make_pair(seed, i) for i in range(1, pairs + 1))
