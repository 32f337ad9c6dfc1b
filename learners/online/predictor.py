"""On-line prediction in the daemon: a consumer that runs a learner plugin's `step` on every 100 Hz tick, safely.

`Predictor` is one more consumer of the daemon's stream (daq.consumers). It
holds a fitted learner, loaded from a model file (control command
``model.load {path, frames?}``, or ``rhhi daq run --model FILE`` through `install_predictor`), and on each
``trial.start`` event conditions it (``learner.reproduce(TaskFrames)``) on the
task frames of the trial's variation:

1. frames given in ``model.load`` for that variation (``frames.variation``), or
   frames given without a variation (they then apply to every trial);
2. else the frames stored in the model's provenance for the variations it was
   trained on (``learners.task_frames``: ``provenance["task_frames"][variation]``);
3. else the trial runs unconditioned: τ̂ = 0 flagged ``no_frames``.

On every InteractionSample inside a trial it calls ``step(q, q̇)`` and
publishes τ̂ — clamped to the configured per-joint limits — to its sinks in
this order: the UDP datagram for the robot controller first (its latency is
the one that matters), then the recording (``/prediction/<learner>``), then the
optional LSL outlet. Outside trials, without a model, or in a safety stop the
sinks get τ̂ = 0 with the flag bits saying why (learners.online.output).

Safety: a step that raises, returns a non-finite or mis-shaped value, or takes
longer than ``step_budget_ms`` (real time) disables prediction: that tick and
every later one send τ̂ = 0 flagged ``disabled`` plus the cause, a
``prediction.disabled`` event and a ``/diagnostics`` entry are recorded, and
acquisition and recording go on untouched. Only the ``prediction.enable``
command (or loading a model) re-enables it.

Room rule: this is the learners' side of the daemon (DESIGN.md: prediction leaves daq). daq knows
only its consumer interface (``daq.consumers.ControlledConsumer``); the top-level ``rhhi`` package
plugs a Predictor into a daemon (``rhhi daq run``, ``rhhi demo``) with `install_predictor`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from daq import clock
from daq.consumers import ControlledConsumer, RecordingSink
from daq.errors import ControlError, PredictionError
from daq.events import (
    EVENT_MODEL_LOAD,
    EVENT_MODEL_UNLOAD,
    EVENT_PREDICTION_DISABLED,
    EVENT_PREDICTION_ENABLED,
    EVENT_SESSION_STOP,
    EVENT_TRIAL_START,
    EVENT_TRIAL_STOP,
)
from daq.samples import N_JOINTS, InteractionSample
from learners.base import Learner, Reproducer, TaskFrames
from learners.errors import LearnerError
from learners.online import output as out
from learners.task_frames import stored_task_frames

if TYPE_CHECKING:
    from daq.config import PredictionConfig
    from daq.daemon import Daemon

_LATENCY_WINDOW = 4096
# The rate limit's time step: a first tick is taken as one 100 Hz grid period; a gap counts at most 50 ms
# (after a stall the output must not jump by a whole stall's worth of ramp).
_RATE_DT_DEFAULT_S = 0.01
_RATE_DT_MAX_S = 0.05


@dataclass(frozen=True)
class CommandFrames:
    """Task frames given in a ``model.load`` command. q, qdot: (P, 10); variation: None = every trial."""

    q: np.ndarray
    qdot: np.ndarray
    variation: str | None = None


def parse_frames(value: Any, where: str = "model.load: frames") -> CommandFrames:
    """Check the ``frames`` parameter {q: [[10 numbers] × P], qdot: [...], variation?: str}; raises PredictionError."""
    if not isinstance(value, Mapping):
        raise PredictionError(f"{where}: expected an object with q, qdot (and optionally variation)")
    unknown = sorted(str(k) for k in value if k not in ("q", "qdot", "variation"))
    if unknown:
        raise PredictionError(f"{where}: unknown field(s) {', '.join(map(repr, unknown))}; expected q, qdot, variation")
    variation = value.get("variation")
    if variation is not None and not isinstance(variation, str):
        raise PredictionError(f"{where}: variation: expected a string, got {type(variation).__name__}")
    arrays = {}
    for key in ("q", "qdot"):
        if key not in value:
            raise PredictionError(f"{where}: {key}: missing")
        raw = value[key]
        if not isinstance(raw, list) or not raw or not all(isinstance(row, list) for row in raw):
            raise PredictionError(f"{where}: {key}: expected a non-empty list of rows of {N_JOINTS} numbers")
        if not all(
            len(row) == N_JOINTS and all(isinstance(v, int | float) and not isinstance(v, bool) for v in row)
            for row in raw
        ):
            raise PredictionError(f"{where}: {key}: expected every row to hold {N_JOINTS} numbers")
        arr = np.array(raw, dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            raise PredictionError(f"{where}: {key}: contains NaN or infinite values")
        arrays[key] = arr
    if arrays["q"].shape != arrays["qdot"].shape:
        raise PredictionError(
            f"{where}: q has {arrays['q'].shape[0]} task points but qdot has {arrays['qdot'].shape[0]}"
        )
    return CommandFrames(q=arrays["q"], qdot=arrays["qdot"], variation=variation)


@dataclass
class _Model:
    """A loaded learner, what it can be conditioned on, and its current conditioning."""

    learner: Learner
    name: str
    path: str | None
    stored: dict[str, TaskFrames]  # variation -> its task frames
    command: CommandFrames | None
    task_frames_cls: type[TaskFrames]
    reproducer: Reproducer | None = None  # conditioned for the running trial, or None
    conditioned_on: str | None = None
    info: dict[str, Any] = field(default_factory=dict)


class Predictor(ControlledConsumer):
    """The on-line prediction consumer (see the module docstring).

    config: a daq.config.PredictionConfig (UDP host/port, torque_limits_nm (10,), step_budget_ms);
    recorder: a daq.consumers.RecordingSink — a daq.recording.SessionWriter, say (None: the daemon's
    recorder when the daemon is given this predictor, else not recorded);
    udp: send datagrams to config.host:config.port; lsl: also publish on Lab Streaming Layer
    (needs pylsl; raises PredictionError without it); report: called as report(host_ns, entry)
    with each safety/diagnostics entry (e.g. the daemon's own log); timer: real-time ns
    clock of the step budget and latencies (perf_counter_ns); overrun_tolerance: consecutive late
    steps that only zero their own tick (flag overrun) before one more is a safety stop (0: the
    first late step stops prediction; a shared host preempted for a few ms may want 1-2).
    """

    name = "predictor"
    load_timeout_s = 30.0  # model.load refuses a file that takes longer (real seconds)

    def __init__(
        self,
        config: PredictionConfig | None = None,
        *,
        recorder: RecordingSink | None = None,
        udp: bool = True,
        lsl: bool | out.LslOutlets = False,
        report: Callable[[int, dict[str, Any]], None] | None = None,
        timer: Callable[[], int] = time.perf_counter_ns,
        overrun_tolerance: int = 0,
    ) -> None:
        if config is None:
            from daq.config import PredictionConfig

            config = PredictionConfig()
        self.config = config
        limits = np.asarray(config.torque_limits_nm, dtype=np.float64)
        if limits.shape != (N_JOINTS,) or not np.all(limits > 0):
            raise PredictionError(f"prediction: torque_limits_nm: expected {N_JOINTS} positive limits, got {limits}")
        self.limits_nm = limits
        rate = getattr(config, "rate_limit_nm_per_s", None)
        if rate is not None and not (np.isfinite(rate) and rate > 0):
            raise PredictionError(f"prediction: rate_limit_nm_per_s: expected a rate > 0 N·m/s or None, got {rate}")
        self.rate_limit_nm_per_s: float | None = None if rate is None else float(rate)
        self.rate_limited = 0
        self._sent_tau = np.zeros(N_JOINTS)  # the τ̂ last sent as valid (zeros after an invalid tick)
        self._sent_t_ns: int | None = None
        self.budget_ns = int(float(config.step_budget_ms) * 1e6)
        self.recording: RecordingSink | None = recorder
        self.udp = out.UdpPredictionSender(config.host, config.port) if udp else None
        self.lsl: out.LslOutlets | None = lsl if isinstance(lsl, out.LslOutlets) else out.LslOutlets() if lsl else None
        self.report = report
        self.timer = timer
        self.overrun_tolerance = int(overrun_tolerance)
        self._overruns_in_row = 0
        self.overruns = 0
        self._lock = threading.RLock()
        self._model: _Model | None = None
        self._trial: dict[str, Any] | None = None
        self._disabled: str | None = None
        self._latched = 0
        self.sequence = 0
        self.ticks = 0
        self.predicted = 0
        self.clamped = 0
        self.trips = 0
        self._zeros = np.zeros(N_JOINTS)
        self._step_ns = np.zeros(_LATENCY_WINDOW, dtype=np.int64)
        self._send_ns = np.zeros(_LATENCY_WINDOW, dtype=np.int64)
        self._n_step = 0
        self._n_send = 0
        self.last: tuple[int, np.ndarray, int] | None = None  # (t_ns, tau_hat, flags) of the latest tick
        self.last_sent_timer_ns = 0  # timer() when the latest datagram had been sent (for benches)

    def attach(self, recording: RecordingSink) -> None:
        """The daemon's recorder, unless one was given at construction."""
        if self.recording is None:
            self.recording = recording

    # -- model loading (control thread) ------------------------------------------------------------
    def load(self, path: str | Path, frames: Any = None) -> dict[str, Any]:
        """Load a model file through learners.registry.load_model; returns a summary. Raises PredictionError."""
        from learners.registry import load_model  # the plugins load only when a model is

        command = parse_frames(frames) if frames is not None else None
        result: list[Any] = []

        def read() -> None:  # its own thread: a file that takes too long is refused, not waited for
            try:
                result.append(load_model(path))
            except BaseException as exc:  # plugin code: even SystemExit is a refusal of this file
                result.append(exc)

        reader = threading.Thread(target=read, name="rhhi-model-load", daemon=True)
        reader.start()
        reader.join(self.load_timeout_s)
        if not result:
            raise PredictionError(
                f"model.load: {path}: loading did not finish within {self.load_timeout_s:g} s; refused "
                "(prediction is unchanged)"
            )
        loaded = result[0]
        if isinstance(loaded, LearnerError):
            raise PredictionError(f"model.load: {loaded}") from None
        if isinstance(loaded, BaseException):
            reason = " ".join(str(loaded).split())[:200]
            raise PredictionError(f"model.load: {path}: the plugin raised {type(loaded).__name__}: {reason}") from None
        return self.use_learner(loaded, frames=command, path=str(path))

    def use_learner(
        self, learner: Any, frames: CommandFrames | Mapping[str, Any] | None = None, path: str | None = None
    ) -> dict[str, Any]:
        """Use an already fitted learner object (what `load` does after reading the file)."""
        if isinstance(frames, Mapping):
            frames = parse_frames(frames)
        where = path or f"learner {getattr(learner, 'name', '?')!r}"
        try:
            stored = stored_task_frames(getattr(learner, "provenance", {}) or {}, f"{where}: provenance")
        except LearnerError as exc:
            raise PredictionError(str(exc)) from None
        name = str(getattr(learner, "name", "") or type(learner).__name__)
        model = _Model(learner=learner, name=name, path=path, stored=stored, command=frames, task_frames_cls=TaskFrames)
        with self._lock:
            self._model = model
            self._disabled = None
            self._latched = 0
            if self._trial is not None:
                self._condition(model, self._trial.get("variation"))
            model.info = {
                "learner": name,
                "path": path,
                "variations": sorted(stored),
                "command_frames": None if frames is None else (frames.variation or "*"),
                "conditioned_on": model.conditioned_on,
            }
        return dict(model.info)

    def unload(self) -> dict[str, Any]:
        with self._lock:
            model, self._model = self._model, None
            self._disabled = None
            self._latched = 0
        return {"unloaded": None if model is None else model.name}

    def enable(self) -> dict[str, Any]:
        """Leave a safety stop (the ``prediction.enable`` command): recondition and predict again."""
        with self._lock:
            was = self._disabled
            self._disabled = None
            self._latched = 0
            self._overruns_in_row = 0
            model = self._model
            if model is not None and self._trial is not None:
                self._condition(model, self._trial.get("variation"))
        if was is not None:
            self._emit(EVENT_PREDICTION_ENABLED, clock.monotonic_ns(), {"after": was})
        return {"enabled": True, "was_disabled": was}

    def handle_command(self, request: Mapping[str, Any]) -> dict[str, Any]:
        """Run model.load / model.unload / prediction.enable (parsed by daq.control); raises ControlError."""
        cmd = request.get("cmd")
        try:
            if cmd == "model.load":
                reply = self.load(request["path"], request.get("frames"))
                self._emit(EVENT_MODEL_LOAD, clock.monotonic_ns(), {k: v for k, v in reply.items() if v is not None})
                return reply
            if cmd == "model.unload":
                reply = self.unload()
                self._emit(EVENT_MODEL_UNLOAD, clock.monotonic_ns(), reply)
                return reply
            if cmd == "prediction.enable":
                if self._model is None:
                    raise PredictionError("prediction.enable: no model is loaded; send model.load first")
                return self.enable()
        except PredictionError as exc:
            raise ControlError(str(exc)) from None
        raise ControlError(f"predictor: {cmd!r} is not a prediction command")

    handle = handle_command  # what daq.daemon.Daemon calls for model.* and prediction.enable

    def _frames_for(self, model: _Model, variation: Any) -> tuple[TaskFrames, str] | None:
        label = None if variation is None else str(variation)
        cmd = model.command
        if cmd is not None and (cmd.variation is None or cmd.variation == label):
            return model.task_frames_cls(q=cmd.q, qdot=cmd.qdot), f"command frames ({cmd.variation or 'any variation'})"
        if label is not None and label in model.stored:
            return model.stored[label], f"stored frames of {label!r}"
        return None

    def _condition(self, model: _Model, variation: Any) -> None:
        """Condition `model` for a trial of `variation` (called under the lock); a failure is a safety stop."""
        model.reproducer = None
        model.conditioned_on = None
        found = self._frames_for(model, variation)
        if found is None:
            return
        frames, label = found
        try:
            reproducer = model.learner.reproduce(frames)
            # one step off the tick path: first-call costs (caches, lazy set-up) must not count as an overrun
            reproducer.step(np.array(frames.q[0], dtype=np.float64), np.array(frames.qdot[0], dtype=np.float64))
            reproducer.reset()
        except BaseException as exc:  # plugin code: even SystemExit/KeyboardInterrupt is a safety stop
            self._trip(out.FLAG_ERROR, f"reproduce({label}) raised {type(exc).__name__}: {exc}", clock.monotonic_ns())
            return
        model.reproducer = reproducer
        model.conditioned_on = label

    # -- consumer interface ------------------------------------------------------------------------
    def on_event(self, kind: str, host_ns: int, fields: dict[str, Any]) -> None:
        if self.lsl is not None:
            self.lsl.push_event(kind, host_ns, fields)
        if kind == EVENT_TRIAL_START:
            with self._lock:
                self._trial = dict(fields)
                model = self._model
                if model is not None and self._disabled is None:
                    self._condition(model, fields.get("variation"))
                    if model.reproducer is None and self._disabled is None:
                        self._note(
                            host_ns,
                            {
                                "state": "no_frames",
                                "learner": model.name,
                                "variation": fields.get("variation"),
                                "stored_variations": sorted(model.stored),
                            },
                        )
        elif kind in (EVENT_TRIAL_STOP, EVENT_SESSION_STOP):
            with self._lock:
                self._trial = None
                if self._model is not None:
                    self._model.reproducer = None
                    self._model.conditioned_on = None

    def on_interaction(self, sample: InteractionSample) -> None:
        t_start = self.timer()
        self.ticks += 1
        flags = out.FLAG_STREAM_MISSING if sample.missing else 0
        tau = self._zeros
        model = self._model  # one read: the control thread swaps the whole object
        reproducer = None if model is None else model.reproducer
        if model is None:
            flags |= out.FLAG_NO_MODEL
        elif self._disabled is not None:
            flags |= out.FLAG_DISABLED | self._latched
        elif self._trial is None:
            flags |= out.FLAG_IDLE
        elif reproducer is None:
            flags |= out.FLAG_NO_FRAMES
        else:
            q, qdot = sample.q, sample.qdot
            if not (np.isfinite(q).all() and np.isfinite(qdot).all()):
                flags |= out.FLAG_BAD_INPUT
            else:
                tau, flags = self._step(reproducer, q, qdot, flags, sample.t_ns)
        tau, flags = self._limit_rate(tau, flags, sample.t_ns)
        self._publish(model, sample, tau, flags, t_start)

    def _limit_rate(self, tau: np.ndarray, flags: int, t_ns: int) -> tuple[np.ndarray, int]:
        """Hold each joint's change of the sent τ̂ to rate_limit_nm_per_s × the time since the last tick.

        Only a valid τ̂ is limited: an invalid tick (idle, safety stop, ...) sends 0 at once, as the
        datagram's flags say, and the next valid output ramps up from 0 again.
        """
        last_t, self._sent_t_ns = self._sent_t_ns, t_ns
        if flags & out.INVALID_FLAGS:
            self._sent_tau = self._zeros
            return tau, flags
        if self.rate_limit_nm_per_s is not None:
            dt_s = _RATE_DT_DEFAULT_S if last_t is None else min(max((t_ns - last_t) / 1e9, 0.0), _RATE_DT_MAX_S)
            step = self.rate_limit_nm_per_s * dt_s
            delta = tau - self._sent_tau
            if np.any(np.abs(delta) > step):
                tau = self._sent_tau + np.clip(delta, -step, step)
                flags |= out.FLAG_RATE_LIMITED
                self.rate_limited += 1
        self._sent_tau = tau
        return tau, flags

    def _step(
        self, reproducer: Reproducer, q: np.ndarray, qdot: np.ndarray, flags: int, t_ns: int
    ) -> tuple[np.ndarray, int]:
        t0 = self.timer()
        try:
            value = reproducer.step(q, qdot)
        except BaseException as exc:  # plugin code: even SystemExit/KeyboardInterrupt is a safety stop
            return self._zeros, self._trip(out.FLAG_ERROR, f"step raised {type(exc).__name__}: {exc}", t_ns) | flags
        elapsed = self.timer() - t0
        self._step_ns[self._n_step % _LATENCY_WINDOW] = elapsed
        self._n_step += 1
        try:
            tau = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            tau = None
        if tau is None or tau.shape != (N_JOINTS,):
            shape = getattr(tau, "shape", type(value).__name__)
            reason = f"step returned {shape}, expected ({N_JOINTS},)"
            return self._zeros, self._trip(out.FLAG_ERROR, reason, t_ns) | flags
        if not np.isfinite(tau).all():
            return self._zeros, self._trip(out.FLAG_NAN, "step returned NaN or infinite torques", t_ns) | flags
        if elapsed > self.budget_ns:
            self.overruns += 1
            self._overruns_in_row += 1
            if self._overruns_in_row <= self.overrun_tolerance:  # a tolerated late step: this tick only
                return self._zeros, flags | out.FLAG_OVERRUN
            reason = f"step took {elapsed / 1e6:.3f} ms, over its {self.budget_ns / 1e6:g} ms budget"
            return self._zeros, self._trip(out.FLAG_OVERRUN, reason, t_ns) | flags
        self._overruns_in_row = 0
        self.predicted += 1
        over = np.abs(tau) > self.limits_nm
        if over.any():
            self.clamped += 1
            tau = np.clip(tau, -self.limits_nm, self.limits_nm)
            flags |= out.FLAG_CLAMPED
        return tau, flags

    def _trip(self, cause: int, reason: str, host_ns: int) -> int:
        """Enter a safety stop; returns the flags of the zeroed output."""
        with self._lock:
            if self._disabled is None:
                self._disabled = reason
                self._latched = cause
                self.trips += 1
                first = True
            else:
                first = False
            model = self._model
        if first:
            fields = {
                "reason": reason,
                "cause": out.FLAG_NAMES[cause],
                "learner": None if model is None else model.name,
                "variation": None if self._trial is None else self._trial.get("variation"),
            }
            self._emit(EVENT_PREDICTION_DISABLED, host_ns, fields)
            self._note(host_ns, {"state": "disabled", **fields})
        return out.FLAG_DISABLED | cause

    def _publish(
        self, model: _Model | None, sample: InteractionSample, tau: np.ndarray, flags: int, t_start: int
    ) -> None:
        seq = self.sequence
        self.sequence = seq + 1
        if self.udp is not None:
            datagram = out.encode_datagram(seq, sample.t_ns, clock.monotonic_ns(), tau, flags)
            self.udp.send(datagram)
            sent = self.timer() - t_start
            self.last_sent_timer_ns = t_start + sent
            self._send_ns[self._n_send % _LATENCY_WINDOW] = sent
            self._n_send += 1
        self.last = (sample.t_ns, tau, flags)
        if model is not None and self.recording is not None:
            self.recording.write_prediction(model.name, sample.t_ns, tau, out.flag_names(flags))
        if self.lsl is not None:
            self.lsl.push_interaction(sample.q, sample.qdot, sample.tau, sample.t_ns)
            if model is not None:
                self.lsl.push_prediction(model.name, tau, flags, sample.t_ns)

    def on_diagnostics(self, host_ns: int, diagnostics: dict[str, Any]) -> None:
        if self._model is not None:
            self._note(host_ns, self.counters(), periodic=True)

    def close(self) -> None:
        if self.udp is not None:
            self.udp.close()
        if self.lsl is not None:
            self.lsl.close()

    # -- reporting ---------------------------------------------------------------------------------
    def _emit(self, kind: str, host_ns: int, fields: dict[str, Any]) -> None:
        if self.recording is not None:
            self.recording.write_event(kind, host_ns, **fields)
        if self.lsl is not None:
            self.lsl.push_event(kind, host_ns, fields)

    def _note(self, host_ns: int, entry: dict[str, Any], periodic: bool = False) -> None:
        record = {"prediction": entry}
        if self.recording is not None:
            self.recording.write_diagnostics(host_ns, record)
        if self.report is not None and not periodic:
            self.report(host_ns, record)

    @property
    def state(self) -> str:
        """no_model | disabled | idle | no_frames | predicting."""
        model = self._model
        if model is None:
            return "no_model"
        if self._disabled is not None:
            return "disabled"
        if self._trial is None:
            return "idle"
        return "predicting" if model.reproducer is not None else "no_frames"

    @property
    def disabled_reason(self) -> str | None:
        return self._disabled

    def latencies_us(self) -> dict[str, dict[str, float]]:
        """p50/p99/max of the last steps and of tick → datagram sent (real µs)."""
        result = {}
        rings = (("step_us", self._step_ns, self._n_step), ("tick_to_send_us", self._send_ns, self._n_send))
        for key, ring, n in rings:
            values = ring[: min(n, _LATENCY_WINDOW)] / 1e3
            if values.size:
                result[key] = {
                    "p50": round(float(np.percentile(values, 50)), 1),
                    "p99": round(float(np.percentile(values, 99)), 1),
                    "max": round(float(values.max()), 1),
                }
        return result

    def counters(self) -> dict[str, Any]:
        model = self._model
        counters: dict[str, Any] = {
            "state": self.state,
            "learner": None if model is None else model.name,
            "model": None if model is None else model.path,
            "conditioned_on": None if model is None else model.conditioned_on,
            "disabled_reason": self._disabled,
            "ticks": self.ticks,
            "predicted": self.predicted,
            "clamped": self.clamped,
            "rate_limited": self.rate_limited,
            "rate_limit_nm_per_s": self.rate_limit_nm_per_s,
            "safety_stops": self.trips,
            "overruns": self.overruns,
            "sequence": self.sequence,
            **self.latencies_us(),
        }
        if self.udp is not None:
            counters["udp"] = self.udp.counters()
        return counters

    def status(self) -> dict[str, Any]:
        """What `status` replies about prediction."""
        return self.counters()


def install_predictor(
    daemon: Daemon,
    model: str | Path | None = None,
    frames: Any = None,
    *,
    udp: bool = True,
    lsl: bool = False,
    overrun_tolerance: int = 0,
) -> Predictor:
    """Plug a Predictor into a daq.daemon.Daemon (its config.prediction, its recorder); load `model` if given.

    What ``rhhi daq run --model FILE`` does; raises PredictionError (a DaqError: exit status 2) for a bad model.
    """
    lsl_config = daemon.config.outputs.lsl
    outlets: bool | out.LslOutlets = False
    if lsl or lsl_config.enabled:  # --lsl, or [outputs.lsl] enabled = true
        outlets = out.LslOutlets(source_id=lsl_config.source_id, rate_hz=daemon.config.processing.rate_hz)
    predictor = Predictor(
        daemon.config.prediction, recorder=daemon.recorder, udp=udp, lsl=outlets, overrun_tolerance=overrun_tolerance
    )
    if model is not None:
        try:
            predictor.load(model, frames)
        except PredictionError:
            predictor.close()
            raise
    daemon.set_predictor(predictor)
    return predictor


def predictions_for_trial(
    learner: Learner, frames: TaskFrames, q: np.ndarray, qdot: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(on-line, batch) τ̂ (N, 10) of `learner` conditioned on `frames` over one trial's q, qdot (N, 10).

    On-line: a fresh reproducer's `step` sample by sample; batch: `predict` over
    the trial. What the daemon computes on-line should equal the batch.
    """
    reproducer = learner.reproduce(frames)
    reproducer.reset()
    online = np.array([reproducer.step(q[i], qdot[i]) for i in range(q.shape[0])]).reshape(-1, N_JOINTS)
    batch = learner.reproduce(frames).predict(q, qdot)
    return online, np.asarray(batch)


__all__ = [
    "CommandFrames",
    "Predictor",
    "install_predictor",
    "parse_frames",
    "predictions_for_trial",
]
