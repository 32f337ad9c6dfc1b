"""`UpperBodyModel`: the scaled 10-DOF chain as a Pinocchio model, and τ = Σᵢ Jᵢᵀ wᵢ from the cuff wrenches.

Single samples (the on-line path) go through Pinocchio, batches through `BatchKinematics`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from daq.body.anthropometry import Segment, scaled_geometry
from daq.body.checks import as_float_array, as_q, as_scalar
from daq.body.cuffs import SensorMount, default_mounts
from daq.body.joints import (
    GRAVITY,
    JOINT_AXES,
    JOINT_NAMES,
    LIMITS_DEG,
    PELVIS_ROTATION,
    SEGMENT_JOINT,
    SEGMENT_NAMES,
    SENSOR_FRAMES,
)
from daq.body.kinematics import BatchKinematics
from daq.errors import BodyModelError
from daq.samples import N_JOINTS


class UpperBodyModel:
    """The scaled 10-DOF pelvis-to-right-wrist chain (Pinocchio model plus vectorised numpy kinematics).

    Not thread-safe: the single-sample methods reuse one pinocchio.Data.
    """

    sensor_frames: tuple[str, ...] = SENSOR_FRAMES
    joint_names: tuple[str, ...] = JOINT_NAMES

    def __init__(self, height: float, mass: float, mounts: Mapping[str, SensorMount] | None = None) -> None:
        import pinocchio as pin

        height = as_scalar(height, "height")
        mass = as_scalar(mass, "mass")
        if not (math.isfinite(height) and 0.5 <= height <= 2.5):
            raise BodyModelError(f"height: expected metres in [0.5, 2.5], got {height:g}")
        if not (math.isfinite(mass) and 10.0 <= mass <= 300.0):
            raise BodyModelError(f"mass: expected kilograms in [10, 300], got {mass:g}")
        self.height = height
        self.mass = mass
        chosen = default_mounts(height)
        for name, mount in (mounts or {}).items():
            if name not in SENSOR_FRAMES:
                raise BodyModelError(f"sensor mount: expected one of {', '.join(SENSOR_FRAMES)}, got {name!r}")
            if not isinstance(mount, SensorMount):
                raise BodyModelError(f"sensor mount {name}: expected a SensorMount, got {type(mount).__name__}")
            chosen[name] = mount
        self.mounts: dict[str, SensorMount] = chosen
        self.lower_limits = np.radians([lo for lo, _ in LIMITS_DEG])
        self.upper_limits = np.radians([hi for _, hi in LIMITS_DEG])

        # --- geometry and inertia (segment frames = joint frames of the carrying joint)
        self.geometry = scaled_geometry(height, mass)
        self.segments: dict[str, Segment] = self.geometry.segments
        joint_translations = self.geometry.joint_translations
        segment_offsets = self.geometry.segment_offsets

        # --- Pinocchio model
        model = pin.Model()
        model.name = "rhhi_upper_body"
        parent = 0
        for j, (name, axis) in enumerate(zip(JOINT_NAMES, JOINT_AXES, strict=True)):
            rotation = PELVIS_ROTATION if j == 0 else np.eye(3)
            placement = pin.SE3(rotation, joint_translations[j])
            joint_model = {"X": pin.JointModelRX, "Y": pin.JointModelRY, "Z": pin.JointModelRZ}[axis]()
            parent = model.addJoint(parent, joint_model, placement, name)
        model.lowerPositionLimit = self.lower_limits.copy()
        model.upperPositionLimit = self.upper_limits.copy()
        model.gravity = pin.Motion(GRAVITY.copy(), np.zeros(3))

        previous = 0
        for name in SEGMENT_NAMES:
            j = SEGMENT_JOINT[name]
            jid = j + 1
            seg = self.segments[name]
            offset = segment_offsets[name]
            if name == "pelvis":
                frame_placement = pin.SE3(PELVIS_ROTATION, np.zeros(3))
            else:
                frame_placement = pin.SE3(np.eye(3), offset)
            if seg.mass > 0.0:
                model.appendBodyToJoint(jid, pin.Inertia(seg.mass, offset + seg.com, seg.inertia), pin.SE3.Identity())
            previous = model.addBodyFrame(f"{name}_link", jid, frame_placement, previous)
        self._sensor_frame_ids: list[int] = []
        for name in SENSOR_FRAMES:
            mount = self.mounts[name]
            jid = SEGMENT_JOINT[mount.segment] + 1
            segment_frame = model.getFrameId(f"{mount.segment}_link")
            placement = model.frames[segment_frame].placement * pin.SE3(mount.rotation, mount.translation)
            frame = pin.Frame(name, jid, segment_frame, placement, pin.FrameType.OP_FRAME)
            self._sensor_frame_ids.append(model.addFrame(frame, False))
        self.model = model
        self._data = model.createData()
        self._pin = pin
        self._batch = BatchKinematics(self.geometry, self.mounts)

    @classmethod
    def from_anthropometrics(
        cls, height: float, mass: float, mounts: Mapping[str, SensorMount] | None = None
    ) -> UpperBodyModel:
        """Scale the model from stature (m) and body mass (kg).

        mounts: {sensor frame: SensorMount} overriding `default_mounts(height)`.
        """
        return cls(height, mass, mounts)

    def with_mounts(self, mounts: Mapping[str, SensorMount]) -> UpperBodyModel:
        """The same subject with other sensor mounts (e.g. from a calibration file)."""
        return UpperBodyModel(self.height, self.mass, {**self.mounts, **mounts})

    # ----- torques
    def joint_torques(self, q: Any, wrenches: Any) -> np.ndarray:
        """τ = Σᵢ Jᵢᵀ wᵢ: q (10,) or (N, 10) rad, wrenches (3, 6) or (N, 3, 6) [F; T] in each sensor frame
        (N, N·m, applied to the patient, order SENSOR_FRAMES) -> τ (10,) or (N, 10) N·m."""
        if (
            type(q) is np.ndarray
            and type(wrenches) is np.ndarray
            and q.shape == (N_JOINTS,)
            and wrenches.shape == (3, 6)
            and q.dtype == np.float64
            and wrenches.dtype == np.float64
        ):
            # the on-line path (one sample per 100 Hz tick): a NaN or inf anywhere in the input
            # shows in τ, so one check of the result replaces two of the inputs
            tau = self._single_joint_torques(q, wrenches)
            if math.isfinite(tau.sum()):
                return tau
        q = as_q(q)
        w = as_float_array(wrenches, "wrenches")
        if w.shape != q.shape[:-1] + (3, 6):
            raise BodyModelError(
                f"wrenches: expected shape {q.shape[:-1] + (3, 6)} for q of shape {q.shape}, got {w.shape}"
            )
        if q.ndim == 1:
            return self._single_joint_torques(q, w)
        out = np.empty(q.shape)
        chunk = 1024  # keeps the working set in L1/L2 (measured: larger chunks are slower)
        for start in range(0, q.shape[0], chunk):
            stop = start + chunk
            out[start:stop] = self._batch.joint_torques(q[start:stop], w[start:stop])
        return out

    def _single_joint_torques(self, q: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Pinocchio: one pass of joint Jacobians, then the three LOCAL frame Jacobians (measured
        faster than the numpy recursion for one sample, whose cost is per-call overhead)."""
        pin = self._pin
        model, data = self.model, self._data
        f0, f1, f2 = self._sensor_frame_ids
        pin.computeJointJacobians(model, data, q)
        with np.errstate(invalid="ignore"):  # inf × 0 in a rejected input is reported by the caller
            tau = w[0] @ pin.getFrameJacobian(model, data, f0, pin.LOCAL)
            tau += w[1] @ pin.getFrameJacobian(model, data, f1, pin.LOCAL)
            tau += w[2] @ pin.getFrameJacobian(model, data, f2, pin.LOCAL)
        return tau

    # ----- kinematics (numpy, vectorised over samples)
    def jacobians(self, q: Any) -> np.ndarray:
        """LOCAL frame Jacobians of the sensor frames, rows [v; ω].

        q (10,) or (N, 10) -> (3, 6, 10) or (N, 3, 6, 10), order SENSOR_FRAMES.
        """
        q = as_q(q)
        single = q.ndim == 1
        J = self._batch.jacobians(q[None] if single else q)
        return J[0] if single else J

    def sensor_poses(self, q: Any) -> tuple[np.ndarray, np.ndarray]:
        """World poses of the sensor frames.

        q (10,) or (N, 10) -> R (3, 3, 3) | (N, 3, 3, 3) world←sensor, p (3, 3) | (N, 3, 3) m.
        """
        q = as_q(q)
        single = q.ndim == 1
        R, p = self._batch.sensor_poses(q[None] if single else q)
        return (R[0], p[0]) if single else (R, p)

    def segment_poses(self, q: Any) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World poses of the segment frames: {segment: (R (3, 3) | (N, 3, 3) world←segment, p (3,) | (N, 3) m)}."""
        q = as_q(q)
        single = q.ndim == 1
        poses = self._batch.segment_poses(q[None] if single else q)
        if single:
            return {name: (R[0], p[0]) for name, (R, p) in poses.items()}
        return poses

    def gravity_torques(self, q: Any) -> np.ndarray:
        """Generalised gravity of the patient's own segments, g(q) (the τ that holds q static):
        q (10,) or (N, 10) -> (10,) or (N, 10) N·m."""
        q = as_q(q)
        if q.ndim == 1:
            return np.array(self._pin.computeGeneralizedGravity(self.model, self._data, q))
        return self._batch.gravity_torques(q)
