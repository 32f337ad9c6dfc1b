"""The chain's kinematics in numpy, vectorised over samples: forward kinematics, Jacobians, τ = Σ Jᵀw, gravity.

`UpperBodyModel` uses these for batches (q (N, 10)) and Pinocchio for single samples; the tests
hold the two to each other and to Pinocchio's rnea.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from daq.body.anthropometry import ScaledGeometry
from daq.body.cuffs import SensorMount
from daq.body.joints import (
    AXIS_INDEX,
    CARRYING_JOINTS,
    GRAVITY,
    JOINT_AXES,
    PELVIS_ROTATION,
    SEGMENT_JOINT,
    SEGMENT_NAMES,
    SENSOR_FRAMES,
)
from daq.samples import N_JOINTS


class BatchKinematics:
    """Tables of one scaled chain with its sensor mounts, and the batch computations over them (all arrays (N, ...))."""

    def __init__(self, geometry: ScaledGeometry, mounts: Mapping[str, SensorMount]) -> None:
        self.joint_translations = geometry.joint_translations
        self.segment_offsets = geometry.segment_offsets
        self.axis_index = np.array([AXIS_INDEX[a] for a in JOINT_AXES])
        # sensors: (carrying joint index, R joint←sensor, t joint←sensor)
        self.sensor_joint = np.array([SEGMENT_JOINT[mounts[s].segment] for s in SENSOR_FRAMES])
        self.sensor_rotation = np.stack([mounts[s].rotation for s in SENSOR_FRAMES])
        self.sensor_translation = np.stack(
            [self.segment_offsets[mounts[s].segment] + mounts[s].translation for s in SENSOR_FRAMES]
        )
        # bodies with mass: (joint index, mass, com in the joint frame)
        self.bodies = [
            (SEGMENT_JOINT[name], seg.mass, self.segment_offsets[name] + seg.com)
            for name, seg in geometry.segments.items()
            if seg.mass > 0.0
        ]
        # 6×6 per cuff: [F; T] in the sensor frame -> [F; M] in the carrying joint's frame, about its origin
        self.mount_transform = np.zeros((18, 18))
        for k in range(len(SENSOR_FRAMES)):
            R, t = self.sensor_rotation[k], self.sensor_translation[k]
            block = self.mount_transform[6 * k : 6 * k + 6, 6 * k : 6 * k + 6]
            block[:3, :3] = R
            block[3:, 3:] = R
            block[3:, :3] = np.cross(t, R.T).T  # [t]× R, column by column
        self.sensors_on_joint = [[k for k, js in enumerate(self.sensor_joint) if js == j] for j in range(N_JOINTS)]
        self._last_chain: tuple[np.ndarray, tuple[np.ndarray, np.ndarray, dict[int, np.ndarray]]] | None = None

    def chain(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[int, np.ndarray]]:
        """Forward kinematics: q (N, 10) -> axes (N, 10, 3) world joint axes, origins (N, 10, 3) m,
        frames {j: (N, 3, 3)} for the joints that carry a segment, with frames[j][:, k] the world
        coordinates of joint j's local axis k
        (that is, the transpose of world←joint j after its motion).

        The last result is kept (read-only) and returned again for an equal q: the simulator asks
        for gravity, segment poses and Jacobians of the same trajectory one after the other."""
        q = np.asarray(q)
        last = self._last_chain
        if last is not None and last[0].shape == q.shape and np.array_equal(last[0], q):
            return last[1]
        axes, origins, frames = self._chain(q)
        for a in (axes, origins, *frames.values()):
            a.flags.writeable = False
        result = (axes, origins, frames)
        self._last_chain = (q.copy(), result)
        return result

    def _chain(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[int, np.ndarray]]:
        n = q.shape[0]
        c = np.cos(q)
        s = np.sin(q)
        E = np.empty((n, 3, 3))
        E[:] = PELVIS_ROTATION.T
        p = np.zeros((n, 3))
        axes = np.empty((n, N_JOINTS, 3))
        origins = np.empty((n, N_JOINTS, 3))
        frames: dict[int, np.ndarray] = {}
        for j in range(N_JOINTS):
            t = self.joint_translations[j]
            if t.any():
                p = p + t[0] * E[:, 0] + t[1] * E[:, 1] + t[2] * E[:, 2]
            k = self.axis_index[j]
            i, m = (k + 1) % 3, (k + 2) % 3
            cj = c[:, j, None]
            sj = s[:, j, None]
            ei = E[:, i].copy()
            em = E[:, m]
            E[:, i] = ei * cj + em * sj
            E[:, m] = em * cj - ei * sj
            axes[:, j] = E[:, k]
            origins[:, j] = p
            if j in CARRYING_JOINTS:
                frames[j] = E.copy()
        return axes, origins, frames

    def sensor_kinematics(self, frames: dict[int, np.ndarray], origins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sensor frames from the chain: -> E_s (N, 3, 3, 3) (rows: sensor axes in world), p_s (N, 3, 3)."""
        Ej = np.stack([frames[j] for j in self.sensor_joint], axis=1)  # (N, 3 sensors, 3, 3)
        E_s = np.einsum("skm,nskd->nsmd", self.sensor_rotation, Ej)
        p_s = origins[:, self.sensor_joint] + np.einsum("sk,nskd->nsd", self.sensor_translation, Ej)
        return E_s, p_s

    @staticmethod
    def torques_from_point_loads(
        axes: np.ndarray, origins: np.ndarray, loads: Sequence[tuple[int, np.ndarray, np.ndarray, np.ndarray | None]]
    ) -> np.ndarray:
        """τ_j = a_j · Σ_{loads on joint ≥ j} (T + (p − p_j) × F), all world (N, 3); -> (N, 10)."""
        n = axes.shape[0]
        tau = np.empty((n, N_JOINTS))
        force = np.zeros((n, 3))
        moment = np.zeros((n, 3))  # about the world origin
        by_joint: dict[int, list] = {}
        for load in loads:
            by_joint.setdefault(load[0], []).append(load)
        for j in range(N_JOINTS - 1, -1, -1):
            for _, point, f, t in by_joint.get(j, ()):
                force = force + f
                moment = moment + np.cross(point, f)
                if t is not None:
                    moment = moment + t
            tau[:, j] = np.einsum("nd,nd->n", axes[:, j], moment - np.cross(origins[:, j], force))
        return tau

    def joint_torques(self, q: np.ndarray, wrenches: np.ndarray) -> np.ndarray:
        """Backward recursion in local frames (RNEA's backward pass without inertia): q (N, 10), wrenches (N, 3, 6).

        The wrench carried by joint j, expressed in frame j about its origin, is moved to frame j-1
        by the joint's rotation and the parent's lever; τ_j is its moment about joint j's axis.
        No forward kinematics is needed, and every operation is on contiguous (N,) rows.
        """
        n = q.shape[0]
        c = np.cos(q.T)
        s = np.sin(q.T)
        # every cuff wrench, moved into its carrying joint's frame by the constant mount transform
        local = self.mount_transform @ wrenches.reshape(n, 18).T  # (18, N)
        force = np.zeros((3, n))
        moment = np.zeros((3, n))
        tau = np.empty((N_JOINTS, n))
        for j in range(N_JOINTS - 1, -1, -1):
            for k in self.sensors_on_joint[j]:
                force += local[6 * k : 6 * k + 3]
                moment += local[6 * k + 3 : 6 * k + 6]
            a = self.axis_index[j]
            tau[j] = moment[a]
            if j == 0:
                break
            i, m = (a + 1) % 3, (a + 2) % 3
            cj, sj = c[j], s[j]
            fi, fm = force[i].copy(), force[m]
            force[i] = cj * fi - sj * fm
            force[m] = sj * fi + cj * fm
            mi, mm = moment[i].copy(), moment[m]
            moment[i] = cj * mi - sj * mm
            moment[m] = sj * mi + cj * mm
            t = self.joint_translations[j]
            if t.any():  # moment about the parent's origin: + t × F
                moment[0] += t[1] * force[2] - t[2] * force[1]
                moment[1] += t[2] * force[0] - t[0] * force[2]
                moment[2] += t[0] * force[1] - t[1] * force[0]
        return tau.T

    def jacobians(self, q: np.ndarray) -> np.ndarray:
        """LOCAL frame Jacobians of the sensor frames, rows [v; ω]: q (N, 10) -> (N, 3, 6, 10)."""
        axes, origins, frames = self.chain(q)
        E_s, p_s = self.sensor_kinematics(frames, origins)
        n = q.shape[0]
        J = np.zeros((n, len(SENSOR_FRAMES), 6, N_JOINTS))
        for s, js in enumerate(self.sensor_joint):
            a = axes[:, : js + 1]  # (N, k, 3)
            v = np.cross(a, p_s[:, s, None, :] - origins[:, : js + 1])
            J[:, s, :3, : js + 1] = np.einsum("nmd,nkd->nmk", E_s[:, s], v)
            J[:, s, 3:, : js + 1] = np.einsum("nmd,nkd->nmk", E_s[:, s], a)
        return J

    def sensor_poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World poses of the sensor frames: q (N, 10) -> R (N, 3, 3, 3) world←sensor, p (N, 3, 3) m."""
        _, origins, frames = self.chain(q)
        E_s, p_s = self.sensor_kinematics(frames, origins)
        return np.swapaxes(E_s, -1, -2), p_s

    def segment_poses(self, q: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World poses of the segment frames: q (N, 10) -> {segment: (R (N, 3, 3) world←segment, p (N, 3) m)}."""
        _, origins, frames = self.chain(q)
        out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name in SEGMENT_NAMES:
            j = SEGMENT_JOINT[name]
            if j < 0:
                R = np.broadcast_to(PELVIS_ROTATION, (q.shape[0], 3, 3)).copy()
                p = np.zeros((q.shape[0], 3))
            else:
                E = frames[j]
                R = np.swapaxes(E, -1, -2).copy()  # the caller's own (frames are the chain's kept result)
                p = origins[:, j] + np.einsum("k,nkd->nd", self.segment_offsets[name], E)
            out[name] = (R, p)
        return out

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """Generalised gravity of the segments, g(q) (the τ that holds q static): q (N, 10) -> (N, 10) N·m."""
        axes, origins, frames = self.chain(q)
        loads = []
        for j, m, com in self.bodies:
            point = origins[:, j] + np.einsum("k,nkd->nd", com, frames[j])
            loads.append((j, point, np.broadcast_to(-m * GRAVITY, point.shape), None))
        return self.torques_from_point_loads(axes, origins, loads)
