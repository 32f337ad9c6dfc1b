"""The cuffs: where each sensor frame sits on its segment (`SensorMount`, `default_mounts`), what a cuff weighs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from daq.body.anthropometry import (
    DE_LEVA_MALE,
    DE_LEVA_STATURE_MM,
    SHOULDER_OFFSET_FRACTION,
    STERNOCLAVICULAR_FRACTION,
)
from daq.body.checks import as_float_array, as_scalar
from daq.body.joints import GRAVITY, SEGMENT_NAMES
from daq.errors import BodyModelError
from daq.rotations import axis_rotation


@dataclass(frozen=True, eq=False)
class SensorMount:
    """Pose of a sensor frame on its segment.

    segment: one of SEGMENT_NAMES except "pelvis"; translation: (3,) m, sensor origin in the segment frame;
    rotation: (3, 3) segment←sensor (columns: the sensor's axes in segment coordinates).
    """

    segment: str
    translation: Any
    rotation: Any = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

    def __post_init__(self) -> None:
        if self.segment not in SEGMENT_NAMES[1:]:  # a cuff on the fixed pelvis would carry nothing
            raise BodyModelError(
                f"sensor mount segment: expected one of {', '.join(SEGMENT_NAMES[1:])}, got {self.segment!r}"
            )
        t = as_float_array(self.translation, "sensor mount translation")
        R = as_float_array(self.rotation, "sensor mount rotation")
        if t.shape != (3,):
            raise BodyModelError(f"sensor mount translation: expected shape (3,) m, got {t.shape}")
        if R.shape != (3, 3):
            raise BodyModelError(f"sensor mount rotation: expected shape (3, 3), got {R.shape}")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise BodyModelError("sensor mount rotation: expected a proper rotation matrix (RᵀR = I, det = +1)")
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "rotation", R)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SensorMount):
            return NotImplemented
        return (
            self.segment == other.segment
            and np.array_equal(self.translation, other.translation)
            and np.array_equal(self.rotation, other.rotation)
        )

    __hash__ = None  # type: ignore[assignment]  # mutable numpy fields


def default_mounts(height: float) -> dict[str, SensorMount]:
    """Default cuff poses for a subject of `height` m.

    On top of the shoulder (sensor z up), mid upper arm lateral and mid forearm dorsal (sensor z lateral).
    """
    # in the shoulder segment's frame, whose origin is the sternoclavicular joint
    clav = height * (np.asarray(SHOULDER_OFFSET_FRACTION) - np.asarray(STERNOCLAVICULAR_FRACTION))
    l_ua = height * DE_LEVA_MALE["upper_arm"][1] / DE_LEVA_STATURE_MM
    l_fa = height * DE_LEVA_MALE["forearm"][1] / DE_LEVA_STATURE_MM
    sensor_up = axis_rotation("X", -np.pi / 2)  # sensor z up (segment +Y), x anterior
    return {
        "clavicle": SensorMount("shoulder", 0.8 * clav + np.array([0.0, 0.03 * height, 0.0]), sensor_up),
        # sensor z lateral (segment +Z), x anterior, y up the arm
        "upper_arm": SensorMount("upper_arm", np.array([0.0, -0.5 * l_ua, 0.025 * height])),
        # in the N-pose the dorsum of the forearm faces laterally
        "forearm": SensorMount("forearm", np.array([0.0, -0.5 * l_fa, 0.02 * height])),
    }


def cuff_gravity_wrenches(
    r_world_sensor: np.ndarray, masses: np.ndarray, coms: np.ndarray, gravity: Any = GRAVITY
) -> np.ndarray:
    """The wrench each cuff's own weight puts on its sensor, in the sensor frame.

    r_world_sensor: (..., S, 3, 3); masses: (S,) kg; coms: (S, 3) m in the sensor frame.
    Returns (..., S, 6): F = m Rᵀ g, T = c × F.
    """
    r = np.asarray(r_world_sensor, dtype=np.float64)
    g_sensor = np.einsum("...ji,j->...i", r, np.asarray(gravity, dtype=np.float64))
    force = np.asarray(masses, dtype=np.float64)[:, None] * g_sensor
    torque = np.cross(np.asarray(coms, dtype=np.float64), force)
    return np.concatenate([force, torque], axis=-1)


def cuff_gravity_wrench(R_world_sensor: Any, mass: float, com: Any, gravity: Any = GRAVITY) -> np.ndarray:
    """One cuff's `cuff_gravity_wrenches`, with its inputs checked.

    R_world_sensor: (3, 3) or (N, 3, 3) world←sensor rotation; mass: kg; com: (3,) m, cuff centre
    of mass in the sensor frame; gravity: (3,) m/s² in the world frame.
    Returns (6,) or (N, 6) [F; T] with F = m Rᵀ g, T = c × F (N, N·m).
    """
    R = as_float_array(R_world_sensor, "R_world_sensor")
    if R.ndim not in (2, 3) or R.shape[-2:] != (3, 3):
        raise BodyModelError(f"R_world_sensor: expected shape (3, 3) or (N, 3, 3), got {R.shape}")
    c = as_float_array(com, "cuff com")
    g = as_float_array(gravity, "gravity")
    if c.shape != (3,) or g.shape != (3,):
        raise BodyModelError(f"cuff com and gravity: expected shape (3,), got {c.shape} and {g.shape}")
    m = as_scalar(mass, "cuff mass")
    return cuff_gravity_wrenches(R[..., None, :, :], np.array([m]), c[None], g)[..., 0, :]
