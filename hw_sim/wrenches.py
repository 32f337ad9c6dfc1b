"""From the therapist's joint torques to what the three RFT80 cuffs measure (counts, overload bits).

measured_i = w_i (the interaction, a weighted minimum-norm split of tau over the
cuffs) + the cuff's own weight + a per-variation bias that drifts slowly +
sensor noise, then quantised to RFT80 counts and saturated. Every parameter
(cuff masses and centres of mass, biases, noise) is explicit so the
calibration tests can check it is recovered.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hw_sim.errors import SimError

N_JOINTS = 10
N_SENSORS = 3
SENSOR_NAMES = ("clavicle", "upper_arm", "forearm")
GRAVITY = (0.0, 0.0, -9.81)


@dataclass(frozen=True)
class CuffParameters:
    """A cuff (printed brace + sensor top plate): mass (kg) and centre of mass (3,) m in its sensor frame."""

    mass_kg: float
    com_m: tuple[float, float, float]


DEFAULT_CUFFS: tuple[CuffParameters, ...] = (
    CuffParameters(0.22, (0.004, -0.003, -0.018)),
    CuffParameters(0.34, (-0.006, 0.002, -0.025)),
    CuffParameters(0.29, (0.003, 0.005, -0.022)),
)


@dataclass(frozen=True)
class SensorSpec:
    """RFT80-6A01 output: dividers (counts per N, per N·m), rated loads, overload threshold."""

    force_divider: float = 50.0
    torque_divider: float = 1000.0
    rated_force_n: float = 400.0
    rated_torque_nm: float = 20.0
    overload_ratio: float = 1.2  # OVL bit and saturation above 120 % of rated

    @property
    def dividers(self) -> np.ndarray:
        """(6,) counts per unit, force axes then torque axes."""
        return np.array([self.force_divider] * 3 + [self.torque_divider] * 3)

    @property
    def limits(self) -> np.ndarray:
        """(6,) the saturation level of each axis (N, N·m)."""
        return self.overload_ratio * np.array([self.rated_force_n] * 3 + [self.rated_torque_nm] * 3)


@dataclass(frozen=True)
class WrenchModel:
    """Everything between the interaction and the sensor's counts.

    noise_*: white Gaussian sensor noise SD per axis; bias_*: SD of each
    variation's bias offset (soft-tissue preload); drift_*: SD of its slow
    linear drift rate, per second; torque_length_m: the split's weighting
    (a torque T costs as much as a force T / L, so forces dominate).
    """

    cuffs: tuple[CuffParameters, ...] = DEFAULT_CUFFS
    sensor: SensorSpec = field(default_factory=SensorSpec)
    noise_force_n: float = 0.1  # the RFT80-6A01's resolution (docs/protocols/rft80-can.md)
    noise_torque_nm: float = 0.005
    bias_force_n: float = 2.0
    bias_torque_nm: float = 0.05
    drift_force_n_per_s: float = 0.004  # assumed (no data-sheet figure): 0.24 N per minute, SD per axis
    drift_torque_nm_per_s: float = 0.0001
    torque_length_m: float = 0.05

    def __post_init__(self) -> None:
        if len(self.cuffs) != N_SENSORS:
            raise SimError(f"cuffs: expected {N_SENSORS} cuff parameter sets, got {len(self.cuffs)}")
        if self.torque_length_m <= 0:
            raise SimError(f"torque_length_m: expected a positive length, got {self.torque_length_m}")

    @property
    def noise_sd(self) -> np.ndarray:
        """(6,) per-axis noise SD (N, N·m)."""
        return np.array([self.noise_force_n] * 3 + [self.noise_torque_nm] * 3)

    def as_dict(self) -> dict[str, object]:
        return {
            "cuffs": [{"mass_kg": c.mass_kg, "com_m": list(c.com_m)} for c in self.cuffs],
            "noise_force_n": self.noise_force_n,
            "noise_torque_nm": self.noise_torque_nm,
            "bias_force_n": self.bias_force_n,
            "bias_torque_nm": self.bias_torque_nm,
            "drift_force_n_per_s": self.drift_force_n_per_s,
            "drift_torque_nm_per_s": self.drift_torque_nm_per_s,
            "torque_length_m": self.torque_length_m,
        }


def split_torques(
    jacobians: np.ndarray, tau: np.ndarray, torque_length_m: float = 0.05, rcond: float = 1e-9
) -> np.ndarray:
    """The weighted minimum-norm cuff wrenches w with sum_i J_i^T w_i = tau (least squares if tau
    is not reachable).

    jacobians: (N, 3, 6, 10) LOCAL frame Jacobians of the sensor frames (rows linear
    then angular); tau: (N, 10). Minimises sum |F_i|^2 + |T_i|^2 / L^2 (L =
    torque_length_m) among the solutions: w = S pinv(J^T S) tau, S = diag(1, L).
    A pseudo-inverse, not (J^T W^-1 J)^-1, so a rank-deficient Jacobian (a
    posture at a singularity) still gives the least-squares wrenches.
    Returns (N, 3, 6) [F; T] per sensor frame.
    """
    jac = np.asarray(jacobians, dtype=np.float64)
    tau = np.asarray(tau, dtype=np.float64)
    if jac.ndim == 3:
        jac = jac[None]
    if tau.ndim == 1:
        tau = tau[None]
    n = tau.shape[0]
    if jac.shape != (n, N_SENSORS, 6, N_JOINTS) or tau.shape != (n, N_JOINTS):
        raise SimError(
            f"split_torques: expected jacobians (N, 3, 6, 10) and tau (N, 10), got {jac.shape} and {tau.shape}"
        )
    scale = np.tile(np.array([1.0] * 3 + [torque_length_m] * 3), N_SENSORS)  # W^-1/2 diagonal
    a = np.swapaxes(jac.reshape(n, N_SENSORS * 6, N_JOINTS), 1, 2) * scale  # J^T S: (N, 10, 18)
    if n == 0:
        return np.zeros((0, N_SENSORS, 6))
    gram = a @ np.swapaxes(a, 1, 2)  # (N, 10, 10)
    null = _common_null_space(a, gram, rcond)
    if null is None:  # no null space shared by all samples: per-sample pseudo-inverse (slow)
        w = np.einsum("nrj,nj->nr", np.linalg.pinv(a, rcond=rcond), tau)
    else:
        # pinv(A) tau = A^T G^+ tau, and on the complement of a fixed null space U,
        # G^+ = (G + U U^T)^-1 restricted to it: one batched solve instead of N SVDs.
        proj = null @ null.T
        lam = np.linalg.solve(gram + proj, (tau - tau @ proj)[..., None])[..., 0]
        w = np.einsum("nir,ni->nr", a, lam)
    return (w * scale).reshape(n, N_SENSORS, 6)


def _common_null_space(a: np.ndarray, gram: np.ndarray, rcond: float) -> np.ndarray | None:
    """The left null space (10, k) of A that every sample shares, from the first sample; None if they differ."""
    values, vectors = np.linalg.eigh(gram[0])
    tol = (rcond * np.sqrt(values[-1])) ** 2 * 1e6
    null = vectors[:, values <= max(tol, 0.0)]
    if null.shape[1] == 0:
        return np.zeros((N_JOINTS, 0))
    residual = np.linalg.norm(np.einsum("nir,ik->nrk", a, null), axis=1)  # |A^T u| per sample
    size = np.linalg.norm(a, axis=(1, 2))
    if np.all(residual <= 1e-9 * size[:, None]):
        return null
    return None


def reachable_torques(
    jacobians: np.ndarray, tau: np.ndarray, torque_length_m: float = 0.05, rcond: float = 0.02
) -> np.ndarray:
    """The part of tau (N, 10) that hands on the three cuffs can apply with wrenches of a plausible size.

    tau is projected, per sample, onto the joint-torque directions whose gain
    through the weighted cuff Jacobian (J^T S, as in `split_torques`) is at
    least `rcond` times the largest. The directions left out need cuff wrenches
    hundreds of times larger per N·m than the others — e.g. trunk rotation
    against clavicle protraction, whose axes are only a few cm apart — which
    no therapist applies. jacobians: (N, 3, 6, 10).
    """
    jac = np.asarray(jacobians, dtype=np.float64)
    tau = np.asarray(tau, dtype=np.float64)
    n = tau.shape[0]
    scale = np.tile(np.array([1.0] * 3 + [torque_length_m] * 3), N_SENSORS)
    a = np.swapaxes(jac.reshape(n, N_SENSORS * 6, N_JOINTS), 1, 2) * scale  # (N, 10, 18)
    if n == 0:
        return np.zeros((0, N_JOINTS))
    # The left singular vectors of A are the eigenvectors of A A^T (its eigenvalues the squared singular
    # values): a batched 10 x 10 eigh is ~3x faster than the SVD of (N, 10, 18).
    values, vectors = np.linalg.eigh(a @ np.swapaxes(a, 1, 2))  # ascending
    keep = values >= rcond**2 * values[:, -1:]
    coeff = np.einsum("nji,nj->ni", vectors, tau) * keep
    return np.einsum("nji,ni->nj", vectors, coeff)


def cuff_gravity(
    rotations: np.ndarray,
    cuffs: tuple[CuffParameters, ...] = DEFAULT_CUFFS,
    gravity: tuple[float, float, float] = GRAVITY,
) -> np.ndarray:
    """Each cuff's weight as its sensor feels it: rotations (N, 3, 3, 3) world<-sensor -> (N, 3, 6)."""
    from daq.body import cuff_gravity_wrench

    rot = np.asarray(rotations, dtype=np.float64)
    out = np.empty(rot.shape[:2] + (6,))
    for i, cuff in enumerate(cuffs):
        out[:, i] = np.asarray(cuff_gravity_wrench(rot[:, i], cuff.mass_kg, np.asarray(cuff.com_m), gravity)).reshape(
            -1, 6
        )
    return out


@dataclass(frozen=True)
class VariationBias:
    """One variation's bias: offset (3, 6) at its start time plus drift (3, 6) per second."""

    start_s: float
    offset: np.ndarray
    drift_per_s: np.ndarray

    def at(self, t_s: np.ndarray) -> np.ndarray:
        """The bias at times t_s (N,) -> (N, 3, 6)."""
        dt = np.asarray(t_s, dtype=np.float64) - self.start_s
        return self.offset[None] + dt[:, None, None] * self.drift_per_s[None]


def draw_bias(model: WrenchModel, rng: np.random.Generator, start_s: float) -> VariationBias:
    """A new variation's bias (the cuffs were re-seated or the tissue settled)."""
    sd = np.array([model.bias_force_n] * 3 + [model.bias_torque_nm] * 3)
    drift = np.array([model.drift_force_n_per_s] * 3 + [model.drift_torque_nm_per_s] * 3)
    return VariationBias(
        float(start_s), rng.normal(0.0, 1.0, (N_SENSORS, 6)) * sd, rng.normal(0.0, 1.0, (N_SENSORS, 6)) * drift
    )


@dataclass(frozen=True)
class SensorReadings:
    """What the cuffs read over N samples, with its parts kept for the checks.

    interaction, gravity, bias, noise: (N, 3, 6) N / N·m; measured = their sum;
    wrench: (N, 3, 6) the decoded value of raw (counts / divider), saturated;
    raw: (N, 3, 6) int16 counts; overload: (N, 3) OVL bits (bit5 Fx ... bit0 Tz).
    """

    interaction: np.ndarray
    gravity: np.ndarray
    bias: np.ndarray
    noise: np.ndarray
    raw: np.ndarray
    wrench: np.ndarray
    overload: np.ndarray

    @property
    def measured(self) -> np.ndarray:
        return self.interaction + self.gravity + self.bias + self.noise


def quantise(wrench: np.ndarray, sensor: SensorSpec = SensorSpec()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RFT80 output of true wrenches (..., 6): (raw int16 counts, decoded wrench, OVL bits (...)).

    Axes beyond overload_ratio x rated saturate there and set their OVL bit.
    """
    w = np.asarray(wrench, dtype=np.float64)
    limits = sensor.limits
    over = np.abs(w) > limits
    bits = (over * (1 << np.arange(5, -1, -1))).sum(-1).astype(np.int64)
    div = sensor.dividers
    raw = np.rint(np.clip(w, -limits, limits) * div)
    raw = np.clip(raw, -32768, 32767).astype(np.int16)
    return raw, raw.astype(np.float64) / div, bits


def sensor_readings(
    body: object,
    q: np.ndarray,
    tau: np.ndarray,
    t_s: np.ndarray,
    bias: VariationBias | np.ndarray | None,
    rng: np.random.Generator | None,
    model: WrenchModel = WrenchModel(),
) -> SensorReadings:
    """The three cuffs' readings while the therapist applies tau on the patient at q.

    body: daq.body.UpperBodyModel; q, tau: (N, 10); t_s: (N,) s (for the bias drift);
    bias: a VariationBias, a fixed (3, 6) array, or None (no bias); rng: the noise
    Generator, or None (no noise).
    """
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    tau = np.atleast_2d(np.asarray(tau, dtype=np.float64))
    n = q.shape[0]
    jac = np.asarray(body.jacobians(q)).reshape(n, N_SENSORS, 6, N_JOINTS)  # type: ignore[attr-defined]
    rot = np.asarray(body.sensor_poses(q)[0]).reshape(n, N_SENSORS, 3, 3)  # type: ignore[attr-defined]
    interaction = split_torques(jac, tau, model.torque_length_m)
    gravity = cuff_gravity(rot, model.cuffs)
    if bias is None:
        b = np.zeros_like(interaction)
    elif isinstance(bias, VariationBias):
        b = bias.at(t_s)
    else:
        b = np.broadcast_to(np.asarray(bias, dtype=np.float64), interaction.shape).copy()
    noise = np.zeros_like(interaction) if rng is None else rng.normal(0.0, 1.0, interaction.shape) * model.noise_sd
    raw, decoded, bits = quantise(interaction + gravity + b + noise, model.sensor)
    return SensorReadings(interaction, gravity, b, noise, raw, decoded, bits)


def torque_noise_sd(body: object, q: np.ndarray, model: WrenchModel = WrenchModel()) -> np.ndarray:
    """SD (N, 10) of tau recomputed from the decoded wrenches: noise plus uniform quantisation.

    Per axis variance sd^2 + (1/divider)^2 / 12, propagated through J^T.
    """
    q = np.atleast_2d(q)
    n = q.shape[0]
    jac = np.asarray(body.jacobians(q)).reshape(n, N_SENSORS, 6, N_JOINTS)  # type: ignore[attr-defined]
    var = model.noise_sd**2 + (1.0 / model.sensor.dividers) ** 2 / 12.0
    return np.sqrt(np.einsum("nsri,r->ni", jac**2, var))
