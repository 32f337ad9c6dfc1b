"""Write the synthetic cohort as session files in the daemon's MCAP format (one per pair and task).

A session, as the lab runs it: session.start; per variation a 5 s stationary
bias capture at home, then its 4 trials (trial.start, task-point marks,
trial.stop) separated by 1 s rests at home; session.stop. The therapist's
hands are off during rests and bias captures (tau = 0). Every 100 Hz tick
gives the three cuffs' readings (/rft/<sensor>/wrench: counts, decoded
wrench, overload bits), the cuff trackers' orientations (/xsens/imu/<sensor>),
the MVN pose (/xsens/mvn/pose), the interaction the daemon would compute
without its filters (/interaction: true q, qdot; tau = sum J^T w from the
decoded wrenches less cuff weight and the captured bias), and the ground
truth (/ground_truth/tau). /tf at 10 Hz and /diagnostics at 1 Hz.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from daq.events import (
    EVENT_BIAS_CAPTURE,
    EVENT_MARK,
    EVENT_SESSION_START,
    EVENT_SESSION_STOP,
    EVENT_TRIAL_START,
    EVENT_TRIAL_STOP,
)
from daq.processing import Compensation
from daq.rotations import matrix_to_quat, quaternion_slerp
from hw_sim import measurement as ms
from hw_sim import scenario as sc
from hw_sim import wrenches as wr
from hw_sim.errors import SimError

BIAS_CAPTURE_S = 5.0
REST_S = 1.0
LEAD_IN_S = 1.0
SESSION_T0_NS = 1_000_000_000_000  # monotonic ns of a session's first sample (fixed: reproducible files)
WALL_MINUS_MONOTONIC_NS = 1_767_225_600_000_000_000 - SESSION_T0_NS  # first sample at 2026-01-01T00:00Z
SESSION_WALL_S = 1_767_225_600  # the calibration is dated at the session's start
TF_EVERY = 10  # /tf at 10 Hz
DIAGNOSTICS_EVERY = 100  # /diagnostics at 1 Hz
_KEY_SENSORS = 2
_KEY_MEASUREMENT = 3
_KEY_CALIBRATION = 4


@dataclass
class SimSession:
    """A whole simulated session on the 100 Hz grid, before it is written.

    t_s: (N,) s from the first sample; q, qdot, tau_true: (N, 10); readings: the
    cuffs' readings; wrenches: (N, 3, 6) compensated; tau: (N, 10) from them;
    rotations: (N, 3, 3, 3) world<-sensor; events: (sample index, kind, fields)
    with the sample index the event is stamped at.
    """

    pair: sc.PairSpec
    spec: sc.TaskSpec
    t_s: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    tau_true: np.ndarray
    readings: wr.SensorReadings
    wrenches: np.ndarray
    tau: np.ndarray
    rotations: np.ndarray
    events: list[tuple[int, str, dict[str, Any]]]
    trials: list[sc.Trial]
    biases: list[wr.VariationBias]
    model: wr.WrenchModel
    metadata: dict[str, Any] = field(default_factory=dict)
    q_mvn: np.ndarray | None = None  # (N, 10) the joint angles MVN measured (taken at t_s)
    tracker: np.ndarray | None = None  # (N, 3, 3, 3) the trackers' world<-sensor rotations
    online: Any = None  # daq.processing.ProcessedTrial: /interaction as the daemon computes it
    calibration: Any = None  # daq.calibration_file.Calibration, or None
    measurement: ms.MeasurementModel | None = None

    @property
    def t_ns(self) -> np.ndarray:
        return SESSION_T0_NS + np.rint(self.t_s * 1e9).astype(np.int64)


def _hold(q: np.ndarray, n: int) -> np.ndarray:
    return np.repeat(q[None], n, axis=0)


def _transition(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    s = np.arange(n) / max(n, 1)
    return a + (b - a) * sc.minimum_jerk(s)[:, None]


def build_session(
    pair: sc.PairSpec,
    task: str,
    body: Any | None = None,
    model: wr.WrenchModel | None = None,
    calibrator: ms.Calibrator | None = None,
    measurement: ms.MeasurementModel | None = None,
) -> SimSession:
    """Simulate a pair's whole session of one task (6 variations x 4 trials).

    calibrator: the calibration procedures (rhhi.wiring.CalibrationProcedures); None: no calibration
    (the session has no calibration attached, the daemon's compensation uses the true cuff weights).
    """
    model = wr.WrenchModel() if model is None else model
    measurement = ms.MeasurementModel() if measurement is None else measurement
    spec = sc.task_spec(task)
    if body is None:
        body = sc.patient_body(pair)
    trials = sc.generate_task(pair, spec.persona, body)
    rng = sc.rng_for(pair.seed, _KEY_SENSORS, pair.index, sc.TASK_CODES[spec.persona])
    n_bias = int(round(BIAS_CAPTURE_S * sc.RATE_HZ))
    n_rest = int(round(REST_S * sc.RATE_HZ))
    n_lead = int(round(LEAD_IN_S * sc.RATE_HZ))

    q_parts: list[np.ndarray] = []
    tau_parts: list[np.ndarray] = []
    events: list[tuple[int, str, dict[str, Any]]] = []
    bias_windows: list[tuple[int, int, int]] = []  # (variation index, first, last sample)
    n = 0
    here = trials[0].q[0]

    def add(q: np.ndarray, tau: np.ndarray | None = None) -> None:
        nonlocal n, here
        q_parts.append(q)
        tau_parts.append(np.zeros_like(q) if tau is None else tau)
        n += q.shape[0]
        here = q[-1]

    events.append((0, EVENT_SESSION_START, {"pair": str(pair.index), "persona": spec.persona, "task": spec.name}))
    add(_hold(here, n_lead))
    for var in spec.variations:
        events.append((n, "variation", {"index": var.index, "label": var.label, "levels": spec.levels_dict(var)}))
        first = trials[(var.index - 1) * sc.REPETITIONS]
        add(_transition(here, first.q[0], n_rest))
        bias_windows.append((var.index, n, n + n_bias - 1))
        add(_hold(here, n_bias))
        for trial in trials[(var.index - 1) * sc.REPETITIONS : var.index * sc.REPETITIONS]:
            add(_transition(here, trial.q[0], n_rest))
            start = n
            events.append(
                (
                    start,
                    EVENT_TRIAL_START,
                    {
                        "variation": var.label,
                        "repetition": trial.repetition,
                        "variation_index": var.index,
                        "levels": trial.levels,
                        "ground_truth_policy": trial.policy.as_dict() if trial.policy is not None else None,
                    },
                )
            )
            for p, k in enumerate(trial.task_points.tolist()):
                events.append((start + k, EVENT_MARK, {"index": p}))
            add(trial.q, trial.tau)
            events.append((n - 1, EVENT_TRIAL_STOP, {}))
    add(_transition(here, sc.HOME_POSTURE, n_rest))
    events.append((n - 1, EVENT_SESSION_STOP, {}))

    q = np.concatenate(q_parts)
    tau_true = np.concatenate(tau_parts)
    t_s = np.arange(n) * sc.DT_S
    qdot = np.gradient(q, sc.DT_S, axis=0, edge_order=2)
    # Inside trials keep the trials' own velocities (identical to those the ground truth used).
    trial_starts = [i for i, kind, _ in events if kind == EVENT_TRIAL_START]
    for start, trial in zip(trial_starts, trials, strict=True):
        qdot[start : start + trial.n_samples] = trial.qdot

    # Each variation's bias appears when its cuffs are re-seated (its rest starts) and drifts after.
    biases: list[wr.VariationBias] = []
    bias = np.zeros((n, wr.N_SENSORS, 6))
    starts = [i for i, kind, _ in events if kind == "variation"] + [n]
    for v in range(len(spec.variations)):
        vb = wr.draw_bias(model, rng, t_s[starts[v]])
        biases.append(vb)
        bias[starts[v] : starts[v + 1]] = vb.at(t_s[starts[v] : starts[v + 1]])
    if starts[0] > 0:
        bias[: starts[0]] = biases[0].at(t_s[: starts[0]])
    readings = wr.sensor_readings(body, q, tau_true, t_s, bias, rng, model)
    rotations = np.asarray(body.sensor_poses(q)[0]).reshape(n, wr.N_SENSORS, 3, 3)

    # What the kinematic devices report: MVN joint angles with their errors, the cuff trackers'
    # orientations with theirs (hw_sim.measurement).
    rng_meas = sc.rng_for(pair.seed, _KEY_MEASUREMENT, pair.index, sc.TASK_CODES[spec.persona])
    q_mvn = ms.mvn_joint_angles(q, rng_meas, measurement, sc.RATE_HZ)
    tracker = ms.tracker_rotations(rotations, rng_meas, measurement, sc.RATE_HZ)
    tracker_quats = matrix_to_quat(tracker)

    # The calibration the calibration CLI would have produced: cuff weights and offsets identified
    # from static poses, then each variation's stationary bias (with the calibrator's own code).
    calibration = None
    bias_values: list[np.ndarray] = []
    sensors = tuple(wr.SENSOR_NAMES)
    if calibrator is not None:
        rng_cal = sc.rng_for(pair.seed, _KEY_CALIBRATION, pair.index, sc.TASK_CODES[spec.persona])
        zero = wr.draw_bias(model, rng_cal, 0.0).offset  # the sensors' zero when the cuffs were calibrated
        held_w, held_q = ms.calibration_readings(
            calibrator.gravity_poses(), rng_cal, model, measurement, zero, sc.RATE_HZ
        )
        calibration = calibrator.identify(held_w, held_q, sensors)
        for v_index, a, b in bias_windows:
            label = spec.variation(v_index).label
            calibration, value = calibrator.capture_bias(
                calibration, label, readings.wrench[a : b + 1], tracker_quats[a : b + 1], sensors, float(sc.RATE_HZ)
            )
            bias_values.append(np.asarray(value, dtype=np.float64))
        from datetime import UTC, datetime

        calibration = ms.dated(calibration, datetime.fromtimestamp(SESSION_WALL_S, UTC))
        compensation = Compensation.from_calibration(calibration, sensors, biases=False)
    else:  # no calibration procedure: the cuffs' true weight, and biases averaged here
        compensation = Compensation(
            masses=np.array([c.mass_kg for c in model.cuffs]), coms=np.array([c.com_m for c in model.cuffs])
        )
        for _, a, b in bias_windows:
            window = compensation.compensate(readings.wrench[a : b + 1], tracker[a : b + 1], np.zeros((3, 6)))
            bias_values.append(window.mean(axis=0))

    # The bias in force at each sample: the last one captured (the previous variation's until the next
    # capture completes; none before the first).
    captured = np.zeros((n, wr.N_SENSORS, 6))
    ends = [w[1] for w in bias_windows[1:]] + [n]
    for k, ((v_index, _, b), next_start) in enumerate(zip(bias_windows, ends, strict=True)):
        captured[b + 1 : next_start] = bias_values[k]
        if k + 1 < len(bias_windows):
            captured[next_start : bias_windows[k + 1][2] + 1] = bias_values[k]
        label = spec.variation(v_index).label
        events.append((b, EVENT_BIAS_CAPTURE, {"variation": label, "seconds": BIAS_CAPTURE_S, "bias": bias_values[k]}))

    # /interaction as the daemon computes it on-line (causal filters, daq.processing's compensation)
    # from what it receives: the pose a latency late, the decoded wrenches, the trackers.
    lag = int(round(measurement.mvn_latency_ms / 1000.0 * sc.RATE_HZ))
    q_online = np.concatenate([np.repeat(q_mvn[:1], lag, axis=0), q_mvn[: n - lag]]) if lag else q_mvn
    online = online_interaction(body, q_online, readings.wrench, tracker, captured, compensation)
    events.sort(key=lambda e: e[0])

    metadata = {
        "pair": str(pair.index),
        "persona": spec.persona,
        "task": spec.name,
        "task_description": spec.description,
        "subject": {"height_m": pair.height_m, "mass_kg": pair.mass_kg},
        "simulated": True,
        "seed": pair.seed,
        "sensors": list(wr.SENSOR_NAMES),
        "rate_hz": sc.RATE_HZ,
        "variations": {str(v.index): spec.levels_dict(v) for v in spec.variations},
        "ground_truth": {
            "impairment": asdict(pair.impairments[spec.persona]),
            "policy": pair.policies[spec.persona].as_dict(),
            "wrench_model": model.as_dict(),
            "biases": [
                {"start_s": b.start_s, "offset": b.offset.tolist(), "drift_per_s": b.drift_per_s.tolist()}
                for b in biases
            ],
            "measurement": measurement.as_dict(),
            "admittance": pair.admittances[spec.persona].as_dict() if pair.admittances else None,
        },
    }
    return SimSession(
        pair,
        spec,
        t_s,
        q,
        qdot,
        tau_true,
        readings,
        online.wrenches,
        online.tau,
        rotations,
        events,
        trials,
        biases,
        model,
        metadata,
        q_mvn=q_mvn,
        tracker=tracker,
        online=online,
        calibration=calibration,
        measurement=measurement,
    )


def online_interaction(
    body: Any,
    q_raw: np.ndarray,
    wrenches_raw: np.ndarray,
    r_world_sensor: np.ndarray,
    bias: np.ndarray,
    compensation: Compensation,
) -> Any:
    """The daemon's on-line chain over a whole session at once (daq.processing.OnlineProcessor's steps,
    in blocks): causal 10 Hz low-pass on q and the wrenches, compensation, backward difference then
    1.5 Hz on q̇, τ = Σ Jᵀw. q_raw: (N, 10); wrenches_raw: (N, 3, 6); r_world_sensor: (N, 3, 3, 3);
    bias: (N, 3, 6) the bias in force at each tick. Returns a daq.processing.ProcessedTrial."""
    from daq.processing import ProcessedTrial, ProcessingSettings, StreamingLowpass

    s = ProcessingSettings()
    q = StreamingLowpass(s.filter_order, s.q_cutoff_hz, s.rate_hz).process(q_raw)
    w = compensation.compensate(
        StreamingLowpass(s.filter_order, s.wrench_cutoff_hz, s.rate_hz).process(wrenches_raw), r_world_sensor, bias
    )
    raw_qdot = np.zeros_like(q)
    raw_qdot[1:] = np.diff(q, axis=0) * s.rate_hz
    qdot = StreamingLowpass(s.filter_order, s.qdot_cutoff_hz, s.rate_hz).process(raw_qdot)
    tau = np.asarray(body.joint_torques(q, w)).reshape(q.shape)
    return ProcessedTrial(q=q, qdot=qdot, tau=tau, wrenches=w)


def session_filename(pair: int, spec: sc.TaskSpec) -> str:
    return f"pair{pair:02d}_{spec.persona}_{spec.name}.mcap"


def write_session(session: SimSession, path: str | Path, body: Any, force: bool = True) -> Path:
    """Write a SimSession to `path` with daq.recording.SessionWriter. Returns the path.

    Written whole or not at all (daq.output.atomic_output); force=False refuses an existing file.

    Written a second at a time, every topic of that second together, as the daemon's
    recorder sees it: each MCAP chunk holds one second of all topics.
    """
    from daq.recording import SessionWriter, Transform

    path = Path(path)
    t_ns = session.t_ns
    n = t_ns.shape[0]
    r = session.readings
    tracker = session.rotations if session.tracker is None else session.tracker
    quats = matrix_to_quat(tracker)  # (N, 3, 4)
    counter = np.arange(n) % 65536
    fine = (np.rint(session.t_s * 1e4).astype(np.int64) + 1) % (1 << 32)
    q_mvn = session.q if session.q_mvn is None else session.q_mvn
    seg_q, seg_p, joints = mvn_pose_arrays(body, q_mvn)
    latency_ns = 0 if session.measurement is None else int(round(session.measurement.mvn_latency_ms * 1e6))
    pose_ns = t_ns + latency_ns  # the host receives each MVN sample a latency after it was taken
    pose_lag = int(np.ceil(latency_ns / (sc.DT_S * 1e9)))  # ticks
    ids = sorted(seg_q)
    joint_keys = sorted(joints)
    time_code_ms = np.rint(session.t_s * 1000).astype(np.int64)
    tf_poses = body.segment_poses(q_mvn[::TF_EVERY])
    # every /tf tick's quaternions in one conversion per frame (as tf_from_poses gives them, one by one)
    tf_frames = [(seg, rp[1], matrix_to_quat(rp[0])) for seg, rp in tf_poses.items()]
    events = sorted(session.events, key=lambda e: e[0])
    next_event = 0
    block = DIAGNOSTICS_EVERY  # one second
    assert block % TF_EVERY == 0
    spec = session.model.sensor
    # The decoded wrench is exactly raw / divider: the writer stores the counts only.
    dividers = {name: (spec.force_divider, spec.torque_divider) for name in wr.SENSOR_NAMES}
    from daq.output import atomic_output

    with (
        atomic_output(path, force=force) as tmp,  # the writer opens the temporary file by its name
        SessionWriter(
            tmp.name,
            session.metadata,
            wall_minus_monotonic_ns=WALL_MINUS_MONOTONIC_NS,
            wrench_dividers=dividers,
            real_time_chunks=False,  # chunks by log time only: the same seed gives the same bytes on any machine
            zstd_level=3,  # an off-line writer of many files: zstd's fast level (the daemon's is smaller, slower)
        ) as writer,
    ):
        if session.calibration is not None:
            writer.attach_calibration(session.calibration.to_toml(), wall_ns=SESSION_WALL_S * 1_000_000_000)
        for a in range(0, n, block):
            b = min(a + block, n)
            while next_event < len(events) and events[next_event][0] < b:
                i, kind, fields = events[next_event]
                writer.write_event(kind, int(t_ns[i]), **fields)
                next_event += 1
            for s, name in enumerate(wr.SENSOR_NAMES):
                writer.write_wrench_batch(name, t_ns[a:b], r.wrench[a:b, s], r.raw[a:b, s], r.overload[a:b, s])
                writer.write_imu_batch(name, t_ns[a:b], quats[a:b, s], counter[a:b], fine[a:b])
            # the MVN samples that arrive within this second (taken a latency earlier): a chunk spans one
            # second of log time, as the daemon's
            lo, hi = max(0, a - pose_lag), (n if b == n else b - pose_lag)
            writer.write_pose_batch(
                pose_ns[lo:hi],
                np.arange(lo, hi),
                time_code_ms[lo:hi],
                {sid: (seg_p[sid][lo:hi], seg_q[sid][lo:hi]) for sid in ids},
                {k: joints[k][lo:hi] for k in joint_keys},
            )
            q_rec = session.q if session.online is None else session.online.q
            qdot_rec = session.qdot if session.online is None else session.online.qdot
            writer.write_interaction_batch(
                t_ns[a:b], q_rec[a:b], qdot_rec[a:b], session.tau[a:b], session.wrenches[a:b]
            )
            writer.write_ground_truth_batch(t_ns[a:b], session.tau_true[a:b])
            for i in range(a, b, TF_EVERY):  # blocks start at multiples of TF_EVERY
                k = i // TF_EVERY
                writer.write_tf(int(t_ns[i]), [Transform("world", seg, p[k], quat[k]) for seg, p, quat in tf_frames])
            writer.write_diagnostics(
                int(t_ns[a]),
                {
                    "rates_hz": {
                        **{f"rft/{s}": float(sc.RATE_HZ) for s in wr.SENSOR_NAMES},
                        **{f"imu/{s}": float(sc.RATE_HZ) for s in wr.SENSOR_NAMES},
                        "mvn": float(sc.RATE_HZ),
                    },
                    "drops": 0,
                    "parse_errors": 0,
                    "overloads": int(np.count_nonzero(r.overload[a:b])),
                    "simulated": True,
                },
            )
    return path


# Where each MVN segment's origin is on the model (the spine segments spread between the pelvis
# and the top of the trunk, where the shoulder girdle starts).
_MVN_SPINE_FRACTIONS = {"L5": 0.25, "L3": 0.5, "T12": 0.75}
_MVN_SEGMENT_ORIGIN = {
    "Pelvis": "pelvis",
    "T8": "shoulder",
    "RightShoulder": "shoulder",
    "RightUpperArm": "upper_arm",
    "RightForeArm": "forearm",
    "RightHand": "hand",
}


def mvn_pose_arrays(
    body: Any, q: np.ndarray
) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray], dict[tuple[int, int], np.ndarray]]:
    """What MVN would stream for q (N, 10): ({segment ID: quaternion (N, 4) w-x-y-z},
    {segment ID: position (N, 3) m}, {(parent point, child point): joint angles (N, 3) deg})."""
    from daq.body import MVN_SEGMENT_IDS, mvn_joint_angles_from_q, mvn_segments_from_q

    quats = {int(k): np.asarray(v).reshape(-1, 4) for k, v in mvn_segments_from_q(q).items()}
    poses = body.segment_poses(q)
    bottom, top = poses["pelvis"][1], poses["shoulder"][1]
    positions: dict[int, np.ndarray] = {}
    for name, sid in MVN_SEGMENT_IDS.items():
        if name in _MVN_SPINE_FRACTIONS:
            f = _MVN_SPINE_FRACTIONS[name]
            positions[sid] = (1.0 - f) * bottom + f * top
        else:
            positions[sid] = poses[_MVN_SEGMENT_ORIGIN[name]][1]
    joints = {tuple(int(x) for x in k): np.asarray(v).reshape(-1, 3) for k, v in mvn_joint_angles_from_q(q).items()}
    return quats, positions, joints


def _one(args: tuple[int, int, str, str, ms.Calibrator | None, bool]) -> str:
    seed, index, persona, out, calibrator, force = args
    pair = sc.make_pair(seed, index)
    body = sc.patient_body(pair)
    session = build_session(pair, persona, body, calibrator=calibrator)
    path = Path(out) / session_filename(index, session.spec)
    write_session(session, path, body, force=force)
    return str(path)


def write_cohort(
    out: str | Path,
    pairs: int = 14,
    seed: int = 0,
    tasks: Sequence[str] = ("P1", "P2", "P3"),
    jobs: int = 1,
    progress: bool = True,
    calibrator: ms.Calibrator | None = None,
    force: bool = True,
) -> list[Path]:
    """Write every pair's session of every task under `out`. Returns the file paths in order.

    calibrator: the calibration procedures each session is calibrated with (`rhhi sim cohort` passes
    rhhi.wiring.CalibrationProcedures; a picklable object when jobs > 1); None: sessions without calibration.
    force=False refuses, before any work, to overwrite a session file that is already there.
    """
    from tqdm import tqdm

    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SimError(f"--out: {out}: cannot create the directory: {exc.strerror or exc}") from exc
    personas = [sc.task_spec(t).persona for t in tasks]
    sc.make_cohort(pairs, seed)  # validates pairs
    if not force:
        from daq.output import check_output

        for i in range(1, pairs + 1):
            for t in tasks:
                check_output(out / session_filename(i, sc.task_spec(t)), flag="--force")
    work = [(seed, i, p, str(out), calibrator, force) for i in range(1, pairs + 1) for p in personas]
    from hw_sim import patient_kernel

    # numba's import and the closed loop's kernel (from its disk cache, else compiled) once here, before
    # any session and before the workers are forked (where the platform forks): not once per worker
    patient_kernel.load()
    bar = tqdm(total=len(work), desc="sim cohort", unit="session", disable=not progress)
    paths: list[Path] = []
    try:
        if min(jobs, len(work)) == 1:
            for item in work:
                paths.append(Path(_one(item)))
                bar.update()
        else:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=jobs) as pool:
                for result in pool.map(_one, work):
                    paths.append(Path(result))
                    bar.update()
    finally:
        bar.close()
    return paths


class SessionSources:
    """A simulated session as live signal sources for the device simulators, functions of sim time.

    The session repeats (time wraps at its end). Samples are interpolated linearly
    between the 100 Hz ticks (quaternions by slerp); the RFT80 simulator
    quantises the wrench itself.
    """

    def __init__(self, session: SimSession, body: Any) -> None:
        self.session = session
        self.duration_s = float(session.t_s[-1] + sc.DT_S)
        self._wrench = session.readings.measured  # (N, 3, 6) before quantisation
        self._imu = matrix_to_quat(session.rotations)  # (N, 3, 4)
        self._seg_q, self._seg_p, self._joints = mvn_pose_arrays(body, session.q)

    def _at(self, t_s: float) -> tuple[int, int, float]:
        n = self.session.t_s.shape[0]
        x = (float(t_s) % self.duration_s) / sc.DT_S
        i = min(int(x), n - 1)
        return i, (i + 1) % n, x - i

    def wrench(self, sensor: int, t_s: float) -> np.ndarray:
        """The load (6,) N, N·m on sensor 0..2 (clavicle, upper_arm, forearm) at sim time t_s."""
        i, j, f = self._at(t_s)
        return (1.0 - f) * self._wrench[i, sensor] + f * self._wrench[j, sensor]

    def orientation(self, sensor: int, t_s: float) -> np.ndarray:
        """The cuff tracker's world<-sensor quaternion (4,) w-x-y-z at sim time t_s."""
        i, j, f = self._at(t_s)
        return quaternion_slerp(self._imu[i, sensor], self._imu[j, sensor], f)

    def pose(self, t_s: float) -> tuple[dict, dict, dict]:
        """The MVN sample at sim time t_s: ({segment ID: quaternion (4,)}, {segment ID: position (3,) m},
        {(parent point, child point): joint angles (3,) deg})."""
        i, _, _ = self._at(t_s)  # MVN streams its own samples: the nearest tick
        return (
            {k: v[i] for k, v in self._seg_q.items()},
            {k: v[i] for k, v in self._seg_p.items()},
            {k: v[i] for k, v in self._joints.items()},
        )

    def q(self, t_s: float) -> np.ndarray:
        """The patient's q (10,) at sim time t_s (for checks)."""
        i, j, f = self._at(t_s)
        return (1.0 - f) * self.session.q[i] + f * self.session.q[j]
