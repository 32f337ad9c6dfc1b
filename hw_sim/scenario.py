"""The synthetic therapist-patient cohort: patient kinematics and the therapist's ground-truth torques.

Study design after the paper's section 3 ("Patient personas"): three personas,
each with one task, two variation factors (2 x 3 levels = 6 variations) and 4
repetitions per variation. Everything here is deterministic given a seed: each
pair, and each trial of a pair, draws from its own numpy Generator seeded by
``SeedSequence(seed, spawn_key=(...))``, so one trial can be regenerated alone.

Joint order of ``q`` (DESIGN.md): trunk flexion, lateral, rotation; clavicle
protraction, elevation; shoulder flexion, abduction, rotation; elbow flexion,
forearm pronation. Radians, seconds, N·m.

Patient kinematics: minimum-jerk sub-movements between task-point postures
(the variation levels move the postures), held for a short dwell at each task
point (grasp, scoop, pour), then the persona's impairment:

- P1, severe weakness (FMA-UE 8/66, cannot move against gravity): slow
  (x1.7-2.2 durations), only 55-70 % of the anti-gravity excursion (shoulder
  flexion/abduction, elbow extension) and the arm sags mid-movement.
- P2, moderate (limited wrist and fine motor control): 40-60 % of the
  required forearm pronation/supination, pronation lagging the rest of the
  arm within each sub-movement, and a small 4-6 Hz forearm oscillation (0.01-0.03 rad).
- P3, mild (shoulder hitching, synergistic movements): clavicle elevation and
  forward/lateral trunk lean that grow with shoulder flexion (more with a
  full jug), slightly slow.

Therapist policy (the ground truth g(q, qdot, variation), projected onto the torques
the three cuffs can apply), per pair and task:
``tau = a G(q) + K (q_path(q) - q) - D qdot + sum_p exp(-|q - q_p|^2 / 2 w^2) K_p (q_p - q)
(+ b * jug weight for P3)``: partial support of the arm's weight (G from the
body model), guidance toward the nearest point of the variation's nominal
(unimpaired) path, viscous damping, and corrective pushes toward the nominal
task postures that act only near them. Parameters differ per pair and are
jittered trial to trial.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from daq.body import JOINT_NAMES  # the joint order of q everywhere
from hw_sim.errors import SimError
from hw_sim.wrenches import reachable_torques

N_JOINTS = 10
DT_S = 0.01  # the 100 Hz grid of the interaction profile
RATE_HZ = 100

(
    TRUNK_FLEXION,
    TRUNK_LATERAL,
    TRUNK_ROTATION,
    CLAVICLE_PROTRACTION,
    CLAVICLE_ELEVATION,
    SHOULDER_FLEXION,
    SHOULDER_ABDUCTION,
    SHOULDER_ROTATION,
    ELBOW_FLEXION,
    FOREARM_PRONATION,
) = range(N_JOINTS)

# spawn_key tags, so the streams of one pair never collide.
_KEY_PAIR = 0
_KEY_TRIAL = 1
_TASK_CODES = {"P1": 1, "P2": 2, "P3": 3}


def rng_for(seed: int, *key: int) -> np.random.Generator:
    """The Generator of one part of the cohort: ``SeedSequence(seed, spawn_key=key)``."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=tuple(int(k) for k in key)))


# --------------------------------------------------------------------------- study design


@dataclass(frozen=True)
class Factor:
    """One variation factor and its levels (in the paper's order)."""

    name: str
    levels: tuple[str, ...]


@dataclass(frozen=True)
class Variation:
    """One variation of a task: index 1..6 (first factor major), its two levels."""

    index: int
    levels: tuple[str, str]

    @property
    def label(self) -> str:
        return "/".join(self.levels)


@dataclass(frozen=True)
class TaskSpec:
    """A persona's task: task points, variation factors, sub-tasks."""

    persona: str
    name: str
    description: str
    task_points: int
    factors: tuple[Factor, Factor]
    sub_tasks: tuple[str, ...]

    @property
    def variations(self) -> tuple[Variation, ...]:
        a, b = self.factors
        out = []
        for la in a.levels:
            for lb in b.levels:
                out.append(Variation(len(out) + 1, (la, lb)))
        return tuple(out)

    def variation(self, index: int) -> Variation:
        if not 1 <= index <= len(self.variations):
            raise SimError(f"{self.persona}: variation: expected 1..{len(self.variations)}, got {index}")
        return self.variations[index - 1]

    def levels_dict(self, variation: Variation) -> dict[str, str]:
        return {f.name: lvl for f, lvl in zip(self.factors, variation.levels, strict=True)}


TASKS: dict[str, TaskSpec] = {
    "P1": TaskSpec(
        "P1",
        "reach_cup",
        "Reaching towards a cup and return",
        3,
        (
            Factor("cup_distance", ("close", "far")),
            Factor("shoulder_rotation", ("external", "none", "internal")),
        ),
        ("move wrist from home (TP0) to cup (TP1)", "move wrist from cup (TP1) to home (TP2)"),
    ),
    "P2": TaskSpec(
        "P2",
        "spoon_transport",
        "Using utensils to transport food",
        5,
        (
            Factor("spoon_orientation", ("upright", "sideways")),
            Factor("plate_distance", ("close", "middle", "far")),
        ),
        (
            "move wrist from home (TP0) to hold spoon (TP1)",
            "move spoon (TP1) to rice bowl (TP2) and scoop",
            "move spoon (TP2) to plate (TP3) and finish pouring",
            "move spoon (TP3) to home (TP4)",
        ),
    ),
    "P3": TaskSpec(
        "P3",
        "jug_pour",
        "Pour water from a jug",
        5,
        (
            Factor("jug_volume", ("half", "full")),
            Factor("bowl_distance", ("close", "middle", "far")),
        ),
        (
            "move wrist from home (TP0) to hold jug (TP1)",
            "move jug (TP1) to rice bowl (TP2) and finish pouring set amount",
            "move jug (TP2) and release at original jug position (TP3)",
            "move wrist (TP3) to home (TP4)",
        ),
    ),
}

REPETITIONS = 4


def task_spec(task: str) -> TaskSpec:
    """The TaskSpec of a persona ("P1") or task name ("reach_cup")."""
    if task in TASKS:
        return TASKS[task]
    for spec in TASKS.values():
        if spec.name == task:
            return spec
    names = ", ".join(f"{p} ({s.name})" for p, s in TASKS.items())
    raise SimError(f"task: expected one of {names}, got {task!r}")


# --------------------------------------------------------------------------- postures

# The body model's joints are right-handed about ISB axes, so some anatomical motions are negative
# angles (daq.body): forward trunk flexion, clavicle elevation and shoulder abduction. Postures and
# impairments are written in anatomical terms (positive = the motion the joint is named after;
# trunk lateral positive = bending to the right, shoulder rotation positive = internal) and
# multiplied by this sign to give q.
ANATOMICAL_SIGN = np.array([-1.0, 1.0, 1.0, 1.0, -1.0, 1.0, -1.0, 1.0, 1.0, 1.0])


def anatomical(q: np.ndarray) -> np.ndarray:
    """q (..., 10) in anatomical terms (positive = flexion, elevation, abduction, ...); its own inverse."""
    return np.asarray(q) * ANATOMICAL_SIGN


# Seated at a table, hand resting on it in front of the body, palm down (anatomical terms).
_HOME_A = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.20, 0.15, 0.0, 1.45, 1.20])
HOME_POSTURE = anatomical(_HOME_A)


def _posture(**angles: float) -> np.ndarray:
    """A posture given in anatomical terms (others as at home), returned as q."""
    a = _HOME_A.copy()
    for name, value in angles.items():
        a[JOINT_NAMES.index(name)] = value
    return anatomical(a)


def nominal_task_postures(spec: TaskSpec, variation: Variation) -> np.ndarray:
    """The unimpaired posture at each task point of a variation. Returns (P, 10) rad."""
    la, lb = variation.levels
    home = HOME_POSTURE.copy()
    if spec.persona == "P1":
        far = la == "far"
        rotation = {"external": -0.40, "none": 0.0, "internal": 0.40}[lb]
        cup = _posture(
            trunk_flexion=0.15 if far else 0.04,
            clavicle_protraction=0.12 if far else 0.04,
            shoulder_flexion=1.00 if far else 0.62,
            shoulder_abduction=0.18,
            shoulder_rotation=rotation,
            elbow_flexion=0.35 if far else 0.90,
            forearm_pronation=0.30,
        )
        return np.stack([home, cup, home])
    if spec.persona == "P2":
        grip = {"upright": 0.15, "sideways": 0.90}[la]
        reach = {"close": 0, "middle": 1, "far": 2}[lb]
        spoon = _posture(shoulder_flexion=0.38, shoulder_abduction=0.10, elbow_flexion=1.20,
                         forearm_pronation=grip)
        bowl = _posture(trunk_flexion=0.05, shoulder_flexion=0.58, shoulder_abduction=0.08,
                        shoulder_rotation=0.10, elbow_flexion=1.00, forearm_pronation=grip - 0.50)
        plate = _posture(
            trunk_flexion=0.03 + 0.05 * reach,
            clavicle_protraction=0.03 * reach,
            shoulder_flexion=0.45 + 0.25 * reach,
            shoulder_abduction=0.35,
            shoulder_rotation=-0.10,
            elbow_flexion=1.10 - 0.30 * reach,
            forearm_pronation=grip + 0.50,
        )
        return np.stack([home, spoon, bowl, plate, home])
    if spec.persona == "P3":
        reach = {"close": 0, "middle": 1, "far": 2}[lb]
        tilt = {"half": 0.95, "full": 0.60}[la]  # a half-full jug is tipped further to pour
        jug = _posture(shoulder_flexion=0.50, shoulder_abduction=0.28, elbow_flexion=1.00,
                       forearm_pronation=0.10)
        pour = _posture(
            trunk_flexion=0.03 + 0.05 * reach,
            clavicle_protraction=0.04 * reach,
            shoulder_flexion=0.55 + 0.25 * reach,
            shoulder_abduction=0.06,
            shoulder_rotation=0.20,
            elbow_flexion=1.10 - 0.30 * reach,
            forearm_pronation=0.10 + tilt,
        )
        return np.stack([home, jug, pour, jug.copy(), home])
    raise SimError(f"persona: expected P1, P2 or P3, got {spec.persona!r}")


# Healthy sub-movement durations (s) and dwells after each arrival (s).
_MOVE_S = {"P1": (1.3, 1.3), "P2": (1.0, 1.1, 1.2, 1.1), "P3": (1.1, 1.3, 1.3, 1.1)}
_DWELL_S = {"P1": (0.6,), "P2": (0.5, 0.9, 0.8), "P3": (0.6, 1.6, 0.4)}
PRE_ROLL_S = 0.5
POST_ROLL_S = 0.5
_ANTIGRAVITY = (SHOULDER_FLEXION, SHOULDER_ABDUCTION, ELBOW_FLEXION)


def object_mass_kg(spec: TaskSpec, variation: Variation) -> float:
    """Mass carried in the hand between task points (the jug of P3; kg)."""
    if spec.persona == "P3":
        return {"half": 0.75, "full": 1.25}[variation.levels[0]]
    return 0.0


def carrying(spec: TaskSpec) -> tuple[int, int]:
    """Task points (first, last) between which the object is held."""
    return (1, 3) if spec.persona == "P3" else (0, -1)


# --------------------------------------------------------------------------- impairments and pairs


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
        return Impairment("P1", slowness=rng.uniform(1.7, 2.2), range_fraction=rng.uniform(0.55, 0.70),
                          sag_rad=rng.uniform(0.06, 0.12))
    if persona == "P2":
        return Impairment("P2", slowness=rng.uniform(1.2, 1.4), range_fraction=rng.uniform(0.40, 0.60),
                          pronation_lag=rng.uniform(0.2, 0.35), tremor_rad=rng.uniform(0.01, 0.03),
                          tremor_hz=rng.uniform(4.0, 6.0))
    if persona == "P3":
        return Impairment("P3", slowness=rng.uniform(1.05, 1.2), range_fraction=1.0,
                          hitch_gain=rng.uniform(0.25, 0.40), trunk_gain=rng.uniform(0.10, 0.20))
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

    def metadata(self) -> dict[str, str]:
        return {"pair": str(self.index), "seed": str(self.seed), "height_m": f"{self.height_m:.4f}",
                "mass_kg": f"{self.mass_kg:.3f}"}


def make_pair(seed: int, index: int) -> PairSpec:
    """Pair `index` (1-based) of the cohort of `seed`."""
    if index < 1:
        raise SimError(f"pair: expected a 1-based index, got {index}")
    rng = rng_for(seed, _KEY_PAIR, index)
    height = float(np.clip(rng.normal(1.694, 0.07), 1.50, 1.95))
    bmi = float(np.clip(rng.normal(22.5, 2.5), 17.5, 32.0))
    mass = bmi * height**2
    impairments = {p: draw_impairment(p, rng) for p in TASKS}
    policies = {p: draw_policy(p, rng) for p in TASKS}
    return PairSpec(index, int(seed), height, float(mass), impairments, policies)


def make_cohort(pairs: int = 14, seed: int = 0) -> tuple[PairSpec, ...]:
    """The cohort: `pairs` therapist-patient pairs (default 14, as in the study)."""
    if pairs < 1:
        raise SimError(f"--pairs: expected a positive number of pairs, got {pairs}")
    return tuple(make_pair(seed, i) for i in range(1, pairs + 1))


# --------------------------------------------------------------------------- kinematics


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
    lift = load_factor * np.maximum(0.0, a[..., SHOULDER_FLEXION] - _HOME_A[SHOULDER_FLEXION])
    a[..., CLAVICLE_ELEVATION] += impairment.hitch_gain * lift
    a[..., TRUNK_FLEXION] += impairment.trunk_gain * lift
    a[..., TRUNK_LATERAL] -= 0.5 * impairment.trunk_gain * lift
    return anatomical(a)


def impaired_targets(targets: np.ndarray, impairment: Impairment) -> np.ndarray:
    """Task-point targets (P, 10) after the range limits of P1 (anti-gravity) and P2 (forearm)."""
    out = targets.copy()
    if impairment.persona == "P1":
        cols = list(_ANTIGRAVITY)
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

    moves = np.array(_MOVE_S[persona]) * imp.slowness * np.exp(rng.normal(0, 0.08 * variability, n_tp - 1))
    dwells = np.array(_DWELL_S[persona]) * np.exp(rng.normal(0, 0.15 * variability, n_tp - 2))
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
            seg[:, FOREARM_PRONATION] = targets[k, FOREARM_PRONATION] + (
                targets[k + 1, FOREARM_PRONATION] - targets[k, FOREARM_PRONATION]
            ) * minimum_jerk(s_f) + bumps[k, FOREARM_PRONATION] * _bell(s)
        if imp.tremor_rad > 0.0:
            tt = t[i0 + 1 : i0 + m + 1]
            seg[:, FOREARM_PRONATION] += (
                imp.tremor_rad * np.sin(2 * np.pi * imp.tremor_hz * tt + phase) * _bell(s)
            )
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
    parts = [postures[k] + (postures[k + 1] - postures[k]) * minimum_jerk(s)[:, None]
             for k in range(postures.shape[0] - 1)]
    return np.concatenate(parts)


# --------------------------------------------------------------------------- therapist policy


class BodyLike(Protocol):
    """What the policy needs of daq.body.UpperBodyModel."""

    def gravity_torques(self, q: np.ndarray) -> np.ndarray: ...

    def jacobians(self, q: np.ndarray) -> np.ndarray: ...

    def sensor_poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def segment_poses(self, q: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]: ...


GRAVITY = np.array([0.0, 0.0, -9.81])
FOREARM_SENSOR = 2


def arm_gravity_torques(body: Any, q: np.ndarray) -> np.ndarray:
    """The generalised gravity of the arm alone (the trunk's own weight left out): q (N, 10) -> (N, 10) N·m.

    body.gravity_torques includes the trunk segment, whose weight the therapist does
    not carry. Its share is on the trunk joints only (Z, X, Y at the pelvis origin):
    tau_j = a_j . (c x (-m g)), with a_j the joint axes in the world, c the trunk's
    centre of mass.
    """
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    total = np.asarray(body.gravity_torques(q)).reshape(q.shape)
    poses = body.segment_poses(q)
    r_pelvis = poses["pelvis"][0]  # (N, 3, 3) world<-pelvis
    r_trunk, p_trunk = poses["trunk"]
    trunk = body.segments["trunk"]
    com = p_trunk + r_trunk @ trunk.com
    moment = np.cross(com, -trunk.mass * GRAVITY)
    c0, s0 = np.cos(q[:, TRUNK_FLEXION, None]), np.sin(q[:, TRUNK_FLEXION, None])
    axes = (
        r_pelvis[:, :, 2],  # Z in the pelvis
        r_pelvis[:, :, 0] * c0 + r_pelvis[:, :, 1] * s0,  # X after Rz(q0)
        r_trunk[:, :, 1],  # Y of the trunk
    )
    out = total.copy()
    for j, axis in zip((TRUNK_FLEXION, TRUNK_LATERAL, TRUNK_ROTATION), axes, strict=True):
        out[:, j] -= np.einsum("nd,nd->n", axis, moment)
    return out


def nearest_on_path(q: np.ndarray, path: np.ndarray) -> np.ndarray:
    """For each q (N, 10), the nearest point of path (M, 10). Returns (N, 10)."""
    d2 = (q**2).sum(1)[:, None] - 2.0 * q @ path.T + (path**2).sum(1)[None, :]
    return path[np.argmin(d2, axis=1)]


def policy_terms(
    body: BodyLike,
    params: PolicyParams,
    q: np.ndarray,
    qdot: np.ndarray,
    path: np.ndarray,
    postures: np.ndarray,
    object_mass_kg: float = 0.0,
    holding: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The therapist's torque, term by term: each (N, 10) N·m; their sum is g(q, qdot, variation).

    q, qdot: (N, 10); path: (M, 10) the nominal task path; postures: (P, 10) nominal
    task postures (pushes act near the inner ones, not at home); holding: (N,) bool,
    where the object is in the hand.
    """
    q = np.atleast_2d(q)
    qdot = np.atleast_2d(qdot)
    support = params.support_fraction * arm_gravity_torques(body, q)
    guidance = params.stiffness_nm_per_rad * (nearest_on_path(q, path) - q)
    damping = -params.damping_nms_per_rad * qdot
    push = np.zeros_like(q)
    for p in postures[1:-1]:
        diff = p - q
        gate = np.exp(-(diff**2).sum(1) / (2.0 * params.push_width_rad**2))
        push += gate[:, None] * params.push_gain_nm_per_rad * diff
    terms = {"support": support, "guidance": guidance, "damping": damping, "push": push}
    if object_mass_kg > 0.0 and params.object_support_fraction > 0.0:
        # Carry part of the object's weight upward at the forearm cuff: tau = J^T [R^T F_up; 0].
        jac = np.asarray(body.jacobians(q)).reshape(q.shape[0], 3, 6, N_JOINTS)[:, FOREARM_SENSOR]
        rot = np.asarray(body.sensor_poses(q)[0]).reshape(q.shape[0], 3, 3, 3)[:, FOREARM_SENSOR]
        f_world = -params.object_support_fraction * object_mass_kg * GRAVITY
        f_local = np.einsum("nji,j->ni", rot, f_world)
        obj = np.einsum("nri,nr->ni", jac[:, :3, :], f_local)
        if holding is not None:
            obj = obj * holding[:, None]
        terms["object"] = obj
    return terms


def therapist_torques(body: BodyLike, params: PolicyParams, q: np.ndarray, qdot: np.ndarray,
                      path: np.ndarray, postures: np.ndarray, object_mass_kg: float = 0.0,
                      holding: np.ndarray | None = None) -> np.ndarray:
    """g(q, qdot, variation): the sum of `policy_terms`. Returns (N, 10) N·m."""
    terms = policy_terms(body, params, q, qdot, path, postures, object_mass_kg, holding)
    return sum(terms.values())  # type: ignore[return-value]


# --------------------------------------------------------------------------- trials


def trial_rng(pair: PairSpec, persona: str, variation: int, repetition: int) -> np.random.Generator:
    return rng_for(pair.seed, _KEY_TRIAL, pair.index, _TASK_CODES[persona], variation, repetition)


def generate_trial(
    pair: PairSpec,
    task: str,
    variation: int,
    repetition: int,
    body: BodyLike | None = None,
    impaired: bool = True,
) -> Trial:
    """One trial (variation 1..6, repetition 1..4) of a pair, regenerable alone.

    body: the patient's daq.body.UpperBodyModel (built from the pair's
    anthropometrics when None; pass it to avoid rebuilding it per trial).
    """
    spec = task_spec(task)
    var = spec.variation(variation)
    if not 1 <= repetition <= REPETITIONS:
        raise SimError(f"repetition: expected 1..{REPETITIONS}, got {repetition}")
    if body is None:
        body = patient_body(pair)
    rng = trial_rng(pair, spec.persona, variation, repetition)
    kin = patient_kinematics(spec, var, pair.impairments[spec.persona] if impaired else None, rng)
    params = pair.policies[spec.persona].jittered(rng)
    mass = object_mass_kg(spec, var)
    holding = None
    if mass > 0.0:
        first, last = carrying(spec)
        idx = np.arange(kin.t.shape[0])
        holding = (idx >= kin.task_points[first]) & (idx <= kin.task_points[last])
    nominal = nominal_task_postures(spec, var)
    wanted = therapist_torques(body, params, kin.q, kin.qdot, nominal_path(spec, var), nominal, mass, holding)
    # The therapist acts only through the three cuffs: the ground truth is the part of the
    # policy's torque that cuff wrenches of a plausible size can apply (not, e.g., trunk
    # rotation against clavicle protraction, whose axes are 2.5 cm apart).
    tau = reachable_torques(np.asarray(body.jacobians(kin.q)), wanted)
    return Trial(
        pair=pair.index,
        persona=spec.persona,
        task=spec.name,
        variation=var,
        levels=spec.levels_dict(var),
        repetition=repetition,
        t=kin.t,
        q=kin.q,
        qdot=kin.qdot,
        tau=tau,
        task_points=kin.task_points,
        task_postures=kin.task_postures,
        nominal_postures=nominal,
        object_mass_kg=mass,
        policy=params,
        extras={"tau_policy": wanted},
    )


def patient_body(pair: PairSpec) -> BodyLike:
    """The patient's body model, scaled from the pair's anthropometrics."""
    from daq.body import UpperBodyModel

    return UpperBodyModel.from_anthropometrics(pair.height_m, pair.mass_kg)


def generate_task(pair: PairSpec, task: str, body: BodyLike | None = None) -> list[Trial]:
    """All 6 x 4 trials of a pair and task, in session order (variation major)."""
    spec = task_spec(task)
    if body is None:
        body = patient_body(pair)
    return [
        generate_trial(pair, spec.persona, v.index, r, body)
        for v in spec.variations
        for r in range(1, REPETITIONS + 1)
    ]


def with_policy(pair: PairSpec, persona: str, params: PolicyParams) -> PairSpec:
    """A copy of `pair` whose therapist uses `params` on `persona`'s task (for experiments)."""
    policies = dict(pair.policies)
    policies[persona] = params
    return replace(pair, policies=policies)
