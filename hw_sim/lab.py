"""The simulated lab: one pair's scripted session played by the RFT80, Xbus and MVN simulators through real transports.

`SimulatedLab` is the hardware provider `rhhi daq run --simulate` loads by
name (entry point ``rhhi.simulators: lab``): daq never imports hw_sim. It
builds a pair's session with `hw_sim.cohort.build_session` (the same timeline
and ground truth as the cohort files: per variation a 5 s still bias capture,
then its repetitions with task points, 1 s rests between) and plays it on one
`SimClock`:

* three `SimulatedRft80` on a python-can ``virtual`` channel; each sensor's
  load is the cuff wrench (interaction + cuff weight + the variation's drifting
  bias, hw_sim.wrenches) interpolated to the sensor's own sampling instant,
  plus fresh white sensor noise per sample;
* three `SimulatedXbusTracker` on pseudo-terminals, their orientations the
  body model's sensor frames (``body.sensor_poses``);
* one `MvnStreamer` on loopback UDP (a free port), joint angles and segment
  orientations from ``daq.body.mvn_joint_angles_from_q`` / ``mvn_segments_from_q``.

`hold_pose({sensor: R world<-sensor})` is a static-pose mode for the cuff
gravity calibration (`rhhi calibrate gravity --simulate`): while held, each
tracker reports that orientation and each sensor reads only its cuff's weight
plus its constant zero offset and noise (no interaction, no drifting bias);
`hold_pose(None)` resumes the scenario.

`script()` fixes the timeline's origin on the clock and returns the operator's
steps (session.start, bias.capture at the start of each still window,
trial.start / mark / trial.stop, session.stop); `ground_truth_tau(t_ns)` is
the therapist's true torque at a host time.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import socket
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from daq.config import CanConfig
from daq.events import (
    EVENT_BIAS_CAPTURE,
    EVENT_MARK,
    EVENT_SESSION_START,
    EVENT_SESSION_STOP,
    EVENT_TRIAL_START,
    EVENT_TRIAL_STOP,
)
from daq.rotations import matrix_to_quat, quaternion_slerp
from hw_sim import cohort
from hw_sim import scenario as sc
from hw_sim import wrenches as wr
from hw_sim.clock import SimClock
from hw_sim.errors import SimError

BIAS_MARGIN_S = 1.0  # of the cohort's still window, left for the bias.capture command to arrive
_CHANNELS = itertools.count(1)  # virtual CAN channel numbers of this process
TASK_ALIASES = {"cup": "P1", "spoon": "P2", "jug": "P3"}
LEAD_S = 0.5  # clock seconds between script() and the timeline's first sample


@dataclass(frozen=True)
class ScriptStep:
    """One operator action: send `cmd` with `params` at clock time `t_s` (s)."""

    t_s: float
    cmd: str
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class LabFaults:
    """Fault knobs per simulator: rft80 / xbus keyed by sensor / tracker name, mvn for the streamer."""

    rft80: Mapping[str, Any] = field(default_factory=dict)
    xbus: Mapping[str, Any] = field(default_factory=dict)
    mvn: Any = None

    def to_json(self) -> dict[str, Any]:
        """The faults as JSON values, for the simulators' own process (from_json reads them back)."""
        return {
            "rft80": {name: dataclasses.asdict(f) for name, f in self.rft80.items() if f is not None},
            "xbus": {name: dataclasses.asdict(f) for name, f in self.xbus.items() if f is not None},
            "mvn": None if self.mvn is None else dataclasses.asdict(self.mvn),
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> LabFaults:
        from hw_sim.faults import MvnFaults, Rft80Faults, XbusFaults

        try:
            return cls(
                rft80={name: Rft80Faults(**f) for name, f in data.get("rft80", {}).items()},
                xbus={name: XbusFaults(**f) for name, f in data.get("xbus", {}).items()},
                mvn=None if data.get("mvn") is None else MvnFaults(**data["mvn"]),
            )
        except (TypeError, AttributeError) as exc:
            raise SimError(f"LabFaults: not a fault description: {exc}") from None


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port on `host` that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _open_configured_bus(cfg: Any) -> Any:
    """The CAN bus a lab configuration names, for simulated sensors (SimError naming the file if it cannot open)."""
    import can

    from hw_sim.rft80 import open_udp_multicast_bus

    if cfg.can.interface == "udp_multicast":
        # the channel is the multicast group when it is an address, else the simulator's default group
        is_group = cfg.can.channel.count(".") == 3 or ":" in cfg.can.channel
        return open_udp_multicast_bus(cfg.can.channel) if is_group else open_udp_multicast_bus()
    if cfg.can.from_python_can:
        raise SimError(f"{cfg.source}: can: the simulated sensors need a [can] table naming their bus")
    try:
        extra = {"preserve_timestamps": True} if cfg.can.interface == "virtual" else {}
        return can.Bus(ignore_config=True, **{**cfg.can.bus_kwargs(), **extra})
    except (OSError, can.CanError, ValueError, TypeError) as exc:
        raise SimError(f"{cfg.source}: can: cannot open {cfg.can.describe()} ({exc})") from exc


class SimulatedLab:
    """The lab's hardware, simulated for one pair (1-based) and task (cup|spoon|jug or P1..P3).

    config: a daq.config.LabConfig (its sensors, trackers and rates are honoured).
    speed: clock seconds per real second. faults: a LabFaults (or a mapping with
    its fields). duration_s: cut the scripted session after this many clock
    seconds (its open trial and the session are then stopped), None for all of it.
    can_interface: "virtual" (the daemon in this process), "udp_multicast" (the daemon in
    another process of the same private network namespace: see hw_sim.rft80.open_udp_multicast_bus),
    or "config": serve the bus the configuration names (its [can] interface and channel; a daemon
    in another process reading the same file finds the sensors there).
    mvn_address: (host, port) to stream MVN to (default: a free loopback port, written into the
    returned configuration); mvn_rate_hz: 60, 100 or 240.
    subject: (height_m, mass_kg) of the patient instead of the pair's own (the body model of the
    session and of session.start). repeat: after the (cut) timeline's end, play it again from its
    start, endlessly (`rhhi sim run`); otherwise its last sample holds.
    """

    def __init__(
        self,
        config: Any,
        *,
        speed: float = 1.0,
        seed: int = 0,
        pair: int = 1,
        task: str = "cup",
        faults: LabFaults | Mapping[str, Any] | None = None,
        duration_s: float | None = None,
        can_interface: str = "virtual",
        mvn_address: tuple[str, int] | None = None,
        mvn_rate_hz: int = 100,
        subject: tuple[float, float] | None = None,
        repeat: bool = False,
        own_process: bool = False,
        real0_ns: int | None = None,
    ) -> None:
        if own_process:
            can_interface = "udp_multicast"
        self.own_process = bool(own_process)
        self.enter_netns = False  # hw_sim.lab_process sets it: CAN in a new private network namespace
        self.can_group: str | None = None  # udp_multicast group (default hw_sim.rft80.UDP_MULTICAST_CHANNEL)
        self._child: Any = None
        self._spec = {
            "speed": speed,
            "seed": seed,
            "pair": pair,
            "task": task,
            "duration_s": duration_s,
            "mvn_rate_hz": mvn_rate_hz,
            "subject": None if subject is None else [float(v) for v in subject],
            "repeat": repeat,
        }
        if can_interface not in ("virtual", "udp_multicast", "config"):
            raise SimError(
                f"SimulatedLab: can_interface: expected 'virtual', 'udp_multicast' or 'config', got {can_interface!r}"
            )
        if mvn_rate_hz not in (60, 100, 240):
            raise SimError(f"SimulatedLab: mvn_rate_hz: expected 60, 100 or 240, got {mvn_rate_hz!r}")
        self.can_interface = can_interface
        self.mvn_address = mvn_address
        self.mvn_rate_hz = int(mvn_rate_hz)
        self.repeat = bool(repeat)
        if duration_s is not None and not duration_s > 0:
            raise SimError(f"SimulatedLab: duration_s: expected > 0 s, got {duration_s!r}")
        self.config = config
        self.speed = float(speed)
        self.seed = int(seed)
        self.pair_index = int(pair)
        self.task = TASK_ALIASES.get(task, task)
        if faults is None:
            faults = LabFaults()
        elif not isinstance(faults, LabFaults):
            faults = LabFaults(**dict(faults))
        self.faults = faults
        self.duration_s = duration_s
        if own_process:  # the child first: it builds its session while this process builds its own
            self._spawn_child()
        self.pair = sc.make_pair(self.seed, self.pair_index)
        if subject is not None:
            height_m, mass_kg = (float(v) for v in subject)
            self.pair = dataclasses.replace(self.pair, height_m=height_m, mass_kg=mass_kg)
        self.spec = sc.task_spec(self.task)
        self.body = sc.patient_body(self.pair)
        self.session = cohort.build_session(self.pair, self.spec.persona, self.body)
        s = self.session
        r = s.readings
        # Only the part of the timeline that will be played (the MVN arrays are the costly part).
        n = s.t_s.shape[0]
        if duration_s is not None:
            n = min(n, int(duration_s / sc.DT_S) + 200)
        self._n = n
        self._load = (r.interaction + r.gravity + r.bias)[:n]  # (n, 3, 6) what the cuffs carry, before noise
        self._quats = matrix_to_quat(s.rotations[:n])  # (n, 3, 4)
        self._mvn_q, self._mvn_p, self._mvn_j = cohort.mvn_pose_arrays(self.body, s.q[:n])
        self._t0: float | None = None
        self._frame_index = {frame: i for i, frame in enumerate(wr.SENSOR_NAMES)}
        self._bus = None
        self.rft80_bus = None
        self.trackers: dict[str, Any] = {}
        self.mvn = None
        self._started = False
        self._lock = threading.Lock()
        # Static-pose mode (hold_pose): per frame the held load (6,) and quaternion (4,), None = the scenario.
        # Swapped as one tuple, so a reader thread never sees a load and an orientation of different poses.
        self._held: tuple[np.ndarray, np.ndarray] | None = None
        self._final_counts: dict[str, Any] = {}
        # Made last, so the clock reads ~0 once the lab exists (fault intervals are in clock time).
        self.clock = SimClock(speed=self.speed, real0_ns=real0_ns)

    # -- timeline ---------------------------------------------------------------------------------
    @property
    def t0(self) -> float | None:
        """Clock time (s) of the timeline's first sample, once script() fixed it."""
        return self._t0

    def _position(self, t: float) -> float:
        """Fractional sample index of clock time t (held at the ends; sample 0 until script())."""
        if self._t0 is None or t <= self._t0:
            return 0.0
        x = (t - self._t0) / sc.DT_S
        if self.repeat:
            return x % self._n  # the last sample holds for one tick, then the start again
        return min(x, self._n - 1.0)

    def _interp(self, series: np.ndarray, t: float) -> np.ndarray:
        x = self._position(t)
        i = int(x)
        if i >= self._n - 1:
            return series[self._n - 1]
        u = x - i
        return series[i] + u * (series[i + 1] - series[i])

    def _slerp(self, quats: np.ndarray, t: float) -> np.ndarray:
        """The orientation at clock time t from quaternions (n, 4), as _interp does for vectors."""
        x = self._position(t)
        i = int(x)
        if i >= self._n - 1:
            return quats[self._n - 1].copy()
        return quaternion_slerp(quats[i], quats[i + 1], x - i)

    def _nearest(self, t: float) -> int:
        return int(round(self._position(t)))

    def _wrench_source(self, frame: int):
        rng = np.random.default_rng([self.seed, self.pair_index, 17, frame])
        noise_sd = self.session.model.noise_sd
        load = self._load[:, frame]

        def source(t: float) -> np.ndarray:
            held = self._held
            base = self._interp(load, t) if held is None else held[0][frame]
            return base + rng.normal(0.0, 1.0, 6) * noise_sd

        return source

    def _orientation_source(self, frame: int):
        quats = self._quats[:, frame]

        def source(t: float) -> np.ndarray:
            held = self._held
            if held is not None:
                return held[1][frame]
            return self._slerp(quats, t)

        return source

    def _pose_source(self, t: float):
        i = self._nearest(t)
        quats = {sid: v[i] for sid, v in self._mvn_q.items()}
        positions = {sid: v[i] for sid, v in self._mvn_p.items()}
        joints = {k: v[i] for k, v in self._mvn_j.items()}
        return quats, positions, joints

    # -- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> Any:
        """Start every simulator; returns the lab configuration rewritten to reach them."""
        from hw_sim.mvn_streamer import MvnStreamer
        from hw_sim.xbus_tracker import SimulatedXbusTracker

        with self._lock:
            if self._started:
                raise SimError("SimulatedLab: already started")
            self._started = True
        if self.own_process:
            return self._start_child()
        cfg = self.config
        trackers = []
        for k, t in enumerate(cfg.xsens.trackers):
            frame = self._frame_index[cfg.sensor(t.sensor).frame]
            sim = SimulatedXbusTracker(
                self._orientation_source(frame),
                clock=self.clock,
                faults=self.faults.xbus.get(t.name),
                device_id=0x0380_1230 + k,
                rate_hz=t.rate_hz,
            )
            sim.start()
            self.trackers[t.name] = sim
            trackers.append(dataclasses.replace(t, port=sim.port))
        host, port = self.mvn_address or ("127.0.0.1", free_udp_port())
        self.mvn = MvnStreamer(
            self._pose_source,
            host=host,
            port=int(port),
            rate_hz=self.mvn_rate_hz,
            clock=self.clock,
            faults=self.faults.mvn,
            character_id=cfg.xsens.mvn.character_id,
        )
        self.mvn.start()
        # CAN last: in a child process (hw_sim.lab_process) its bus goes to a private network namespace,
        # which this thread enters only now, so the MVN socket and the trackers stay on the host's
        interface, channel = self._start_can()
        return self._reaching(interface, channel, {t.name: t.port for t in trackers}, (host, int(port)))

    def _start_can(self) -> tuple[str, str]:
        """Open the CAN bus and start the simulated RFT80s on it; (interface, channel) for the daemon."""
        import can

        from hw_sim.rft80 import SimulatedRft80, SimulatedRft80Bus

        cfg = self.config
        interface = self.can_interface
        if interface == "udp_multicast":
            from hw_sim.rft80 import UDP_MULTICAST_CHANNEL, open_udp_multicast_bus

            channel = self.can_group or UDP_MULTICAST_CHANNEL
            if self.enter_netns:
                from daq import netns

                try:
                    netns.enter_new()
                except OSError as exc:
                    raise SimError(f"SimulatedLab: no private network namespace for CAN: {exc}") from exc
            self._bus = open_udp_multicast_bus(channel)
        elif interface == "config":
            interface, channel = cfg.can.interface, cfg.can.channel
            self._bus = _open_configured_bus(cfg)
        else:
            # unique per lab for the life of the process: id(self) is reused once a lab is collected, and a
            # daemon on a reused channel would hear an earlier lab that is still sending
            channel = f"rhhi-sim-{os.getpid()}-{next(_CHANNELS)}"
            # preserve_timestamps: the frames keep the simulators' sample times (the daemon's clock
            # base when the simulated clock is installed), as a timestamping CAN interface gives them
            self._bus = can.Bus(
                interface="virtual", channel=channel, receive_own_messages=False, preserve_timestamps=True
            )
        sensors = []
        for k, s in enumerate(cfg.sensors):
            sensors.append(
                SimulatedRft80(
                    None,
                    s.command_id,
                    s.tx1_id,
                    s.tx2_id,
                    wrench_source=self._wrench_source(self._frame_index[s.frame]),
                    clock=self.clock,
                    faults=self.faults.rft80.get(s.name),
                    serial=f"SIM{k + 1:05d}",
                    force_divider=s.force_divider,
                    torque_divider=s.torque_divider,
                )
            )
        self.rft80_bus = SimulatedRft80Bus(self._bus, sensors, self.clock)
        self.rft80_bus.start()
        return interface, channel

    def _reaching(self, interface: str, channel: str, ports: Mapping[str, str], mvn: tuple[str, int]) -> Any:
        """The configuration rewritten to reach the simulators: CAN channel, tracker ports, MVN address."""
        cfg = self.config
        trackers = tuple(dataclasses.replace(t, port=ports[t.name]) for t in cfg.xsens.trackers)
        return dataclasses.replace(
            cfg,
            name=f"{cfg.name} (simulated: pair {self.pair_index}, {self.spec.name})",
            can=(  # another interface: the file's python-can keywords were for its own
                dataclasses.replace(cfg.can, channel=channel)
                if interface == cfg.can.interface
                else CanConfig(interface=interface, channel=channel)
            ),
            xsens=dataclasses.replace(
                cfg.xsens, trackers=trackers, mvn=dataclasses.replace(cfg.xsens.mvn, host=mvn[0], port=int(mvn[1]))
            ),
            subject=dataclasses.replace(
                cfg.subject, height_m=float(self.pair.height_m), mass_kg=float(self.pair.mass_kg)
            ),
        )

    # -- the simulators in a child process (own_process) --------------------------------------------
    def _spawn_child(self) -> None:
        """Start the simulators' process now: it builds its session while this one builds its own."""
        import json
        import subprocess
        import sys

        from daq.config import config_to_toml

        # a group of its own: two labs of one host never hear each other, even in one namespace
        group = f"239.74.{int.from_bytes(os.urandom(1), 'big')}.{1 + int.from_bytes(os.urandom(1), 'big') % 254}"
        spec = {
            **self._spec,
            "config": config_to_toml(self.config),
            "can_group": group,
            "faults": self.faults.to_json(),  # timed on the clock both processes share (start sends its origin)
        }
        if self.mvn_address is not None:
            spec["mvn_address"] = list(self.mvn_address)
        self._child = subprocess.Popen(
            [sys.executable, "-m", "hw_sim.lab_process"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        assert self._child.stdin is not None
        self._child.stdin.write(json.dumps(spec) + "\n")
        self._child.stdin.flush()

    def _start_child(self) -> Any:
        """The child's answer once its simulators run: the configuration that reaches them."""
        from daq import netns

        try:
            self._ask(None)  # {"ready"}: its session is built too
            # the clock starts now, both sessions built, as in process once the lab is: faults are timed on it
            self.clock = SimClock(speed=self.speed)
            reply = self._ask(f"start {self.clock.real0_ns}")
        except SimError:
            self._stop_child()
            raise
        self.can_group = reply["channel"]
        netns.register(reply["channel"], reply["netns"])  # where the daemon's bus must open (daq.devices.rft80)
        return self._reaching("udp_multicast", reply["channel"], reply["ports"], (reply["mvn_host"], reply["mvn_port"]))

    def _ask(self, line: str | None) -> Any:
        """One request line to the child (None: none, only read), its one-line JSON reply (SimError if it is gone)."""
        import json

        child = self._child
        try:
            assert child.stdin is not None and child.stdout is not None
            if line is not None:
                child.stdin.write(line + "\n")
                child.stdin.flush()
            reply = child.stdout.readline()
        except (OSError, ValueError) as exc:
            reply = ""
            error = str(exc)
        else:
            error = "it exited"
        if not reply:
            raise SimError(f"SimulatedLab: the simulators' process (python -m hw_sim.lab_process) stopped: {error}")
        out = json.loads(reply)
        if isinstance(out, dict) and "error" in out:
            raise SimError(f"SimulatedLab: the simulators' process: {out['error']}")
        return out

    def _stop_child(self) -> None:
        """Stop the child's simulators; keep its final counts; never leave the process behind."""
        import subprocess

        from daq import netns

        child = self._child
        if self.can_group is not None:
            netns.unregister(self.can_group)
        try:
            if self.can_group is not None:  # it answered start(): its simulators run
                self._final_counts = dict(self._ask("stop"))
        except SimError:
            pass  # it is gone already: its counts are lost, nothing else is
        finally:
            self._child = None
            if child.stdin is not None:
                child.stdin.close()  # end of input: a child not started yet stops too
            try:
                child.wait(timeout=30)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
            if child.stdout is not None:
                child.stdout.close()

    def stop(self) -> None:
        """Stop every simulator and release the bus, ptys and socket (idempotent)."""
        if self._child is not None:
            self._stop_child()
            return
        if self.mvn is not None:
            self.mvn.close()
        for sim in self.trackers.values():
            sim.close()
        if self.rft80_bus is not None:
            self.rft80_bus.stop()
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def __enter__(self) -> SimulatedLab:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- what the operator does ------------------------------------------------------------------
    def start_timeline(self, t0: float | None = None) -> float:
        """Fix the clock time (s) of the timeline's first sample (default: LEAD_S from now); returns it."""
        self._t0 = self.clock.now() + LEAD_S if t0 is None else float(t0)
        if self._child is not None:
            self._ask(f"timeline {self._t0!r}")
        return self._t0

    def script(self, t0: float | None = None) -> list[ScriptStep]:
        """Fix the timeline's origin (default: LEAD_S from now) and return the operator's steps.

        Each step's params are a control request's fields. The still bias windows start
        BIAS_CAPTURE_S before the session's own bias.capture events; a capture that would
        not end before duration_s is left out.
        """
        t0_s = self.start_timeline(t0)
        s = self.session
        end = None if self.duration_s is None else self.duration_s
        n_bias = int(round(cohort.BIAS_CAPTURE_S * sc.RATE_HZ))
        steps: list[ScriptStep] = []
        in_trial = False
        stops = [float(s.t_s[i]) for i, kind, _ in s.events if kind == EVENT_TRIAL_STOP]
        trial_stop = None
        for index, kind, fields in s.events:
            t = float(s.t_s[index])
            if kind == EVENT_TRIAL_START:
                trial_stop = stops.pop(0)
            if end is not None and kind in (EVENT_TRIAL_START, EVENT_MARK, EVENT_TRIAL_STOP) and trial_stop >= end:
                continue  # a trial that would not finish inside duration_s is left out whole
            if kind == EVENT_BIAS_CAPTURE:
                t = float(s.t_s[index - n_bias + 1])
                if end is not None and t + cohort.BIAS_CAPTURE_S >= end:
                    continue
            if end is not None and t >= end and kind != EVENT_SESSION_START:
                continue
            if kind == EVENT_SESSION_START:
                params = {
                    "pair": str(self.pair_index),
                    "persona": self.spec.persona,
                    "task": self.spec.name,
                    "subject": {"height_m": float(self.pair.height_m), "mass_kg": float(self.pair.mass_kg)},
                    "notes": f"simulated session (hw_sim.lab, seed {self.seed})",
                }
            elif kind == EVENT_BIAS_CAPTURE:
                # the wearer holds still for the cohort's window; the capture asks for less, so a command that
                # reaches a busy daemon late still averages a still wearer (the capture starts when it arrives)
                params = {"variation": str(fields["variation"]), "seconds": float(fields["seconds"]) - BIAS_MARGIN_S}
            elif kind == EVENT_TRIAL_START:
                params = {"variation": str(fields["variation"]), "repetition": int(fields["repetition"])}
                in_trial = True
            elif kind == EVENT_MARK:
                params = {"task_point": int(fields["index"])}
            elif kind == EVENT_TRIAL_STOP:
                params = {}
                in_trial = False
            elif kind == EVENT_SESSION_STOP:
                params = {}
            else:
                continue
            steps.append(ScriptStep(t0_s + t, kind, params))
        steps.sort(key=lambda st: st.t_s)
        if end is not None:
            if in_trial:  # pragma: no cover - whole trials only; kept so the script always ends closed
                steps.append(ScriptStep(t0_s + end, EVENT_TRIAL_STOP, {}))
            if not steps or steps[-1].cmd != EVENT_SESSION_STOP:
                steps.append(ScriptStep(t0_s + end, EVENT_SESSION_STOP, {}))
        return steps

    @property
    def session_duration_s(self) -> float:
        """Clock seconds the (cut) scripted session lasts from t0."""
        full = float(self.session.t_s[-1])
        return full if self.duration_s is None else min(full, self.duration_s)

    # -- static poses (cuff gravity calibration) --------------------------------------------------
    def hold_pose(self, rotations: Mapping[str, np.ndarray] | None) -> None:
        """Rest every cuff, off the arm, in an orientation: {sensor name: (3, 3) world<-sensor}; None resumes.

        While held, tracker k reports rotations[its sensor] and sensor k reads its cuff's weight
        in that orientation (cuff_gravity()) plus its constant zero offset (the first variation's
        bias offset, without drift) plus the usual white noise. Every configured sensor must be given.
        """
        if self.own_process:
            raise SimError("SimulatedLab.hold_pose: static poses are played in this process only (own_process=False)")
        if rotations is None:
            self._held = None
            return
        names = [s.name for s in self.config.sensors]
        missing = [n for n in names if n not in rotations]
        unknown = sorted(set(rotations) - set(names))
        if missing or unknown:
            raise SimError(
                f"SimulatedLab.hold_pose: expected a rotation for each of {names}; missing {missing}, unknown {unknown}"
            )
        rot = np.tile(np.eye(3), (len(wr.SENSOR_NAMES), 1, 1))
        for s in self.config.sensors:
            r = np.asarray(rotations[s.name], dtype=np.float64)
            if r.shape != (3, 3) or not np.all(np.isfinite(r)) or not np.allclose(r @ r.T, np.eye(3), atol=1e-6):
                raise SimError(f"SimulatedLab.hold_pose: {s.name}: expected a (3, 3) rotation matrix, got {r!r}")
            rot[self._frame_index[s.frame]] = r
        weight = wr.cuff_gravity(rot[None], self.session.model.cuffs)[0]  # (3, 6) in each sensor frame
        offset = self.session.biases[0].offset  # (3, 6) the sensors' zero offsets
        quats = matrix_to_quat(rot)  # (3, 4)
        self._held = (weight + offset, quats)

    def held_offsets(self) -> dict[str, np.ndarray]:
        """{sensor name: (6,) N, N·m}: the constant zero offset each sensor reads on top of a held pose."""
        offset = self.session.biases[0].offset
        return {s.name: offset[self._frame_index[s.frame]].copy() for s in self.config.sensors}

    # -- ground truth ----------------------------------------------------------------------------
    def cuff_gravity(self) -> dict[str, tuple[float, np.ndarray]]:
        """{sensor name: (mass kg, centre of mass (3,) m in its sensor frame)} of the simulated cuffs."""
        cuffs = self.session.model.cuffs
        return {
            s.name: (cuffs[self._frame_index[s.frame]].mass_kg, np.array(cuffs[self._frame_index[s.frame]].com_m))
            for s in self.config.sensors
        }

    def ground_truth_tau(self, t_ns: int) -> np.ndarray | None:
        """The therapist's true joint torques (10,) N·m at host time t_ns (None before script())."""
        if self._t0 is None:
            return None
        return self._interp(self.session.tau_true[: self._n], t_ns * 1e-9)

    def truth(self) -> dict[str, np.ndarray]:
        """The timeline on the clock: t_ns (N,), q, qdot, tau_true (N, 10), noise_sd (6,) per sensor axis."""
        if self._t0 is None:
            raise SimError("SimulatedLab.truth: call script() first (it fixes the timeline on the clock)")
        s = self.session
        return {
            "t_ns": np.rint((self._t0 + s.t_s[: self._n]) * 1e9).astype(np.int64),
            "q": s.q[: self._n],
            "qdot": s.qdot[: self._n],
            "tau_true": s.tau_true[: self._n],
            "noise_sd": s.model.noise_sd,
        }

    def _child_counts(self) -> dict[str, Any]:
        return dict(self._ask("counts")) if self._child is not None else dict(self._final_counts)

    def _simulator_counts(self, rft: Any, imu: Any, mvn: Any) -> dict[str, int]:
        """One counter of each in-process simulator, by stream: rft(stats), imu(tracker), mvn(streamer)."""
        out: dict[str, int] = {}
        if self.rft80_bus is not None:
            for cfg_s, sim in zip(self.config.sensors, self.rft80_bus.sensors, strict=True):
                out[f"rft/{cfg_s.name}"] = rft(sim.stats)
        for name, tracker in self.trackers.items():
            out[f"imu/{name}"] = imu(tracker)
        if self.mvn is not None:
            out["mvn"] = mvn(self.mvn)
        return out

    def skipped_counts(self) -> dict[str, int]:
        """Samples each in-process simulator gave up because the host starved it (a real device samples on):
        rft/<sensor>, imu/<tracker>, mvn. The daemon sees them as lost samples."""
        if self.own_process:
            return dict(self._child_counts().get("skipped", {}))
        return self._simulator_counts(
            lambda st: st.missed_ticks, lambda tr: tr.packets_skipped, lambda m: m.samples_skipped
        )

    def sent_counts(self) -> dict[str, int]:
        """Samples each simulator has sent: rft/<sensor>, imu/<tracker>, mvn."""
        if self.own_process:
            return {k: v for k, v in self._child_counts().items() if k != "skipped"}
        return self._simulator_counts(lambda st: st.samples, lambda tr: tr.packets_sent, lambda m: m.samples_sent)
