"""From raw q and wrenches to the interaction profile (q, q̇, τ): on-line (causal) and off-line (zero-phase).

The chain is the study's (paper, section 3, Data Processing), in this order:
4th-order 10 Hz Butterworth low-pass on q and on the wrenches; cuff gravity
removal from the tracker orientation (F = m Rᵀg, T = c × F) and the constant
offsets identified with it; subtraction of the current variation's
stationary bias; q̇ by finite difference, then a 4th-order 1.5 Hz low-pass
(or a constant-velocity Kalman filter on-line); τ = Σᵢ Jᵢᵀ wᵢ on the body
model.

On-line, the derivative at tick j is (q_j − q_{j−1}) / Δt: the paper's forward
difference assigned to the later sample, which is the only causal choice.
Off-line the same functions run zero-phase (``sosfiltfilt``) with the forward
difference, as in the paper; ``learners.dataset`` calls them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy import signal

from daq import kernels
from daq.body.cuffs import cuff_gravity_wrenches
from daq.body.joints import GRAVITY
from daq.errors import DaqError
from daq.samples import N_JOINTS, SENSOR_NAMES, InteractionSample
from daq.settings import ProcessingSettings

if TYPE_CHECKING:
    from daq.calibration_file import Calibration

N_SENSORS = len(SENSOR_NAMES)
_GRAVITY = np.ascontiguousarray(GRAVITY, dtype=np.float64)  # cuff_gravity_wrenches' default, for the kernel


def butter_sos(order: int, cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """Second-order sections of a low-pass Butterworth; a clear error for a cut-off at or above Nyquist."""
    if order < 1:
        raise DaqError(f"low-pass: expected order >= 1, got {order}")
    if not 0 < cutoff_hz < rate_hz / 2:
        raise DaqError(f"low-pass: expected 0 < cut-off < {rate_hz / 2} Hz (Nyquist), got {cutoff_hz}")
    return signal.butter(order, cutoff_hz, btype="low", fs=rate_hz, output="sos")


class StreamingLowpass:
    """Causal Butterworth low-pass over a vector stream, with the filter state carried between calls.

    The first sample initialises the state to its steady state (no start-up
    transient from zero). ``step(x)`` takes one sample of any fixed shape: one
    call of the compiled biquad cascade once ``daq.kernels.load()`` ran (the
    on-line processor runs it when built), else its numpy twin; both do the
    operations of ``scipy.signal.sosfilt`` with ``zi``, whose per-call checks
    cost far more than one sample's arithmetic. ``process`` filters blocks with
    scipy.
    """

    def __init__(self, order: int, cutoff_hz: float, rate_hz: float) -> None:
        self.sos = np.ascontiguousarray(butter_sos(order, cutoff_hz, rate_hz), dtype=np.float64)
        self._zi_unit = signal.sosfilt_zi(self.sos)  # (n_sections, 2)
        self._zi: np.ndarray | None = None  # (n_sections, 2, channels), C-contiguous
        self._shape: tuple[int, ...] | None = None
        self._coefficients = tuple((b0, b1, b2, a1, a2) for b0, b1, b2, _, a1, a2 in self.sos.tolist())

    def reset(self) -> None:
        self._zi = None
        self._shape = None

    def step(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if self._zi is None:
            self._shape = x.shape
            self._zi = np.ascontiguousarray(self._zi_unit[:, :, None] * x.reshape(-1)[None, None, :])
        elif x.shape != self._shape:
            raise DaqError(f"low-pass: expected samples of shape {self._shape}, got {x.shape}")
        compiled = kernels.sos_step  # None until someone ran kernels.load(): never compiled here
        if compiled is None:
            return kernels.sos_step_numpy(self._coefficients, self._zi, x.reshape(-1)).reshape(x.shape)
        y = np.empty(x.shape)
        compiled(self.sos, self._zi, np.ascontiguousarray(x).reshape(-1), y.reshape(-1))
        return y

    def process(self, x: np.ndarray) -> np.ndarray:
        """Filter a block (N, ...) in time order, continuing the carried state."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape[0] == 0:
            return x.copy()
        flat = x.reshape(x.shape[0], -1)
        if self._zi is None:
            self._shape = x.shape[1:]
            self._zi = self._zi_unit[:, :, None] * flat[0][None, None, :]
        y, zi = signal.sosfilt(self.sos, flat, axis=0, zi=self._zi)
        self._zi = np.ascontiguousarray(zi)
        return y.reshape(x.shape)


def zero_phase_lowpass(x: np.ndarray, order: int, cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """Zero-phase (forward-backward) Butterworth low-pass along axis 0. x: (N, ...)."""
    x = np.asarray(x, dtype=np.float64)
    sos = butter_sos(order, cutoff_hz, rate_hz)
    # sosfiltfilt needs more samples than its padding; shorter trials are filtered with less padding
    padlen = min(3 * (2 * sos.shape[0] + 1), x.shape[0] - 1)
    if padlen < 1:
        return x.copy()
    return signal.sosfiltfilt(sos, x, axis=0, padlen=padlen)


def forward_difference(q: np.ndarray, dt: float) -> np.ndarray:
    """q̇_j = (q_{j+1} − q_j) / dt for j < N−1; the last sample repeats the one before. q: (N, D)."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape[0] < 2:
        return np.zeros_like(q)
    qdot = np.empty_like(q)
    qdot[:-1] = np.diff(q, axis=0) / dt
    qdot[-1] = qdot[-2]
    return qdot


@dataclass(frozen=True)
class Compensation:
    """What is removed from each sensor's wrench before it becomes a torque.

    masses: (3,) kg, coms: (3, 3) m (sensor frames), offsets: (3, 6) constant F/T
    offsets identified together with the cuff gravity; biases: per variation
    label, the (3, 6) stationary bias captured before it. Sensor order is
    SENSOR_NAMES.
    """

    masses: np.ndarray = field(default_factory=lambda: np.zeros(N_SENSORS))
    coms: np.ndarray = field(default_factory=lambda: np.zeros((N_SENSORS, 3)))
    offsets: np.ndarray = field(default_factory=lambda: np.zeros((N_SENSORS, 6)))
    biases: Mapping[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def from_calibration(cls, calibration: Calibration, sensors: Sequence[str], biases: bool = True) -> Compensation:
        """What a calibration file says to remove, for `sensors` in this order (the one place a calibration
        becomes a compensation: the daemon, learners.dataset and the calibration procedures all use it).

        biases: include each variation's stationary bias (False: cuff gravity and offsets only, e.g. when
        the biases come from a session's own bias.capture events, or while a bias is being captured).
        """
        names = tuple(sensors)
        n = len(names)
        return cls(
            masses=np.array([calibration.cuff_mass_kg(s) for s in names], dtype=np.float64).reshape(n),
            coms=np.array([calibration.cuff_com_m(s) for s in names], dtype=np.float64).reshape(n, 3),
            offsets=np.array([calibration.offset(s) for s in names], dtype=np.float64).reshape(n, 6),
            biases={v: calibration.bias_for(v, list(names)) for v in calibration.variations} if biases else {},
        )

    def bias_for(self, variation: str | None) -> np.ndarray:
        if variation is not None and variation in self.biases:
            return np.asarray(self.biases[variation], dtype=np.float64)
        return np.zeros((N_SENSORS, 6))

    def compensate(self, wrenches: np.ndarray, r_world_sensor: np.ndarray | None, bias: np.ndarray) -> np.ndarray:
        """wrenches (..., 3, 6) minus cuff gravity (if orientations are given), offsets and bias.

        One tick (float64 (3, 6) and (3, 3, 3)) is one call of the compiled kernel once daq.kernels is loaded:
        the same operations in the same order as the numpy path below."""
        compiled = kernels.compensate
        if (
            compiled is not None
            and type(wrenches) is np.ndarray
            and type(r_world_sensor) is np.ndarray
            and type(bias) is np.ndarray
            and wrenches.shape == bias.shape == self.offsets.shape == (N_SENSORS, 6)
            and r_world_sensor.shape == (N_SENSORS, 3, 3)
            and wrenches.dtype == r_world_sensor.dtype == bias.dtype == np.float64
        ):
            out = np.empty((N_SENSORS, 6))
            compiled(
                np.ascontiguousarray(wrenches),
                np.ascontiguousarray(self.offsets, dtype=np.float64),
                np.ascontiguousarray(bias),
                np.ascontiguousarray(r_world_sensor),
                np.ascontiguousarray(self.masses, dtype=np.float64).reshape(N_SENSORS),
                np.ascontiguousarray(self.coms, dtype=np.float64).reshape(N_SENSORS, 3),
                _GRAVITY,
                out,
            )
            return out
        out = np.asarray(wrenches, dtype=np.float64) - self.offsets - bias
        if r_world_sensor is not None and np.any(self.masses):
            out = out - cuff_gravity_wrenches(r_world_sensor, self.masses, self.coms)
        return out


class KalmanVelocity:
    """Constant-velocity Kalman filter per joint (filterpy): lower lag than a 1.5 Hz low-pass for on-line use.

    State per joint: [position, velocity]; measurement: position. process_std
    is the white-acceleration noise (rad/s²), measurement_std the position
    noise (rad).
    """

    def __init__(self, n: int, dt: float, process_std: float = 5.0, measurement_std: float = 0.002) -> None:
        from filterpy.common import Q_discrete_white_noise
        from filterpy.kalman import KalmanFilter

        self.n = n
        self.kf = KalmanFilter(dim_x=2 * n, dim_z=n)
        f1 = np.array([[1.0, dt], [0.0, 1.0]])
        self.kf.F = np.kron(np.eye(n), f1)
        self.kf.H = np.kron(np.eye(n), np.array([[1.0, 0.0]]))
        self.kf.Q = np.kron(np.eye(n), Q_discrete_white_noise(dim=2, dt=dt, var=process_std**2))
        self.kf.R = np.eye(n) * measurement_std**2
        self.kf.P = np.kron(np.eye(n), np.diag([measurement_std**2, 1.0]))
        self._started = False

    def step(self, q: np.ndarray) -> np.ndarray:
        if not self._started:
            self.kf.x = np.kron(np.asarray(q, dtype=np.float64), [1.0, 0.0]).reshape(-1, 1)
            self._started = True
            return np.zeros(self.n)
        self.kf.predict()
        self.kf.update(np.asarray(q, dtype=np.float64))
        return self.kf.x.reshape(self.n, 2)[:, 1].copy()


class OnlineProcessor:
    """The on-line chain at the grid rate, one tick at a time (state carried between ticks).

    body: a daq.body.UpperBodyModel (anything with ``joint_torques(q (10,), w (3, 6))``).
    """

    def __init__(self, body, settings: ProcessingSettings | None = None, compensation: Compensation | None = None):
        self.body = body
        self.settings = settings or ProcessingSettings()
        self.compensation = compensation or Compensation()
        s = self.settings
        self.dt = 1.0 / s.rate_hz
        if kernels.WANTED:  # compiled (or loaded from numba's cache) now, at daemon start: not on the first tick
            kernels.load()
        self._q_lp = StreamingLowpass(s.filter_order, s.q_cutoff_hz, s.rate_hz)
        self._w_lp = StreamingLowpass(s.filter_order, s.wrench_cutoff_hz, s.rate_hz)
        self._qdot_lp = StreamingLowpass(s.filter_order, s.qdot_cutoff_hz, s.rate_hz)
        self._kalman = KalmanVelocity(N_JOINTS, self.dt) if s.qdot_method == "kalman" else None
        self._q_prev: np.ndarray | None = None
        self.bias = np.zeros((N_SENSORS, 6))
        self.variation: str | None = None

    def set_variation(self, variation: str | None) -> None:
        """Use the stationary bias captured for this variation (zero if none was)."""
        self.variation = variation
        self.bias = self.compensation.bias_for(variation)

    def set_bias(self, bias: np.ndarray) -> None:
        bias = np.asarray(bias, dtype=np.float64)
        if bias.shape != (N_SENSORS, 6):
            raise DaqError(f"bias: expected shape ({N_SENSORS}, 6), got {bias.shape}")
        self.bias = bias

    def gravity_compensated(self, wrenches_raw: np.ndarray, r_world_sensor: np.ndarray | None) -> np.ndarray:
        """Raw wrenches minus cuff gravity and offsets (no bias, no filter): what a bias capture averages."""
        return self.compensation.compensate(wrenches_raw, r_world_sensor, np.zeros((N_SENSORS, 6)))

    def step(
        self,
        t_ns: int,
        q_raw: np.ndarray,
        wrenches_raw: np.ndarray,
        r_world_sensor: np.ndarray | None = None,
        missing: tuple[str, ...] = (),
    ) -> InteractionSample:
        """One tick. q_raw: (10,) rad; wrenches_raw: (3, 6) N, N·m; r_world_sensor: (3, 3, 3) or None."""
        q = self._q_lp.step(q_raw)
        w = self.compensation.compensate(self._w_lp.step(wrenches_raw), r_world_sensor, self.bias)
        if self._kalman is not None:
            qdot = self._kalman.step(q)
        else:
            raw_qdot = np.zeros(N_JOINTS) if self._q_prev is None else (q - self._q_prev) / self.dt
            qdot = self._qdot_lp.step(raw_qdot)
        self._q_prev = q
        tau = self.body.joint_torques(q, w)
        return InteractionSample(t_ns=int(t_ns), q=q, qdot=qdot, tau=tau, wrenches=w, missing=missing)


@dataclass(frozen=True)
class ProcessedTrial:
    """Off-line result. q, qdot, tau: (N, 10); wrenches: (N, 3, 6) compensated."""

    q: np.ndarray
    qdot: np.ndarray
    tau: np.ndarray
    wrenches: np.ndarray


def process_offline(
    body,
    q_raw: np.ndarray,
    wrenches_raw: np.ndarray,
    r_world_sensor: np.ndarray | None = None,
    bias: np.ndarray | None = None,
    compensation: Compensation | None = None,
    settings: ProcessingSettings | None = None,
) -> ProcessedTrial:
    """The same chain zero-phase over a whole trial, as in the paper.

    q_raw: (N, 10) rad; wrenches_raw: (N, 3, 6); r_world_sensor: (N, 3, 3, 3) or None;
    bias: (3, 6) (default: none).
    """
    s = settings or ProcessingSettings()
    comp = compensation or Compensation()
    q_raw = np.asarray(q_raw, dtype=np.float64)
    wrenches_raw = np.asarray(wrenches_raw, dtype=np.float64)
    if q_raw.ndim != 2 or q_raw.shape[1] != N_JOINTS:
        raise DaqError(f"q: expected shape (N, {N_JOINTS}), got {q_raw.shape}")
    if wrenches_raw.shape != (q_raw.shape[0], N_SENSORS, 6):
        raise DaqError(f"wrenches: expected shape ({q_raw.shape[0]}, {N_SENSORS}, 6), got {wrenches_raw.shape}")
    q = zero_phase_lowpass(q_raw, s.filter_order, s.q_cutoff_hz, s.rate_hz)
    w = zero_phase_lowpass(wrenches_raw, s.filter_order, s.wrench_cutoff_hz, s.rate_hz)
    w = comp.compensate(w, r_world_sensor, np.zeros((N_SENSORS, 6)) if bias is None else bias)
    qdot = zero_phase_lowpass(forward_difference(q, 1.0 / s.rate_hz), s.filter_order, s.qdot_cutoff_hz, s.rate_hz)
    tau = body.joint_torques(q, w)
    return ProcessedTrial(q=q, qdot=qdot, tau=tau, wrenches=w)
