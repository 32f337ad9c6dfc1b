"""Cuff gravity identification: mass, centre of mass and F/T offsets from static poses, by linear least squares.

With g_s = Rᵀ g the gravity vector in the sensor frame at a static pose (R world←sensor from the cuff
tracker), the cuff's weight and the sensor's constant offsets give

    F = m g_s + f0,    T = c × (m g_s) + t0 = (m c) × g_s + t0 = −[g_s]ₓ p + t0,   p = m c,

linear in the unknowns x = (m, p (3), f0 (3), t0 (3)). Each pose adds six rows. The force rows see
(m, f0), the torque rows (p, t0): p is determined only if g_s varies over at least two independent
directions, m only if it varies at all, so a pose set is checked (rank and condition number of the
column-equilibrated design matrix) before it is trusted.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from calibration.errors import CalibrationError, CaptureRefused
from daq.calibration_file import Calibration
from daq.rotations import axis_rotation, quat_to_matrix, rotation_taking

GRAVITY_MPS2 = 9.81
GRAVITY = np.array([0.0, 0.0, -GRAVITY_MPS2])
N_UNKNOWNS = 10
MAX_CONDITION = 10.0
"""A pose set whose equilibrated design matrix is worse conditioned than this is refused. The default
sets are at 1.0-1.7; four poses tilted 30° from one another reach 8.4, 20° reach 13; two poses, or
poses about one axis only, are rank deficient."""
MIN_POSES = 4
DEFAULT_POSES = 10
_RANK_TOL = 1e-9


@dataclass(frozen=True)
class Pose:
    """A static orientation to hold: `up` (3,) is the world's up direction in sensor coordinates."""

    name: str
    up: tuple[float, float, float]

    @property
    def instruction(self) -> str:
        return f"hold the cuff still with its {self.name} pointing straight up"

    def gravity_sensor(self) -> np.ndarray:
        """(3,) m/s² gravity in the sensor frame at this pose."""
        u = np.asarray(self.up, dtype=np.float64)
        return -GRAVITY_MPS2 * u / np.linalg.norm(u)

    def rotation(self, heading_rad: float = 0.0) -> np.ndarray:
        """A world←sensor rotation (3, 3) of this pose (the sensor's `up` onto world z), turned by
        `heading_rad` about the vertical (which gravity cannot see)."""
        r = rotation_taking(np.asarray(self.up, dtype=np.float64), np.array([0.0, 0.0, 1.0]))
        return axis_rotation("Z", heading_rad) @ r


def _axis_name(v: Sequence[int]) -> str:
    parts = [f"{'+' if x > 0 else '-'}{axis}" for x, axis in zip(v, "xyz", strict=True) if x]
    if len(parts) == 1:
        return f"{parts[0]} axis"
    return "direction " + "".join(parts) + " (between those axes)"


def _pose(v: Sequence[int]) -> Pose:
    u = np.asarray(v, dtype=np.float64)
    u /= np.linalg.norm(u)
    return Pose(_axis_name(v), (float(u[0]), float(u[1]), float(u[2])))


AXIS_POSES: tuple[Pose, ...] = tuple(
    _pose(v) for v in ((0, 0, 1), (1, 0, 0), (0, 1, 0), (0, 0, -1), (-1, 0, 0), (0, -1, 0))
)
CORNER_POSES: tuple[Pose, ...] = tuple(
    _pose(v)
    for v in ((1, 1, 1), (-1, -1, 1), (1, -1, -1), (-1, 1, -1), (-1, 1, 1), (1, -1, 1), (1, 1, -1), (-1, -1, -1))
)
CANDIDATE_POSES: tuple[Pose, ...] = AXIS_POSES + CORNER_POSES
"""Every pose the procedure may ask for, in the order it asks: the six axes up, then the cube's corners."""


def default_poses(n: int = DEFAULT_POSES) -> tuple[Pose, ...]:
    """The first n (MIN_POSES-14) candidate poses; every such prefix is well conditioned."""
    if not MIN_POSES <= n <= len(CANDIDATE_POSES):
        raise CalibrationError(f"--poses: expected {MIN_POSES}-{len(CANDIDATE_POSES)} poses, got {n}")
    return CANDIDATE_POSES[:n]


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def design_matrix(gravity_sensor: np.ndarray) -> np.ndarray:
    """The linear system's matrix (6K, 10) for K poses: rows Fx..Fz, Tx..Tz of each pose in turn,
    columns (m, p = m·c (3), f0 (3), t0 (3)). gravity_sensor: (K, 3) m/s²."""
    g = np.asarray(gravity_sensor, dtype=np.float64).reshape(-1, 3)
    k = g.shape[0]
    a = np.zeros((6 * k, N_UNKNOWNS))
    for i in range(k):
        a[6 * i : 6 * i + 3, 0] = g[i]
        a[6 * i : 6 * i + 3, 4:7] = np.eye(3)
        a[6 * i + 3 : 6 * i + 6, 1:4] = -_skew(g[i])
        a[6 * i + 3 : 6 * i + 6, 7:10] = np.eye(3)
    return a


def _equilibrated(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0] = 1.0
    return a / scale, scale


def condition_number(gravity_sensor: np.ndarray) -> float:
    """Condition number of the column-equilibrated design matrix (inf when rank deficient)."""
    a, _ = _equilibrated(design_matrix(gravity_sensor))
    if a.shape[0] < N_UNKNOWNS:
        return float("inf")
    s = np.linalg.svd(a, compute_uv=False)
    if s[-1] <= _RANK_TOL * s[0]:
        return float("inf")
    return float(s[0] / s[-1])


def suggest_poses(gravity_sensor: np.ndarray, max_condition: float = MAX_CONDITION, limit: int = 3) -> list[Pose]:
    """Poses to add (greedily, best first) until the set's condition number is at most `max_condition`."""
    g = np.asarray(gravity_sensor, dtype=np.float64).reshape(-1, 3)
    chosen: list[Pose] = []
    while len(chosen) < limit and condition_number(g) > max_condition:
        best = min(CANDIDATE_POSES, key=lambda p: condition_number(np.vstack([g, p.gravity_sensor()])))
        chosen.append(best)
        g = np.vstack([g, best.gravity_sensor()])
    return chosen


def check_pose_set(gravity_sensor: np.ndarray, max_condition: float = MAX_CONDITION, sensor: str = "cuff") -> float:
    """The set's condition number; CaptureRefused (saying which poses to add) if it does not excite
    every parameter well enough."""
    g = np.asarray(gravity_sensor, dtype=np.float64).reshape(-1, 3)
    cond = condition_number(g)
    if cond <= max_condition:
        return cond
    adds = suggest_poses(g, max_condition)
    what = "rank deficient" if not np.isfinite(cond) else f"condition number {cond:.1f} > {max_condition:g}"
    hint = "; ".join(f"add a pose with the sensor's {p.name} vertical (pointing up)" for p in adds)
    raise CaptureRefused(
        f"gravity identification {sensor}: the {g.shape[0]} poses do not excite mass, centre of mass and "
        f"offsets ({what}): {hint or 'add poses with other axes vertical'}"
    )


@dataclass(frozen=True)
class CuffFit:
    """One cuff's identified weight model and how well it fits.

    mass_kg; com_m (3,) m and offset (6,) N, N·m in the sensor frame; RMS residuals of the force and
    torque rows; the condition number of the (equilibrated) system; the number of poses.
    """

    sensor: str
    mass_kg: float
    com_m: np.ndarray
    offset: np.ndarray
    residual_force_n: float
    residual_torque_nm: float
    condition_number: float
    n_poses: int

    def summary(self) -> str:
        c = self.com_m * 1000.0
        return (
            f"{self.sensor}: mass {self.mass_kg:.4f} kg, centre of mass [{c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}] mm, "
            f"residual {self.residual_force_n:.3f} N / {self.residual_torque_nm:.4f} N·m, "
            f"condition {self.condition_number:.1f}, {self.n_poses} poses"
        )

    def apply_to(self, cal: Calibration) -> Calibration:
        return cal.with_gravity(
            self.sensor,
            self.mass_kg,
            self.com_m,
            self.offset,
            method=(
                f"static poses, linear least squares, {self.n_poses} poses; residual "
                f"{self.residual_force_n:.3g} N / {self.residual_torque_nm:.3g} N·m"
            ),
            residual=self.residual_force_n,
            condition_number=max(1.0, self.condition_number),
        )


def identify_cuff(
    gravity_sensor: np.ndarray,
    wrenches: np.ndarray,
    sensor: str = "cuff",
    max_condition: float = MAX_CONDITION,
) -> CuffFit:
    """Least-squares mass, centre of mass and offsets of one cuff.

    gravity_sensor: (K, 3) m/s², gravity in the sensor frame at each pose (from the tracker, not the
    prompt); wrenches: (K, 6) N, N·m, the mean reading at each pose.
    """
    g = np.asarray(gravity_sensor, dtype=np.float64)
    w = np.asarray(wrenches, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != 3 or w.shape != (g.shape[0], 6):
        raise CalibrationError(
            f"gravity identification {sensor}: expected (K, 3) gravity and (K, 6) wrenches, got {g.shape} and {w.shape}"
        )
    if not (np.all(np.isfinite(g)) and np.all(np.isfinite(w))):
        raise CalibrationError(f"gravity identification {sensor}: non-finite gravity or wrench values")
    cond = check_pose_set(g, max_condition, sensor)
    a_s, scale = _equilibrated(design_matrix(g))
    b = w.reshape(-1)
    x = np.linalg.lstsq(a_s, b, rcond=None)[0] / scale
    residual = (b - design_matrix(g) @ x).reshape(-1, 6)
    mass = float(x[0])
    if not mass > 1e-3:
        raise CaptureRefused(
            f"gravity identification {sensor}: mass comes out as {mass:.4f} kg; is the cuff mounted on the "
            "sensor and the tracker strapped to that cuff?"
        )
    return CuffFit(
        sensor=sensor,
        mass_kg=mass,
        com_m=x[1:4] / mass,
        offset=x[4:10].copy(),
        residual_force_n=float(np.sqrt(np.mean(residual[:, :3] ** 2))),
        residual_torque_nm=float(np.sqrt(np.mean(residual[:, 3:] ** 2))),
        condition_number=cond,
        n_poses=g.shape[0],
    )


@dataclass(frozen=True)
class PoseMeasurement:
    """One held pose, all cuffs: mean wrench (S, 6) and mean gravity in each sensor frame (S, 3)."""

    wrenches: np.ndarray
    gravity_sensor: np.ndarray


def measure_pose(wrenches: np.ndarray, quats: np.ndarray) -> PoseMeasurement:
    """Reduce a still window to its means. wrenches: (N, S, 6); quats: (N, S, 4) w-x-y-z world←sensor."""
    r = quat_to_matrix(np.asarray(quats, dtype=np.float64))  # (N, S, 3, 3)
    g = np.einsum("nsji,j->nsi", r, GRAVITY)
    return PoseMeasurement(np.asarray(wrenches, dtype=np.float64).mean(axis=0), g.mean(axis=0))


def identify_cuffs(
    measurements: Sequence[PoseMeasurement], sensors: Sequence[str], max_condition: float = MAX_CONDITION
) -> dict[str, CuffFit]:
    """Identify every cuff from the same held poses (each cuff has its own tracker, so its own g_s)."""
    if not measurements:
        raise CaptureRefused("gravity identification: no poses measured")
    w = np.stack([m.wrenches for m in measurements])  # (K, S, 6)
    g = np.stack([m.gravity_sensor for m in measurements])  # (K, S, 3)
    return {name: identify_cuff(g[:, i], w[:, i], name, max_condition) for i, name in enumerate(sensors)}
