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

from dataclasses import replace

import numpy as np

# The scenario's public API is re-exported here (`from hw_sim import scenario as sc`), each name from the
# module that holds its job: design (tasks, variations, postures), personas (impairments, policies, pairs),
# kinematics (the patient's motion), therapist (the ground-truth torques); this module builds trials.
from hw_sim.design import (
    ANATOMICAL_SIGN,
    CLAVICLE_ELEVATION,
    CLAVICLE_PROTRACTION,
    DT_S,
    ELBOW_FLEXION,
    FOREARM_PRONATION,
    HOME_POSTURE,
    KEY_TRIAL,
    N_JOINTS,
    RATE_HZ,
    REPETITIONS,
    SHOULDER_ABDUCTION,
    SHOULDER_FLEXION,
    SHOULDER_ROTATION,
    TASK_CODES,
    TASKS,
    TRUNK_FLEXION,
    TRUNK_LATERAL,
    TRUNK_ROTATION,
    Factor,
    TaskSpec,
    Variation,
    anatomical,
    carrying,
    nominal_task_postures,
    object_mass_kg,
    rng_for,
    task_spec,
)
from hw_sim.errors import SimError
from hw_sim.kinematics import Kinematics, Trial, minimum_jerk, nominal_path, patient_kinematics
from hw_sim.patient import PASSES, SLOW_STEP, ArmAdmittance, projection_matrices, simulate, upsample
from hw_sim.personas import Impairment, PairSpec, PolicyParams, make_cohort, make_pair
from hw_sim.therapist import BodyLike, arm_gravity_torques, policy_terms, therapist_torques


def trial_rng(pair: PairSpec, persona: str, variation: int, repetition: int) -> np.random.Generator:
    return rng_for(pair.seed, KEY_TRIAL, pair.index, TASK_CODES[persona], variation, repetition)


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
    path = nominal_path(spec, var)
    adm = pair.admittances.get(spec.persona) if impaired and pair.admittances else None
    usual = pair.policies[spec.persona]
    q, qdot, tau, wanted = closed_loop(body, params, usual, adm, kin, path, nominal, mass, holding)
    return Trial(
        pair=pair.index,
        persona=spec.persona,
        task=spec.name,
        variation=var,
        levels=spec.levels_dict(var),
        repetition=repetition,
        t=kin.t,
        q=q,
        qdot=qdot,
        tau=tau,
        task_points=kin.task_points,
        task_postures=q[kin.task_points],
        nominal_postures=nominal,
        object_mass_kg=mass,
        policy=params,
        extras={"tau_policy": wanted, "q_intended": kin.q},
    )


def applied_torques(
    body: BodyLike,
    params: PolicyParams,
    q: np.ndarray,
    qdot: np.ndarray,
    path: np.ndarray,
    nominal: np.ndarray,
    mass: float,
    holding: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """(applied τ, the policy's τ, its terms, the projections (N, 10, 10)) at the arm's state q, q̇ (N, 10).

    The therapist acts only through the three cuffs: the applied torque is the part of the
    policy's torque that cuff wrenches of a plausible size can apply (not, e.g., trunk rotation
    against clavicle protraction, whose axes are 2.5 cm apart; hw_sim.wrenches.reachable_torques).
    """
    terms = policy_terms(body, params, q, qdot, path, nominal, mass, holding)
    wanted: np.ndarray = sum(terms.values())  # type: ignore[assignment]
    proj = projection_matrices(np.asarray(body.jacobians(q)))
    return np.einsum("nij,nj->ni", proj, wanted), wanted, terms, proj


def closed_loop(
    body: BodyLike,
    params: PolicyParams,
    usual: PolicyParams,
    adm: ArmAdmittance | None,
    kin: Kinematics,
    path: np.ndarray,
    nominal: np.ndarray,
    mass: float,
    holding: np.ndarray | None,
    passes: int = PASSES,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The arm's (q, q̇) under the therapist's applied τ, and (τ, the policy's τ) there (hw_sim.patient).

    params: this trial's (jittered) policy; usual: the pair's, whose support the patient expects.
    adm None: open loop (q is the intended motion). Each pass steps the whole trial with the
    support terms of the previous pass; τ is then evaluated at the arm's final state.
    """
    q, qdot = kin.q, kin.qdot
    if adm is None:
        tau, wanted, _, _ = applied_torques(body, params, q, qdot, path, nominal, mass, holding)
        return q, qdot, tau, wanted
    ratio = usual.support_fraction / params.support_fraction if params.support_fraction > 0 else 0.0
    n = q.shape[0]
    for _ in range(passes):
        # the slowly varying terms on every SLOW_STEP-th sample of the current estimate, interpolated
        qd, qdotd = q[::SLOW_STEP], qdot[::SLOW_STEP]
        holding_d = None if holding is None else holding[::SLOW_STEP]
        _, wanted_d, terms, proj = applied_torques(body, params, qd, qdotd, path, nominal, mass, holding_d)
        fast = terms["guidance"] + terms["damping"] + terms["push"]
        slow = (1.0 - ratio) * terms["support"] + terms.get("object", 0.0)
        slow = np.einsum("nij,nj->ni", proj, slow) + np.einsum("nij,nj->ni", proj, fast) - fast
        q = simulate(
            adm,
            kin.q,
            kin.qdot,
            upsample(slow, n, SLOW_STEP),
            params.stiffness_nm_per_rad,
            params.damping_nms_per_rad,
            path,
            nominal[1:-1],
            params.push_gain_nm_per_rad,
            params.push_width_rad,
            DT_S,
        )
        qdot = np.gradient(q, DT_S, axis=0, edge_order=2)
    tau, wanted, _, _ = applied_torques(body, params, q, qdot, path, nominal, mass, holding)
    return q, qdot, tau, wanted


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
        generate_trial(pair, spec.persona, v.index, r, body) for v in spec.variations for r in range(1, REPETITIONS + 1)
    ]


def with_policy(pair: PairSpec, persona: str, params: PolicyParams) -> PairSpec:
    """A copy of `pair` whose therapist uses `params` on `persona`'s task (for experiments)."""
    policies = dict(pair.policies)
    policies[persona] = params
    return replace(pair, policies=policies)


__all__ = [
    "ANATOMICAL_SIGN",
    "CLAVICLE_ELEVATION",
    "CLAVICLE_PROTRACTION",
    "DT_S",
    "ELBOW_FLEXION",
    "FOREARM_PRONATION",
    "HOME_POSTURE",
    "N_JOINTS",
    "RATE_HZ",
    "REPETITIONS",
    "SHOULDER_ABDUCTION",
    "SHOULDER_FLEXION",
    "SHOULDER_ROTATION",
    "TASKS",
    "TASK_CODES",
    "TRUNK_FLEXION",
    "TRUNK_LATERAL",
    "TRUNK_ROTATION",
    "ArmAdmittance",
    "BodyLike",
    "Factor",
    "Impairment",
    "Kinematics",
    "PairSpec",
    "PolicyParams",
    "TaskSpec",
    "Trial",
    "Variation",
    "anatomical",
    "applied_torques",
    "closed_loop",
    "arm_gravity_torques",
    "generate_task",
    "generate_trial",
    "make_cohort",
    "make_pair",
    "minimum_jerk",
    "nominal_path",
    "nominal_task_postures",
    "patient_body",
    "patient_kinematics",
    "policy_terms",
    "rng_for",
    "task_spec",
    "therapist_torques",
    "trial_rng",
]
