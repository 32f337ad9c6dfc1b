"""The simulated-daemon harness: the daemon on the simulated lab's scripted session, in this process.

`run_simulated_daemon` plays the scripted session (pair PAIR, task TASK, seed SEED) through a
daq.daemon.Daemon on hw_sim's SimulatedLab under the lab's clock; `TickCapture` (a daemon consumer)
and `PredictionReceiver` (the robot controller's UDP side) observe it; `first_variation_end_s` and
`replay_duration_s` give how long to run for part of the session. `rhhi demo` and bench/ use it.
`own_process=True` runs the simulators in a child process instead (hw_sim.lab_process).
"""

from __future__ import annotations

import socket
import tempfile
import threading
from pathlib import Path
from typing import Any

# The scripted session the simulated lab plays: the cohort pair, its task and the cohort seed.
PAIR = 1
TASK = "cup"
SEED = 0
# The simulated lab and the daemon share one process (one GIL), and every × of clock speed multiplies
# the data rates: at the lab's 500 Hz sensors the pair keeps up only near ×1 on a shared 2-core host
# (at ×4 ticks lag by seconds, bias captures see no data and trials record empty). The 100 Hz grid
# needs no more than 100 Hz wrenches, and at 100 Hz the pair needs ~35 % of a core per × of speed.
SIM_SENSOR_RATE_HZ = 100
SIM_SPEED = 2.0
# With the simulators in their own process (own_process) the daemon has its GIL to itself; ×4 did not keep
# up at load 9-14 (4 of 24 trials usable), so the same ×2 until a quiet host shows more holds.
SIM_SPEED_OWN_PROCESS = 2.0


class TickCapture:
    """A daemon consumer keeping every tick's exact inputs (t_ns -> q, q̇), to recompute the batch prediction."""

    name = "demo-capture"

    def __init__(self) -> None:
        self.q: dict[int, Any] = {}
        self.qdot: dict[int, Any] = {}

    def attach(self, recording: Any) -> None:
        pass  # the daemon hands every consumer its recording (daq.consumers.Consumer.attach); unused here

    def on_raw(self, sample: Any) -> None:
        pass

    def on_interaction(self, sample: Any) -> None:
        self.q[sample.t_ns] = sample.q.copy()
        self.qdot[sample.t_ns] = sample.qdot.copy()

    def on_event(self, kind: str, host_ns: int, fields: dict[str, Any]) -> None:
        pass

    def on_diagnostics(self, host_ns: int, diagnostics: dict[str, Any]) -> None:
        pass

    def close(self) -> None:
        pass


class PredictionReceiver(threading.Thread):
    """The robot controller's side: decode every datagram arriving on a loopback port."""

    def __init__(self) -> None:
        super().__init__(name="demo-udp-receiver", daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = int(self.sock.getsockname()[1])
        self.datagrams: list[Any] = []
        self.bad = 0
        self._halt = threading.Event()

    def run(self) -> None:
        from daq.errors import ProtocolError
        from learners.online.output import decode_datagram

        while not self._halt.is_set():
            try:
                data = self.sock.recv(512)
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                self.datagrams.append(decode_datagram(data))
            except ProtocolError:
                self.bad += 1

    def close(self) -> None:
        self._halt.set()
        self.join(timeout=2)
        self.sock.close()


def run_simulated_daemon(
    out_dir: Path,
    speed: float,
    duration_s: float | None,
    *,
    progress: bool = True,
    before_script: Any = None,
    consumers: tuple = (),
    prediction_port: int | None = None,
    own_process: bool = False,
) -> tuple[dict[str, Any] | None, Any, Any]:
    """Play the simulated lab's scripted session through a daemon; returns (session.stop reply, daemon, lab).

    before_script(daemon, socket_path) runs once the daemon is up (e.g. to load a model). own_process: the
    simulators in their own process (CAN in a private network namespace, see daq.netns; check
    `daq.netns.unavailable_reason()` first), else in this one on a virtual bus.
    """
    import dataclasses

    from daq import clock
    from daq.calibration_file import NO_CALIBRATION
    from daq.commands.acquisition import run_script
    from daq.config import load_config
    from daq.daemon import Daemon
    from daq.hardware import load_provider

    config = load_config(None)
    config = dataclasses.replace(
        config, sensors=tuple(dataclasses.replace(s, output_rate_hz=SIM_SENSOR_RATE_HZ) for s in config.sensors)
    )
    sock_dir = Path(tempfile.mkdtemp(prefix="rhhi-demo-"))  # short and private: never another daemon's socket
    config = dataclasses.replace(config, control=dataclasses.replace(config.control, socket_path=sock_dir / "daq.sock"))
    if prediction_port is not None:
        config = dataclasses.replace(
            config, prediction=dataclasses.replace(config.prediction, host="127.0.0.1", port=prediction_port)
        )
    own = {"own_process": True} if own_process else {}
    lab = load_provider("lab")(config, speed=speed, seed=SEED, pair=PAIR, task=TASK, duration_s=duration_s, **own)
    sim_config = lab.start()
    calibration = NO_CALIBRATION
    for sensor, (mass, com) in lab.cuff_gravity().items():
        calibration = calibration.with_gravity(sensor, mass, com, [0.0] * 6, method="simulated cuff (hw_sim)")
    result = None
    daemon = None
    try:
        with clock.installed(lab.clock.monotonic_ns, lab.clock.sleep, lab.clock.speed):
            daemon = Daemon(
                sim_config,
                calibration,
                out_dir,
                consumers=consumers,
                ground_truth=getattr(lab, "ground_truth_tau", None),
                simulated=True,
            )
            daemon.start()
            try:
                if before_script is not None:
                    before_script(daemon, sim_config.control.socket_path)
                result = run_script(daemon, lab, sim_config.control.socket_path, progress=progress)
            finally:
                final = daemon.stop()
            result = result or final
    finally:
        lab.stop()
        for p in sock_dir.iterdir():
            p.unlink(missing_ok=True)
        sock_dir.rmdir()
    return result, daemon, lab


def first_variation_end_s() -> float:
    """Clock seconds from the scripted session's start to just after its first variation's last trial."""
    from hw_sim import cohort
    from hw_sim import scenario as sc

    pair = sc.make_pair(SEED, PAIR)
    session = cohort.build_session(pair, sc.task_spec("P1").persona, sc.patient_body(pair))
    stops = [index for index, kind, _ in session.events if kind == "trial.stop"]
    return float(session.t_s[stops[sc.REPETITIONS - 1]]) + 0.5


def replay_duration_s() -> tuple[float, int]:
    """Clock seconds from the scripted session's start to just after its first trial ends; that trial's ticks."""
    from hw_sim import cohort
    from hw_sim import scenario as sc

    pair = sc.make_pair(SEED, PAIR)
    spec = sc.task_spec("P1")
    session = cohort.build_session(pair, spec.persona, sc.patient_body(pair))
    start = next(index for index, kind, _ in session.events if kind == "trial.start")
    stop = next(index for index, kind, _ in session.events if kind == "trial.stop")
    return float(session.t_s[stop]) + 0.5, int(stop - start)
