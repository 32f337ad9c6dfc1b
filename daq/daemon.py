"""The lab PC daemon: devices → one host clock → 100 Hz interaction profile → consumers, run over a control socket.

Threads: each driver's reader (RFT80 bus, one per tracker, MVN) hands samples
to `_on_wrench` / `_on_imu` / `_on_pose`, which pass them to the consumers
(the recorder queues them) and push them, on the host clock, into the
`GridResampler`; the processing thread turns every grid tick into an
`InteractionSample` through `OnlineProcessor` and fans it out; the control
server's threads run `handle(request)`. Device clocks with a counter (Xbus
SampleTimeFine, MVN time code) are mapped onto the host clock with a
`DeviceClock`; the RFT80 has no counter, so the CAN frame's own timestamp
(the interface's receive time, in real seconds, or on python-can's virtual bus
a simulator's sample time, in clock seconds) is mapped the same way. A sample
is never timed by when a reader thread got round to it: a reader that falls
behind would otherwise give a wrench the cuff orientation of a later moment.

Timeouts that guard against a busy host (stale streams, the grid's bounded
wait, tracker silence) are in clock time and scaled by the installed clock's
speed, so an accelerated simulation tolerates the same real-time hiccups.
"""

from __future__ import annotations

import functools
import sys
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from daq import clock
from daq.bias_capture import BiasCapture
from daq.body.urdf import model_to_urdf
from daq.consumers import Consumer, ConsumerSet, ControlledConsumer
from daq.control import ControlServer, SessionState
from daq.devices.mvn import MvnSampleJoiner
from daq.diagnostics import Diagnostics
from daq.errors import ControlError, DaqError, DeviceError
from daq.events import (
    EVENT_BIAS_CAPTURE,
    EVENT_MARK,
    EVENT_SESSION_START,
    EVENT_SESSION_STOP,
    EVENT_STREAM_REFUSED,
    EVENT_STREAM_RESTART,
    EVENT_THREAD_DIED,
    EVENT_TRIAL_START,
    EVENT_TRIAL_STOP,
)
from daq.lab_devices import LabDevices, stale_streams
from daq.mvn_check import PoseCrossCheck
from daq.processing import Compensation
from daq.recording.recorder import Recorder
from daq.rotations import quat_to_matrix
from daq.samples import N_JOINTS, SENSOR_NAMES, ImuSample, PoseSample, WrenchSample
from daq.session_files import new_session_path, session_subject
from daq.supervision import ThreadWatch
from daq.sync import DeviceClock, GridResampler, StreamSpec, Tick

if TYPE_CHECKING:
    from daq.calibration_file import Calibration
    from daq.config import LabConfig, TrackerConfig

IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])
DEFAULT_BIAS_SECONDS = 5.0
TF_EVERY_TICKS = 10  # /tf at 10 Hz: it only drives Foxglove's 3D panel
SCENE_EVERY_TICKS = 20  # the cuff force arrows (/scene/cuffs) at 5 Hz
CATCH_UP_TIMEOUT_S = 10.0  # how long a closing session waits for the processing to catch up (real seconds)
GAP_WARNING_TICKS = 25  # gaps of at least this many ticks are also reported on stderr


class Daemon:
    """Acquisition, on-line processing, recording and control for one lab set-up.

    config: daq.config.LabConfig. calibration: daq.calibration_file.Calibration (None: no
    calibration). out_dir: where session files go (default config.recording.directory).
    consumers: more Consumers (the recorder is always first). allow_missing: a device that
    does not answer at start-up is a warning and a gap instead of an error.
    calibration_path: if given, bias captures are saved to this file as well.
    ground_truth: callable(t_ns) -> (10,) | None, recorded on /ground_truth/tau (simulation).
    """

    def __init__(
        self,
        config: LabConfig,
        calibration: Calibration | None = None,
        out_dir: str | Path | None = None,
        consumers: Iterable[Consumer] = (),
        allow_missing: bool = False,
        *,
        recorder: Recorder | None = None,
        calibration_path: str | Path | None = None,
        startup_timeout_s: float = 5.0,
        ground_truth: Callable[[int], np.ndarray | None] | None = None,
        simulated: bool = False,
    ) -> None:
        from daq.calibration_file import NO_CALIBRATION

        self.config = config
        self.calibration = NO_CALIBRATION if calibration is None else calibration
        self.calibration_path = None if calibration_path is None else Path(calibration_path)
        self.calibration.check_sensors([s.name for s in config.sensors], str(calibration_path or "calibration"))
        self.out_dir = Path(config.recording.directory if out_dir is None else out_dir)
        self.allow_missing = allow_missing
        self.startup_timeout_s = startup_timeout_s
        self.ground_truth = ground_truth
        self.simulated = simulated
        self.recorder = recorder or Recorder()
        extra = list(consumers)
        for consumer in extra:
            consumer.attach(self.recorder)
        self.consumers = ConsumerSet([self.recorder, *extra])
        # on-line prediction: a Consumer that also answers model.* and prediction.enable (set_predictor);
        # the rhhi console script plugs learners.online's Predictor in, daq knows only this interface
        self.predictor: ControlledConsumer | None = None
        self.state = SessionState()
        self.sensors = config.sensors_by_frame()  # frame order: rows of the (3, 6) wrench array
        self.trackers: list[TrackerConfig | None] = []  # each sensor's tracker, None: none
        for s in self.sensors:
            try:
                self.trackers.append(config.xsens.tracker_for(s.name))
            except KeyError:
                self.trackers.append(None)
        self.devices_info: dict[str, Any] = {}
        self.missing: list[str] = []
        self.warnings: list[str] = []
        self._cmd_lock = threading.Lock()
        self._capture: BiasCapture | None = None
        self._processed = threading.Condition()  # notified after every tick handled
        self._processed_ns = -1  # grid time of the last tick handled
        self._stop_requested = threading.Event()
        self._stop_processing = threading.Event()
        self._wake = threading.Event()
        self._started = False
        self._stopped = False
        self.devices: LabDevices | None = None
        self.control: ControlServer | None = None
        self._thread: threading.Thread | None = None
        self._mvn_joints_seen = False
        self._pose_joiner = MvnSampleJoiner()
        self.mvn_check: PoseCrossCheck | None = None  # set by start()
        self._last_push_ns: dict[str, int] = {}
        self.session_path: Path | None = None
        self.last_session: dict[str, Any] | None = None
        self.pose_errors = 0
        self.tick_errors = 0
        self.thread_watch = ThreadWatch(self._thread_died)  # deaths: the command exits non-zero

    @property
    def faults(self) -> list[dict[str, str]]:
        """The daemon's threads that died ({thread, error}); non-empty means `rhhi daq run` exits 1."""
        return list(self.thread_watch.deaths)

    def _thread_died(self, thread: str, error: str) -> None:
        self._warn(f"thread {thread} died ({error}); the daemon goes on without it and will exit non-zero")
        self._event(EVENT_THREAD_DIED, thread=thread, error=error)

    def _device_notice(self, device: str, kind: str, fields: dict[str, Any]) -> None:
        """A stream restarted (a gap, its clock mapping starts afresh) or all its data is being refused."""
        if kind in ("restart", "source"):
            self._mvn_clock = DeviceClock(int(2e9 * self.speed), 32, 1000.0)
            self.diagnostics.clock_reset("q")
            self._warn(f"{device}: a new stream ({kind} {fields}); the gap is recorded, samples accepted again")
            self._event(EVENT_STREAM_RESTART, device=device, cause=kind, **fields)
        elif kind == "rejecting":
            self._warn(f"{device}: every datagram refused for {fields['seconds']} s ({fields['text']}): q is stale")
            self._event(EVENT_STREAM_REFUSED, device=device, seconds=fields["seconds"], refused=fields["refused"])
        elif kind == "accepting":
            self._warn(f"{device}: samples accepted again after {fields['after_s']:.2f} s")

    # ------------------------------------------------------------------------------------ set-up
    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        print(f"rhhi daq: warning: {text}", file=sys.stderr, flush=True)

    def _build_processing(self, height_m: float, mass_kg: float) -> None:
        from daq.body import UpperBodyModel
        from daq.processing import OnlineProcessor

        frame_of = {s.name: s.frame for s in self.config.sensors}
        mounts = self.calibration.sensor_mounts(frame_of) or None
        self.body = UpperBodyModel.from_anthropometrics(float(height_m), float(mass_kg), mounts=mounts)
        self._subject = (float(height_m), float(mass_kg))
        self.settings = self.config.processing  # a daq.processing.ProcessingSettings
        processor = OnlineProcessor(self.body, self.settings, self._compensation())
        variation = getattr(getattr(self, "processor", None), "variation", None)
        processor.set_variation(variation)
        self.processor = processor

    def _compensation(self) -> Compensation:
        return Compensation.from_calibration(self.calibration, [s.name for s in self.sensors])

    def start(self) -> None:
        """Open every device, identify it, and start processing and the control socket.

        Raises DeviceError naming every device that did not answer (unless allow_missing).
        """
        if self._started:
            raise DaqError("daemon: already started")
        self._started = True
        self.thread_watch.install()
        from daq.body import q_from_mvn_joint_angles, q_from_mvn_segments

        self._q_from_joints, self._q_from_segments = q_from_mvn_joint_angles, q_from_mvn_segments
        if self.calibration.mvn is not None:  # the lab's measured MVN convention (rhhi calibrate mvn)
            self._q_from_joints = functools.partial(q_from_mvn_joint_angles, table=self.calibration.mvn.table())
        self.mvn_check = PoseCrossCheck(self._q_from_joints, self._warn)
        self.speed = max(1.0, clock.speed())
        cfg = self.config
        self._build_processing(cfg.subject.height_m, cfg.subject.mass_kg)
        specs = [StreamSpec("q")]
        specs += [StreamSpec(f"w/{s.name}") for s in self.sensors]
        specs += [StreamSpec(f"imu/{t.name}", "quaternion") for t in self.trackers if t is not None]
        max_wait_s = cfg.processing.sync_max_wait_ms / 1000 * self.speed
        self.resampler = GridResampler(specs, cfg.processing.rate_hz, max_wait_s)
        self.diagnostics = Diagnostics(self.resampler.stream_names, clock.speed())
        jump_ns = int(2e9 * self.speed)
        self._imu_clocks = {t.name: DeviceClock(jump_ns, 32, 10_000.0) for t in self.trackers if t is not None}
        self._mvn_clock = DeviceClock(jump_ns, 32, 1000.0)
        per_s = 1.0 if cfg.can.interface == "virtual" else 1.0 / clock.speed()
        self._wrench_clocks = {s.name: DeviceClock(jump_ns, None, per_s) for s in self.sensors}
        try:
            self._start_devices()
        except BaseException:
            self._stop_devices()
            raise
        self._next_diag_ns: int | None = None
        self._tick_index = 0
        self._processed_ns = -1
        self._thread = threading.Thread(target=self._process_loop, name="rhhi-processing", daemon=True)
        self._thread.start()
        self.control = ControlServer(cfg.control.socket_path, self.handle)
        try:
            self.control.start()
        except BaseException:
            self._stop_processing.set()
            self._stop_devices()
            raise

    def _start_devices(self) -> None:
        self.devices = LabDevices(
            self.config,
            [t for t in self.trackers if t is not None],
            self.speed,
            self.startup_timeout_s,
            self._warn,
            self._device_notice,
        )
        self.devices.start(self._on_wrench, self._on_imu, self._on_pose)
        self.devices_info, self.missing = self.devices.info, self.devices.missing
        if self.missing:
            if not self.allow_missing:
                raise DeviceError(
                    "start-up: " + "; ".join(self.missing) + " (check cables and power, or pass --allow-missing)"
                )
            for text in self.missing:
                self._warn(f"missing at start-up, recorded as a gap: {text}")

    # ------------------------------------------------------------------------------------ sinks
    def _push(self, stream: str, t_ns: int, value: np.ndarray, arrival_ns: int) -> None:
        self.resampler.push(stream, t_ns, value, arrival_ns)
        nxt = self.resampler.next_tick_ns()
        # wake the processing thread when this stream first passes the pending tick (a 1000 Hz stream
        # waiting for a 100 Hz one would otherwise wake it ten times per tick for nothing)
        if nxt is not None and t_ns >= nxt and self._last_push_ns.get(stream, -1) < nxt:
            self._wake.set()
        self._last_push_ns[stream] = t_ns

    def _on_wrench(self, sample: WrenchSample) -> None:
        self.consumers.raw(sample)
        stream = f"w/{sample.sensor}"
        self.diagnostics.sample(stream, sample.overload)
        t = sample.host_ns
        mapped = self._wrench_clocks.get(sample.sensor)
        if mapped is not None and sample.bus_time_s:
            resets = mapped.resets
            t = mapped.host_ns(sample.bus_time_s, sample.host_ns)
            if mapped.resets != resets:
                self.diagnostics.clock_reset(stream)
        self._push(stream, t, sample.wrench, sample.host_ns)

    def _on_imu(self, sample: ImuSample) -> None:
        self.consumers.raw(sample)
        stream = f"imu/{sample.tracker}"
        self.diagnostics.sample(stream)
        t = sample.host_ns
        mapped = self._imu_clocks.get(sample.tracker)
        if mapped is not None and sample.sample_time_fine is not None:
            resets = mapped.resets
            t = mapped.host_ns(sample.sample_time_fine, sample.host_ns)
            if mapped.resets != resets:
                self.diagnostics.clock_reset(stream)
        self._push(stream, t, sample.quaternion, sample.host_ns)

    def _on_pose(self, sample: PoseSample) -> None:
        for whole in self._pose_joiner.join(sample):
            self.consumers.raw(whole)
            if self.mvn_check is not None:
                self.mvn_check.add(whole)
        try:
            if sample.joints:
                q = self._q_from_joints(sample.joints)
                self._mvn_joints_seen = True
            elif sample.segments and not self._mvn_joints_seen:
                q = self._q_from_segments(sample.segments)
            else:
                return  # segment poses while joint angles stream: recorded, q comes from the angles
        except DaqError:
            self.pose_errors += 1
            return
        self.diagnostics.sample("q")
        resets = self._mvn_clock.resets
        t = self._mvn_clock.host_ns(sample.time_code_ms, sample.host_ns)
        if self._mvn_clock.resets != resets:
            self.diagnostics.clock_reset("q")
        self._push("q", t, q, sample.host_ns)

    # ------------------------------------------------------------------------------------ ticks
    def _process_loop(self) -> None:
        """Emit ticks as they become ready.

        When the whole process was starved by the host (this loop ran again much later than its own
        timeout), the readers' data is sitting in the OS buffers and they have not had their turn yet:
        for the next max_wait no stream is given up on. After that the resampler's own rule holds (it
        waits longer only for a stream that is still delivering), so a stall never accumulates into a
        grid that runs seconds behind its devices.
        """
        rs = self.resampler
        max_wait_ns = rs.max_wait_ns
        speed = clock.speed()
        stall_limit_ns = int(0.025e9 * speed)  # the loop's own timeout is at most 20 ms (real)
        hold_until_ns: int | None = None
        last_ns = clock.monotonic_ns()
        while not self._stop_processing.is_set():
            self._wake.clear()
            now = clock.monotonic_ns()
            if now - last_ns > stall_limit_ns:
                hold_until_ns = now + max_wait_ns
                self.diagnostics.stalls += 1
            last_ns = now
            ticks = rs.poll(now, hold_until_ns)
            if len(ticks) > 3:
                self.diagnostics.tick_overruns += 1
            for tick in ticks:
                try:
                    self._handle_tick(tick)
                except BaseException as exc:  # a bug (or a SystemExit of plugin code) in one tick: not fatal
                    self.tick_errors += 1
                    self._warn(f"tick {tick.t_ns}: {type(exc).__name__}: {exc}")
                with self._processed:
                    self._processed_ns = tick.t_ns
                    self._processed.notify_all()
            nxt = rs.next_tick_ns()
            if nxt is None:
                timeout = 0.01
            else:
                timeout = (nxt + max_wait_ns - clock.monotonic_ns()) / 1e9 / speed
                timeout = min(max(timeout, 0.0005), 0.02)
            self._wake.wait(timeout)

    def _handle_tick(self, tick: Tick) -> None:
        v = tick.values
        q = v.get("q")
        q = np.zeros(N_JOINTS) if q is None else q
        wrenches = np.stack([v.get(f"w/{s.name}", np.zeros(6)) for s in self.sensors])
        quats = np.stack([IDENTITY_QUAT if t is None else v.get(f"imu/{t.name}", IDENTITY_QUAT) for t in self.trackers])
        rot = quat_to_matrix(quats)
        processor = self.processor
        sample = processor.step(tick.t_ns, q, wrenches, rot, missing=tick.missing)
        capture = self._capture
        if capture is not None and capture.wants(tick.t_ns):
            capture.offer(tick.t_ns, processor.gravity_compensated(wrenches, rot))
        self.consumers.interaction(sample)
        latency = None if tick.missing else clock.monotonic_ns() - tick.last_arrival_ns
        for gap in self.diagnostics.tick(tick.t_ns, tick.missing, latency):
            if gap["ticks"] < GAP_WARNING_TICKS:
                continue  # in /diagnostics all the same; stderr only for gaps an operator should know of
            self._warn(
                f"stream {gap['stream']}: gap of {gap['ticks']} ticks "
                f"({gap['ticks'] / self.settings.rate_hz:.2f} s), data is back"
            )
        if self.recorder.recording or getattr(self.recorder, "mirror", None) is not None:
            if self.ground_truth is not None:
                tau = self.ground_truth(tick.t_ns)
                if tau is not None:
                    self.recorder.write_ground_truth(tick.t_ns, tau)
            if self._tick_index % TF_EVERY_TICKS == 0:
                from daq.recording.native import body_transforms

                self.recorder.write_tf(tick.t_ns, body_transforms(self.body, sample.q))
                if self._tick_index % SCENE_EVERY_TICKS == 0:
                    self.recorder.write_scene(tick.t_ns, sample.wrenches)
        self._tick_index += 1
        if self._next_diag_ns is None:
            self._next_diag_ns = tick.t_ns + 1_000_000_000
        elif tick.t_ns >= self._next_diag_ns:
            self._next_diag_ns += 1_000_000_000
            self.emit_diagnostics(tick.t_ns)  # stamped by the grid: a second apart however late processing runs

    # ------------------------------------------------------------------------------------ diagnostics
    def device_counters(self) -> dict[str, Any]:
        return {} if self.devices is None else self.devices.counters()

    def diagnostics_record(self) -> dict[str, Any]:
        extra = {
            "sync": dict(self.resampler.counters()),
            "consumers": self.consumers.counters(),
            "recorder": self.recorder.counters(),
            "control": {
                "requests": self.control.requests if self.control else 0,
                "errors": self.control.errors if self.control else 0,
            },
            "pose_errors": self.pose_errors,
            "tick_errors": self.tick_errors,
            "missing_at_start": list(self.missing),
            "mvn_check": None if self.mvn_check is None else self.mvn_check.report(),
        }
        return self.diagnostics.record(clock.monotonic_ns(), self.device_counters(), extra)

    def emit_diagnostics(self, t_ns: int | None = None) -> dict[str, Any]:
        """One /diagnostics record, logged at t_ns (the grid time of the tick that ends its second; default:
        now); its rates are over the real time since the last record."""
        record = self.diagnostics_record()
        self.consumers.diagnostics(clock.monotonic_ns() if t_ns is None else t_ns, record)
        return record

    # ------------------------------------------------------------------------------------ control
    def handle(self, request: dict[str, Any]) -> dict[str, Any]:
        """One parsed control request → reply fields (ControlError for a refused one)."""
        cmd = request["cmd"]
        if cmd == "status":
            return self.status()
        if cmd == "shutdown":
            self.request_stop()
            return {"stopping": True}
        if cmd.startswith("model.") or cmd == "prediction.enable":
            if self.predictor is None:  # only before start(), or after set_predictor(None)
                raise ControlError(f"{cmd}: on-line prediction is not available (no predictor is installed)")
            return self.predictor.handle(request)
        if cmd == "bias.capture":
            return self._bias_capture(request)
        with self._cmd_lock:
            if self._capture is not None:
                raise ControlError(f"{cmd}: a bias capture is running; wait for its reply")
            self.state.check(request)
            reply = getattr(self, "_cmd_" + cmd.replace(".", "_"))(request)
            self.state.apply(request)
            return reply

    def _event(self, kind: str, t_ns: int | None = None, **fields: Any) -> int:
        now = clock.monotonic_ns() if t_ns is None else t_ns
        self.consumers.event(kind, now, fields)
        return now

    def _catch_up(self, t_ns: int) -> bool:
        """Wait until the processing thread has handled the ticks up to t_ns (True), or it cannot (False).

        A session must not close on ticks still being processed: on a busy host the processing runs
        behind the devices (seconds, at times), and closing at once loses the end of the last trial.
        The wait is bounded: every tick is due at the latest its grid time plus the bounded wait.
        """
        target = t_ns - self.resampler.period_ns
        thread = self._thread
        deadline = time.monotonic() + CATCH_UP_TIMEOUT_S
        with self._processed:
            while self._processed_ns < target:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or thread is None or not thread.is_alive() or self._stop_processing.is_set():
                    return False
                self._processed.wait(min(remaining, 0.1))
        return True

    def _cmd_session_start(self, request: dict[str, Any]) -> dict[str, Any]:
        cfg = self.config
        subject = session_subject(request, cfg.subject.height_m, cfg.subject.mass_kg)
        height, mass = subject["height_m"], subject["mass_kg"]
        if (height, mass) != self._subject:
            self._build_processing(height, mass)
        metadata = {
            "pair": request["pair"],
            "persona": request["persona"],
            "task": request["task"],
            "subject": subject,
            "notes": request.get("notes", ""),
            "lab": cfg.name,
            "config": cfg.source,
            "simulated": self.simulated,
            "rate_hz": cfg.processing.rate_hz,
            "sensors": [s.name for s in self.sensors],
            "sensor_frames": {s.name: s.frame for s in self.sensors},
            "trackers": {t.name: t.sensor for t in self.trackers if t is not None},
            "devices": self.devices_info,
            "missing_at_start": list(self.missing),
            "processing": {
                "order": self.settings.order,
                "q_cutoff_hz": self.settings.q_cutoff_hz,
                "wrench_cutoff_hz": self.settings.wrench_cutoff_hz,
                "qdot_cutoff_hz": self.settings.qdot_cutoff_hz,
                "qdot_method": self.settings.qdot_method,
            },
        }
        path = new_session_path(self.out_dir, request["pair"], request["task"])
        devices = {name: {k: str(v) for k, v in info.items()} for name, info in self.devices_info.items()}
        self.recorder.open(
            path,
            metadata,
            calibration_toml=self.calibration.to_toml(),
            extra_metadata={f"device/{name}": info for name, info in devices.items()},
            urdf=model_to_urdf(self.body),
            zstd_level=cfg.recording.zstd_level,
            wall_minus_monotonic_ns=time.time_ns() - clock.monotonic_ns(),
            wrench_dividers={s.name: (s.force_divider, s.torque_divider) for s in self.config.sensors},
        )
        self.session_path = path
        self._event(EVENT_SESSION_START, **{k: v for k, v in request.items() if k != "cmd"})
        return {"path": str(path)}

    def _cmd_trial_start(self, request: dict[str, Any]) -> dict[str, Any]:
        variation = request["variation"]
        self.processor.set_variation(variation)
        has_bias = self.calibration.has_bias(variation)
        self._event(EVENT_TRIAL_START, variation=variation, repetition=request["repetition"], bias_applied=has_bias)
        return {"variation": variation, "repetition": request["repetition"], "bias_applied": has_bias}

    def _cmd_mark(self, request: dict[str, Any]) -> dict[str, Any]:
        t = self._event(EVENT_MARK, index=request["task_point"])
        return {"task_point": request["task_point"], "t_ns": t}

    def _cmd_trial_stop(self, request: dict[str, Any]) -> dict[str, Any]:
        trial = dict(self.state.trial or {})
        self._event(EVENT_TRIAL_STOP)
        return {"trial": trial, "marks": list(self.state.marks)}

    def _cmd_session_stop(self, request: dict[str, Any]) -> dict[str, Any]:
        return self._close_session(reason=None)

    def _close_session(self, reason: str | None) -> dict[str, Any]:
        extra = {} if reason is None else {"reason": reason}
        now = clock.monotonic_ns()
        if not self._catch_up(now):
            self._warn(
                f"session closed before processing caught up (ticks up to {self._processed_ns} ns, stop at {now} ns)"
            )
        if self.state.trial is not None:
            self._event(EVENT_TRIAL_STOP, t_ns=now, **extra)
        self.emit_diagnostics()  # the last record: counts up to the end of the file
        self._event(EVENT_SESSION_STOP, t_ns=now, **extra)
        done = self.recorder.close_session()
        self.last_session = done
        self.session_path = None
        return {"path": done.get("path"), "messages": done.get("messages", {}), "recording_error": done.get("error")}

    def _bias_capture(self, request: dict[str, Any]) -> dict[str, Any]:
        seconds = float(request.get("seconds", DEFAULT_BIAS_SECONDS))
        with self._cmd_lock:
            if self._capture is not None:
                raise ControlError("bias.capture: a bias capture is already running")
            self.state.check(request)
            variation = request.get("variation") or self.state.variation
            capture = BiasCapture(clock.monotonic_ns(), seconds)
            self._capture = capture
        try:
            values = capture.wait(seconds / clock.speed() + 5.0)  # (n, 3, 6)
            if values is None:
                raise ControlError(f"bias.capture: no data for {seconds} s (are the sensors streaming?)")
        finally:
            with self._cmd_lock:
                self._capture = None
        bias = values.mean(axis=0)
        residual = float(values.std(axis=0).max()) if len(values) > 1 else 0.0
        names = [s.name for s in self.sensors]
        with self._cmd_lock:
            self.calibration = self.calibration.with_bias(  # with_bias takes str(variation) itself
                str(variation),
                {n: bias[i] for i, n in enumerate(names)},
                method=f"stationary mean, {seconds:g} s (rhhi daq)",
                residual=residual,
            )
            self.processor.compensation = self._compensation()
            if self.processor.variation == variation or self.processor.variation is None:
                self.processor.set_variation(variation)
            self.state.variation = variation
        saved = None
        if self.calibration_path is not None:
            from daq.calibration_file import save_calibration

            try:
                save_calibration(self.calibration, self.calibration_path)
                saved = str(self.calibration_path)
            except (DaqError, OSError) as exc:
                self._warn(f"bias of {variation} not saved to {self.calibration_path}: {exc}")
        self._event(
            EVENT_BIAS_CAPTURE,
            variation=variation,
            seconds=seconds,
            bias=bias.tolist(),
            residual=residual,
            samples=int(len(values)),
            start_ns=capture.start_ns,
        )
        return {"variation": variation, "bias": bias.tolist(), "residual": residual, "saved_to": saved}

    def status(self) -> dict[str, Any]:
        st, processed = self.state, self._processed_ns
        if st.trial is not None:
            phase = "trial"
        elif st.session is not None:
            phase = "session"
        else:
            phase = "idle"
        return {
            "state": phase,
            "session": st.session,
            "trial": st.trial,
            "marks": list(st.marks),
            "variation": st.variation,
            "capturing_bias": self._capture is not None,
            "recording": self.recorder.counters(),
            "ticks": self.diagnostics.ticks,
            "processed_ns": None if processed < 0 else processed,
            "processing_lag_ms": None
            if processed < 0
            else round((clock.monotonic_ns() - processed) / 1e6 / self.speed, 1),
            "stale": stale_streams(self.device_counters()),
            "missing_at_start": list(self.missing),
            "prediction": None if self.predictor is None else self.predictor.status(),
            "faults": self.faults,
            "mvn_check": None if self.mvn_check is None else self.mvn_check.report(),
        }

    # ------------------------------------------------------------------------------------ lifecycle
    def request_stop(self) -> None:
        """Ask the daemon to stop (signal handlers, the shutdown command); `wait()` returns."""
        self._stop_requested.set()

    @property
    def stop_requested(self) -> bool:
        return self._stop_requested.is_set()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until a stop is requested (True) or the timeout passes (False)."""
        return self._stop_requested.wait(timeout_s)

    def set_predictor(self, predictor: ControlledConsumer | None) -> None:
        """Plug in on-line prediction: a Consumer that also answers model.* requests via handle() (None: none)."""
        if predictor is self.predictor:
            return
        if self.predictor is not None:
            self.consumers.remove(self.predictor)
            self.predictor.close()  # its UDP socket
            if predictor is not None:
                # the datagram sequence counts from daemon start (docs/prediction.md): a controller must
                # not take a replaced predictor for a restart or a gap
                predictor.sequence = max(predictor.sequence, self.predictor.sequence)
        self.predictor = predictor
        if predictor is not None:
            predictor.attach(self.recorder)
            self.consumers.add(predictor)

    def _stop_devices(self) -> None:
        if self.devices is not None:
            self.devices.stop()

    def stop(self, reason: str = "shutdown") -> dict[str, Any] | None:
        """Stop everything; an open session is closed cleanly (trial.stop, session.stop, summary)."""
        if self._stopped:
            return self.last_session
        self._stopped = True
        if self.control is not None:
            self.control.stop()
        if self._thread is not None and not self._thread.is_alive() and not self._stop_processing.is_set():
            if not any(d["thread"] == self._thread.name for d in self.thread_watch.deaths):
                self.thread_watch.died(self._thread.name, "ended without an error")
        if self.state.session is not None and self._thread is not None:
            self._catch_up(clock.monotonic_ns())  # the devices' last second is still being processed
        self._stop_devices()
        self._stop_processing.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        result = None
        with self._cmd_lock:
            if self.state.session is not None:
                result = self._close_session(reason=reason)
                self.state = SessionState()
        self.consumers.close()
        self.thread_watch.uninstall()
        return result

    def __enter__(self) -> Daemon:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


__all__ = ["Daemon", "SENSOR_NAMES"]
