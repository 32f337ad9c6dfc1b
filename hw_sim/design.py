"""The study design of the synthetic cohort (the paper's section 3): personas' tasks, variation factors and
levels, task-point postures and timing, the joint indices of q and the seeding of every random stream."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from daq.body import JOINT_NAMES  # the joint order of q everywhere
from hw_sim.errors import SimError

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
KEY_PAIR = 0
KEY_TRIAL = 1
TASK_CODES = {"P1": 1, "P2": 2, "P3": 3}


def rng_for(seed: int, *key: int) -> np.random.Generator:
    """The Generator of one part of the cohort: ``SeedSequence(seed, spawn_key=key)``."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=tuple(int(k) for k in key)))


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
HOME_ANATOMICAL = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.20, 0.15, 0.0, 1.45, 1.20])
HOME_POSTURE = anatomical(HOME_ANATOMICAL)


def _posture(**angles: float) -> np.ndarray:
    """A posture given in anatomical terms (others as at home), returned as q."""
    a = HOME_ANATOMICAL.copy()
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
        # The start/return mark on the table is placed in line with the cup: further forward for
        # the far cup, and turned with the rotation the variation asks for (TP0 and TP2 move too).
        home = _posture(
            shoulder_flexion=HOME_ANATOMICAL[5] + (0.12 if far else 0.0),
            shoulder_rotation=0.5 * rotation,
            elbow_flexion=HOME_ANATOMICAL[8] - (0.20 if far else 0.0),
        )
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
        spoon = _posture(shoulder_flexion=0.38, shoulder_abduction=0.10, elbow_flexion=1.20, forearm_pronation=grip)
        # The rice bowl sits between the spoon and the plate: it moves half as far as the plate (TP2, TP3).
        bowl = _posture(
            trunk_flexion=0.05 + 0.025 * reach,
            shoulder_flexion=0.58 + 0.12 * reach,
            shoulder_abduction=0.08,
            shoulder_rotation=0.10,
            elbow_flexion=1.00 - 0.15 * reach,
            forearm_pronation=grip - 0.50,
        )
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
        full = la == "full"
        # The jug stands next to the bowl (it moves with the bowl distance), and a full jug is lifted
        # and released closer to the body (TP1 and TP3 move with both factors, TP2 too).
        jug = _posture(
            shoulder_flexion=0.50 + 0.12 * reach - (0.08 if full else 0.0),
            shoulder_abduction=0.28,
            elbow_flexion=1.00 - 0.15 * reach + (0.15 if full else 0.0),
            forearm_pronation=0.10,
        )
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
MOVE_S = {"P1": (1.3, 1.3), "P2": (1.0, 1.1, 1.2, 1.1), "P3": (1.1, 1.3, 1.3, 1.1)}
DWELL_S = {"P1": (0.6,), "P2": (0.5, 0.9, 0.8), "P3": (0.6, 1.6, 0.4)}
PRE_ROLL_S = 0.5
POST_ROLL_S = 0.5
ANTIGRAVITY_JOINTS = (SHOULDER_FLEXION, SHOULDER_ABDUCTION, ELBOW_FLEXION)


def object_mass_kg(spec: TaskSpec, variation: Variation) -> float:
    """Mass carried in the hand between task points (the jug of P3; kg)."""
    if spec.persona == "P3":
        return {"half": 0.75, "full": 1.25}[variation.levels[0]]
    return 0.0


def carrying(spec: TaskSpec) -> tuple[int, int]:
    """Task points (first, last) between which the object is held."""
    return (1, 3) if spec.persona == "P3" else (0, -1)
