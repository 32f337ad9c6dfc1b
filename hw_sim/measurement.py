"""What the lab's devices make of the true motion: MVN joint-angle errors and latency, tracker orientation
errors, and the static poses and bias captures from which the calibration is identified.

Figures (docs/simulation.md lists them with their sources):
- MVN joint angles: an error per joint made of a constant part (the MVN calibration, SD
  `offset_deg`), a slowly varying part (soft-tissue motion and drift: Gaussian noise low-passed at
  `wander_hz`, RMS `wander_deg`) and white noise at the sensors' repeatability (`white_deg`); the
  pose reaches the host `latency_ms` after it was taken.
- Cuff trackers (Xsens MTi): static accuracy roll/pitch 0.5°, heading 1.0°, as a constant error
  per tracker, a slow wander and white noise at the angular resolution (0.05°).
- The calibration: each cuff held still in the calibration procedure's static poses, read by the
  RFT80 (cuff weight + the sensor's zero offset at calibration time + noise, quantised) and by its
  tracker (with its errors); the identification and the bias captures are the calibration
  package's own, handed in by the caller (hw_sim may not import `calibration`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hw_sim import wrenches as wr


class Calibrator(Protocol):
    """The calibration procedures a simulated session is calibrated with (rhhi.wiring has the real ones).

    gravity_poses: (K, 3, 3) the world←sensor rotations the gravity identification asks for;
    identify: a daq.calibration_file.Calibration from the held poses, each (N, S, 6) wrenches and
    (N, S, 4) tracker quaternions; capture_bias: (the calibration with `variation`'s bias, the bias
    (S, 6)) from a still window.
    """

    def gravity_poses(self) -> np.ndarray: ...

    def identify(self, wrenches: list[np.ndarray], quats: list[np.ndarray], sensors: tuple[str, ...]) -> Any: ...

    def capture_bias(
        self,
        calibration: Any,
        variation: str,
        wrenches: np.ndarray,
        quats: np.ndarray,
        sensors: tuple[str, ...],
        rate_hz: float,
    ) -> tuple[Any, np.ndarray]: ...


@dataclass(frozen=True)
class MeasurementModel:
    """The error figures of the kinematic devices (see the module docstring)."""

    mvn_offset_deg: float = 0.5
    mvn_wander_deg: float = 0.7
    mvn_wander_hz: float = 0.3
    mvn_white_deg: float = 0.2
    mvn_latency_ms: float = 10.0
    tracker_roll_pitch_deg: float = 0.5
    tracker_heading_deg: float = 1.0
    tracker_wander_deg: float = 0.2
    tracker_white_deg: float = 0.05
    calibration_pose_s: float = 2.0
    tremor_deg: float = 0.1  # a hand-held cuff in a static pose

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


def slow_noise(rng: np.random.Generator, shape: tuple[int, ...], rms: float, cutoff_hz: float, rate_hz: float):
    """Gaussian noise low-passed (zero-phase, 2nd order) at cutoff_hz, scaled to `rms`. shape: (N, ...)."""
    from scipy import signal

    white = rng.normal(0.0, 1.0, shape)
    if shape[0] < 16 or rms == 0.0:
        return white * rms
    sos = signal.butter(2, cutoff_hz, fs=rate_hz, output="sos")
    out = signal.sosfiltfilt(sos, white, axis=0)
    return out * (rms / max(float(np.sqrt(np.mean(out**2))), 1e-12))


def mvn_joint_angles(q: np.ndarray, rng: np.random.Generator, model: MeasurementModel, rate_hz: float) -> np.ndarray:
    """q (N, 10) as MVN measures it: true angles plus offset, wander and white noise (rad)."""
    n, d = q.shape
    offset = rng.normal(0.0, np.radians(model.mvn_offset_deg), d)
    wander = slow_noise(rng, (n, d), np.radians(model.mvn_wander_deg), model.mvn_wander_hz, rate_hz)
    white = rng.normal(0.0, np.radians(model.mvn_white_deg), (n, d))
    return q + offset + wander + white


def _rotvec_matrices(rotvec: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    flat = np.asarray(rotvec, dtype=np.float64).reshape(-1, 3)
    return Rotation.from_rotvec(flat).as_matrix().reshape(rotvec.shape[:-1] + (3, 3))


def tracker_rotations(
    rotations: np.ndarray, rng: np.random.Generator, model: MeasurementModel, rate_hz: float
) -> np.ndarray:
    """The cuff trackers' world←sensor rotations (N, S, 3, 3) as the trackers report them.

    A world-frame error rotation per tracker (roll/pitch about the horizontal axes, heading about
    the vertical), constant plus wander plus white noise, applied on the left.
    """
    n, s = rotations.shape[:2]
    sd = np.radians([model.tracker_roll_pitch_deg, model.tracker_roll_pitch_deg, model.tracker_heading_deg])
    constant = rng.normal(0.0, 1.0, (1, s, 3)) * sd
    wander = slow_noise(rng, (n, s, 3), np.radians(model.tracker_wander_deg), 0.2, rate_hz)
    white = rng.normal(0.0, np.radians(model.tracker_white_deg), (n, s, 3))
    err = _rotvec_matrices(constant + wander + white)
    return np.einsum("nsij,nsjk->nsik", err, rotations)


def calibration_readings(
    poses: np.ndarray,
    rng: np.random.Generator,
    wrench_model: wr.WrenchModel,
    model: MeasurementModel,
    zero_offset: np.ndarray,
    rate_hz: float,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Each static pose (K, 3, 3) held by every cuff: ([(N, S, 6) decoded wrenches], [(N, S, 4) quaternions]).

    Each cuff is held at the pose turned about the vertical by a random heading (gravity cannot
    see it), with a small tremor; zero_offset (S, 6) is the sensors' zero at calibration time.
    """
    from daq.rotations import axis_rotation, matrix_to_quat

    n = max(2, int(round(model.calibration_pose_s * rate_hz)))
    s = wr.N_SENSORS
    wrenches, quats = [], []
    for pose in np.asarray(poses, dtype=np.float64):
        heading = rng.uniform(-np.pi, np.pi, s)
        held = np.stack([axis_rotation("Z", h) @ pose for h in heading])  # (S, 3, 3)
        tremor = _rotvec_matrices(rng.normal(0.0, np.radians(model.tremor_deg), (n, s, 3)))
        true = np.einsum("nsij,sjk->nsik", tremor, held)  # (N, S, 3, 3)
        load = wr.cuff_gravity(true, wrench_model.cuffs) + zero_offset[None]
        load = load + rng.normal(0.0, 1.0, load.shape) * wrench_model.noise_sd
        _, decoded, _ = wr.quantise(load, wrench_model.sensor)
        wrenches.append(decoded)
        quats.append(matrix_to_quat(tracker_rotations(true, rng, model, rate_hz)))
    return wrenches, quats


def dated(calibration: Any, when: Any) -> Any:
    """The calibration with every measurement dated `when` (a datetime), so simulated files are reproducible."""
    from dataclasses import replace

    cuffs = {}
    for name, cuff in calibration.cuffs.items():
        changes = {k: replace(v, measured_at=when) for k, v in (("gravity", cuff.gravity), ("mount", cuff.mount)) if v}
        cuffs[name] = replace(cuff, **changes)
    variations = {
        label: {sensor: replace(bias, measured_at=when) for sensor, bias in entries.items()}
        for label, entries in calibration.variations.items()
    }
    return replace(calibration, cuffs=cuffs, variations=variations)
