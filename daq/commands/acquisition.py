"""`rhhi daq run` (the lab PC daemon, or a whole simulated session) and `rhhi daq ctl` (its control client)."""

from __future__ import annotations

import argparse
import functools
import json
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from daq import cli_values
from daq.errors import ControlError, DaqError

if TYPE_CHECKING:
    from daq.calibration_file import Calibration
    from daq.config import LabConfig
    from daq.daemon import Daemon

TASKS = ("reach_cup", "spoon_transport", "jug_pour")  # the task names sessions record (session.start task=)


class DaemonExtension(Protocol):
    """What the console script plugs into `rhhi daq run` from rooms daq does not know (on-line prediction).

    ``add_arguments`` adds its flags to the run parser; ``prepare`` sets the daemon up before it starts
    (e.g. ``daemon.set_predictor(...)``) and raises a DaqError for bad input.
    """

    def add_arguments(self, parser: argparse.ArgumentParser) -> None: ...

    def prepare(self, daemon: Daemon, args: argparse.Namespace) -> None: ...


def register(subparsers: argparse._SubParsersAction, extensions: Sequence[DaemonExtension] = ()) -> None:
    parser = subparsers.add_parser(
        "daq",
        help="the lab PC daemon (run) and its control client (ctl)",
        description="Run the acquisition daemon or send it control commands.",
    )
    actions = parser.add_subparsers(dest="daq_command", metavar="ACTION")
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])

    run = actions.add_parser(
        "run",
        help="run the daemon (or, with --simulate, a whole simulated session)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Start the lab PC daemon: identify the three RFT80 sensors (CAN), the Xsens trackers (Xbus)\n"
            "and the MVN stream (UDP), put every stream on one host clock and a 100 Hz grid, compute\n"
            "q, q-dot and the therapist's joint torques on-line, and record each session (between\n"
            "session.start and session.stop) to one MCAP file. It is driven through its control socket\n"
            "(`rhhi daq ctl ...`; protocol in docs/daemon.md) and stops on SIGINT/SIGTERM or `shutdown`,\n"
            "closing an open session file cleanly.\n\n"
            "With --simulate, the hw_sim devices play one pair's scripted session in their own process\n"
            "(CAN over python-can's udp_multicast in a private network namespace; where none can be made,\n"
            "or with --in-process, in this process on a virtual CAN bus) through the real transports\n"
            "(pseudo-terminals, loopback UDP), the script\n"
            "drives the daemon through its control socket (bias captures, trials, task-point marks),\n"
            "and the run ends with a recorded session you can open in Foxglove or read_session()."
        ),
        epilog=(
            "examples:\n"
            "  rhhi daq run --simulate --duration 60 --speed 2 --sensor-rate 100 --out recordings\n"
            "  rhhi daq run --config lab.toml --calibration calibration.toml --out /data/sessions\n"
            "  rhhi daq ctl status"
        ),
    )
    run.add_argument(
        "--config",
        metavar="FILE",
        help="lab configuration TOML, required unless --simulate (`rhhi config init` writes one; with "
        "--simulate the default is the embedded simulated lab)",
    )
    run.add_argument(
        "--calibration",
        metavar="FILE",
        help="calibration file (default: the config's calibration.file; absent = no calibration)",
    )
    run.add_argument(
        "--out", metavar="DIR", help="directory for session files (default: the config's recording.directory)"
    )
    run.add_argument(
        "--allow-missing",
        action="store_true",
        help="start even if a device does not answer (a warning, and a gap in its stream)",
    )
    run.add_argument("--socket", metavar="PATH", help="control socket path (default: the config's control.socket_path)")
    run.add_argument(
        "--live",
        metavar="[HOST:]PORT",
        help="also serve the stream over the Foxglove WebSocket protocol (open ws://HOST:PORT in the Foxglove "
        "app): the recording's channels and schemas, with or without a session open; HOST defaults to "
        "127.0.0.1 (this machine only; 0.0.0.0 for the lab network). Needs the `live` extra (foxglove-sdk)",
    )
    for extension in extensions:
        extension.add_arguments(run)
    sim = run.add_argument_group("simulation (--simulate)")
    sim.add_argument("--simulate", action="store_true", help="play a scripted session on simulated hardware")
    sim.add_argument(
        "--duration",
        type=cli_values.positive_seconds,
        metavar="S",
        help="cut the scripted session after S simulated seconds; only trials that finish inside are "
        "played (the first ends ~14.5 s in; default: the whole session, ~4 min)",
    )
    sim.add_argument(
        "--speed",
        type=cli_values.speed_factor,
        default=1.0,
        metavar="X",
        help="simulated seconds per real second (default 1). The simulators share this process, "
        "and every x of speed multiplies the data rates: at the config's 500 Hz sensors stay "
        "near 1; with --sensor-rate 100, about 2 on a shared 2-core host",
    )
    sim.add_argument(
        "--sensor-rate",
        type=int,
        metavar="HZ",
        help="the simulated RFT80s' output rate instead of the config's (10, 20, 50, 100, 200, 333, "
        "500 or 1000; the 100 Hz grid needs no more than 100)",
    )
    sim.add_argument("--seed", type=cli_values.seed, default=0, metavar="N", help="cohort seed (default 0)")
    sim.add_argument(
        "--pair",
        type=cli_values.integer(1, 10_000, "a 1-based pair number"),
        default=1,
        metavar="N",
        help="therapist-patient pair, 1-based (default 1)",
    )
    sim.add_argument(
        "--task", choices=TASKS, default="reach_cup", help="the pair's task, as sessions name it (default reach_cup)"
    )
    sim.add_argument("--no-progress", action="store_true", help="no progress bar")
    sim.add_argument(
        "--in-process",
        action="store_true",
        help="run the simulators in this process (one GIL with the daemon, on a python-can virtual bus, "
        "on this host's network) instead of their own process in a private network namespace",
    )
    run.set_defaults(func=functools.partial(_run, extensions=tuple(extensions)))

    ctl = actions.add_parser(
        "ctl",
        help="send one command to the running daemon and print its JSON reply",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Send one control command to the daemon's Unix socket and print the JSON reply.\n"
            'Parameters are key=value, typed by the command: text as typed (pair=3 is the pair "3"),\n'
            "integers, numbers, or a JSON object (subject={...}). Exit status 2 on an error reply.\n\n"
            "commands: status, session.start pair= persona= task= [subject={...}] [notes=],\n"
            "  trial.start variation= repetition=, mark task_point=, trial.stop,\n"
            "  bias.capture [seconds=5] [variation=], session.stop, model.load path=, model.unload,\n"
            "  prediction.enable, shutdown"
        ),
        epilog=(
            "examples:\n"
            "  rhhi daq ctl status\n"
            "  rhhi daq ctl session.start pair=3 persona=P1 task=reach_cup\n"
            "  rhhi daq ctl bias.capture variation=V1 seconds=5\n"
            "  rhhi daq ctl trial.start variation=V1 repetition=1\n"
            "  rhhi daq ctl mark task_point=0"
        ),
    )
    ctl.add_argument("command", metavar="COMMAND", help="the command name (see above)")
    ctl.add_argument("params", nargs="*", metavar="key=value", help="its parameters")
    ctl.add_argument("--config", metavar="FILE", help="lab configuration TOML (for its control.socket_path)")
    ctl.add_argument("--socket", metavar="PATH", help="control socket path (overrides the config)")
    ctl.add_argument(
        "--timeout",
        type=cli_values.number(0.0, 86_400.0, low_open=True, what="a number of seconds"),
        default=30.0,
        metavar="S",
        help="reply timeout (default 30 s)",
    )
    ctl.set_defaults(func=_ctl)


# -------------------------------------------------------------------------------------------- ctl
def parse_params(items: list[str], command: str | None = None) -> dict[str, Any]:
    """key=value strings → request fields, typed by the command's schema (daq.control.COMMANDS).

    A text field stays the text as typed (`pair=3` is the pair named "3"), an integer field must be an
    integer, a number field a finite number, an object field a JSON object. Keys the command does not
    have are refused here with the ones it has; for an unknown command values are read as JSON where they
    parse (the daemon then names the commands it knows).
    """
    import math

    from daq.control import COMMANDS

    fields = COMMANDS.get(command or "")
    params: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ControlError(f"parameter {item!r}: expected key=value")
        if key in params:
            raise ControlError(f"parameter {key!r}: given twice")
        if fields is None:
            try:
                params[key] = json.loads(text)
            except ValueError:
                params[key] = text
            continue
        if key not in fields:
            allowed = ", ".join(fields) or "none"
            raise ControlError(f"{command}: unknown parameter {key!r}; expected {allowed}")
        types = fields[key][0]
        if types == (str,):
            params[key] = text
        elif types == (int,):
            try:
                params[key] = int(text, 10)
            except ValueError:
                raise ControlError(f"{command}: {key}: expected an integer, got {text!r}") from None
        elif float in types:
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise ControlError(f"{command}: {key}: expected a finite number, got {text!r}")
            params[key] = int(value) if value.is_integer() and "." not in text else value
        else:  # an object: JSON
            try:
                value = json.loads(text)
            except (ValueError, RecursionError):
                value = None
            if not isinstance(value, dict):
                raise ControlError(f'{command}: {key}: expected a JSON object such as {{"height_m": 1.7}}')
            params[key] = value
    return params


def _socket_path(args: argparse.Namespace) -> str:
    if args.socket:
        return args.socket
    from daq.config import load_config

    return str(load_config(args.config).control.socket_path)


def _ctl(args: argparse.Namespace) -> int:
    from daq.control import ControlClient

    params = parse_params(args.params, args.command)
    with ControlClient(_socket_path(args), timeout_s=args.timeout) as client:
        reply = client.request(args.command, **params)
    print(json.dumps(reply, indent=2, default=str))
    return 0 if reply.get("ok") else 2


# -------------------------------------------------------------------------------------------- run
def _run(args: argparse.Namespace, extensions: Sequence[DaemonExtension] = ()) -> int:
    import dataclasses
    import signal
    from pathlib import Path

    from daq.calibration_file import load_calibration
    from daq.config import load_lab_config

    if not args.simulate:
        for flag in ("duration", "sensor_rate"):
            if getattr(args, flag) is not None:
                raise DaqError(f"--{flag.replace('_', '-')}: only with --simulate")
    config = load_lab_config(args.config, args.simulate, "rhhi daq run")
    if args.socket:
        config = dataclasses.replace(config, control=dataclasses.replace(config.control, socket_path=Path(args.socket)))
    if args.sensor_rate is not None:
        from daq.devices.rft80_codec import OUTPUT_RATES_HZ

        rates = sorted({int(r) for r in OUTPUT_RATES_HZ.values()})
        if args.sensor_rate not in rates:
            raise DaqError(f"--sensor-rate: expected one of the RFT80's rates {rates} Hz, got {args.sensor_rate}")
        config = dataclasses.replace(
            config, sensors=tuple(dataclasses.replace(s, output_rate_hz=args.sensor_rate) for s in config.sensors)
        )
    if args.duration is not None and not args.duration > 0:
        raise DaqError(f"--duration: expected a number of seconds > 0, got {args.duration}")
    if not args.speed > 0:
        raise DaqError(f"--speed: expected a factor > 0, got {args.speed}")
    if args.live:
        from daq.recording.live import parse_address

        parse_address(args.live)  # a bad address stops here, before any device is opened
    calibration_path = Path(args.calibration) if args.calibration else config.calibration.file
    calibration = load_calibration(calibration_path, missing_ok=not args.calibration)
    out_dir = Path(args.out) if args.out else config.recording.directory
    if out_dir.exists() and not out_dir.is_dir():
        raise DaqError(f"--out: {out_dir}: expected a directory for the session files, got a file")
    from daq.control import check_socket_target

    check_socket_target(config.control.socket_path)  # before any device is opened

    stop_reason: list[str] = []
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        if args.simulate:
            return _run_simulated(args, config, calibration, out_dir, stop_reason, extensions)
        from daq.daemon import Daemon

        daemon = Daemon(
            config, calibration, out_dir, allow_missing=args.allow_missing, calibration_path=calibration_path
        )
        _serve_live(daemon, args)
        _prepare(daemon, args, extensions)
        _install_stop(daemon, stop_reason)
        daemon.start()
        try:
            print(
                f"rhhi daq: running; control socket {daemon.control.path if daemon.control else ''} "
                "(try `rhhi daq ctl status`); "
                f"sessions go to {out_dir}/",
                file=sys.stderr,
                flush=True,
            )
            daemon.wait()
        finally:
            result = daemon.stop(reason=stop_reason[0] if stop_reason else "shutdown")
        if result and result.get("path"):
            _print_done(result)
        print(f"acquisition: {daemon.diagnostics.ticks} ticks processed at {config.processing.rate_hz:g} Hz")
        return _exit_status(daemon, result, 0)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _run_simulated(
    args: argparse.Namespace,
    config: LabConfig,
    calibration: Calibration,
    out_dir: Path,
    stop_reason: list[str],
    extensions: Sequence[DaemonExtension],
) -> int:
    from daq import clock
    from daq.daemon import Daemon
    from daq.hardware import load_provider

    lab_class = load_provider("lab")
    own = {"own_process": True} if own_process(args, lab_class) else {}
    lab = lab_class(
        config, speed=args.speed, seed=args.seed, pair=args.pair, task=args.task, duration_s=args.duration, **own
    )
    sim_config = lab.start()
    if own:
        print(
            f"rhhi daq: the simulated lab runs in its own process (CAN: {sim_config.can.interface} "
            f"{sim_config.can.channel} in a private network namespace); the daemon alone in this one",
            file=sys.stderr,
            flush=True,
        )
    result = None
    try:
        for sensor, (mass, com) in lab.cuff_gravity().items():
            if calibration.cuff_mass_kg(sensor) == 0.0:  # the simulator's cuffs, unless calibrated
                calibration = calibration.with_gravity(sensor, mass, com, [0.0] * 6, method="simulated cuff (hw_sim)")
        with clock.installed(lab.clock.monotonic_ns, lab.clock.sleep, lab.clock.speed):
            daemon = Daemon(
                sim_config,
                calibration,
                out_dir,
                allow_missing=args.allow_missing,
                ground_truth=getattr(lab, "ground_truth_tau", None),
                simulated=True,
            )
            _serve_live(daemon, args)
            _prepare(daemon, args, extensions)
            _install_stop(daemon, stop_reason)
            daemon.start()
            try:
                result = run_script(daemon, lab, sim_config.control.socket_path, progress=not args.no_progress)
            finally:
                final = daemon.stop(reason=stop_reason[0] if stop_reason else "shutdown")
        result = result or final
    finally:
        lab.stop()
    if result and result.get("path"):
        _print_done(result)
    print(f"acquisition: {daemon.diagnostics.ticks} ticks processed at {sim_config.processing.rate_hz:g} Hz")
    if stop_reason:
        return _exit_status(daemon, result, 130 if stop_reason[0] == "SIGINT" else 143)
    return _exit_status(daemon, result, 0)


def _exit_status(daemon: Daemon, result: dict[str, Any] | None, status: int) -> int:
    """1 when data was lost (recording stopped early) or a thread of the daemon died, else `status`."""
    failed = False
    if result and result.get("recording_error"):
        print(f"rhhi daq: error: the session was not fully recorded: {result['recording_error']}", file=sys.stderr)
        failed = True
    for death in daemon.faults:
        print(f"rhhi daq: error: thread {death['thread']} died: {death['error']}", file=sys.stderr)
        failed = True
    return 1 if failed and status == 0 else status


def _serve_live(daemon: Daemon, args: argparse.Namespace) -> None:
    """--live [HOST:]PORT: the daemon's recorder mirrors every write to a Foxglove WebSocket server."""
    if not getattr(args, "live", None):
        return
    from daq.recording.live import parse_address, serve

    host, port = parse_address(args.live)
    try:
        server = serve(daemon, host, port)
    except BaseException:
        daemon.stop()
        raise
    print(
        f"rhhi daq: live on ws://{host}:{server.port} (Foxglove: Open connection > Foxglove WebSocket)", file=sys.stderr
    )


def own_process(args: argparse.Namespace, provider: Any) -> bool:
    """Whether the simulators go to their own process: the default where the provider can and a private network
    namespace can be made for their CAN bus (daq.netns); otherwise says why and returns False (this process)."""
    import inspect

    from daq import netns

    if getattr(args, "in_process", False):
        return False
    try:
        supported = "own_process" in inspect.signature(provider).parameters
    except (TypeError, ValueError):
        supported = False
    if not supported:
        return False
    why = netns.unavailable_reason()
    if why is None:
        return True
    print(
        f"rhhi: warning: the simulated lab runs in this process on a virtual CAN bus ({why}); "
        "its threads share the daemon's GIL and CPU figures",
        file=sys.stderr,
        flush=True,
    )
    return False


def _prepare(daemon: Daemon, args: argparse.Namespace, extensions: Sequence[DaemonExtension]) -> None:
    """Let every extension set the daemon up; a refusal (a bad model file, say) stops it cleanly."""
    try:
        for extension in extensions:
            extension.prepare(daemon, args)
    except BaseException:
        daemon.stop()
        raise


def _install_stop(daemon: Any, stop_reason: list[str]) -> None:
    import signal

    def on_signal(signum: int, _frame: Any) -> None:
        stop_reason.append(signal.Signals(signum).name)
        daemon.request_stop()

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)


def run_script(
    daemon: Any, lab: Any, socket_path: Any, progress: bool = True, t0_s: float | None = None
) -> dict[str, Any] | None:
    """Play the lab's scripted operator steps through the control socket; the session.stop reply, if reached.

    t0_s: the clock time the lab's timeline starts (default: the provider's, just after now).
    """
    from daq.control import ControlClient

    steps = lab.script(t0_s)
    clock = lab.clock
    result = None
    bar = None
    done = threading.Event()
    if progress and steps:
        from tqdm import tqdm

        start, total = clock.now(), max(0.0, steps[-1].t_s - clock.now())
        bar = tqdm(
            total=round(total),
            unit="s",
            desc="simulated session",
            file=sys.stderr,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s{postfix}",
        )

        def advance() -> None:  # its own thread: a bias capture holds the script for seconds
            while not done.wait(0.25):
                bar.n = min(bar.total, round(clock.now() - start))
                bar.refresh()

        threading.Thread(target=advance, name="rhhi-progress", daemon=True).start()
    try:
        with ControlClient(socket_path, timeout_s=60.0) as client:
            for step in steps:
                while clock.now() < step.t_s and not daemon.stop_requested:
                    clock.sleep(min(0.1 * clock.speed, step.t_s - clock.now()))
                if daemon.stop_requested:
                    break
                if bar is not None:
                    bar.set_postfix_str(f", {step.cmd}")
                reply = client.request(step.cmd, **step.params)
                if not reply.get("ok"):
                    print(f"rhhi daq: {step.cmd} refused: {reply.get('error')}", file=sys.stderr, flush=True)
                if step.cmd == "session.stop" and reply.get("ok"):
                    result = reply
    finally:
        done.set()
        if bar is not None:
            bar.close()
    return result


def _print_done(result: dict[str, Any]) -> None:
    path = result["path"]
    counts = result.get("messages") or {}
    print(f"\nsession recorded: {path}")
    if counts:
        print("  " + ", ".join(f"{topic} {n}" for topic, n in sorted(counts.items())))
    if result.get("recording_error"):
        import os

        size = os.path.getsize(path) if os.path.exists(path) else 0
        name = os.path.basename(path)[:-5]
        print(f"  recording stopped early: {result['recording_error']}")
        print(f"  saved: {size} bytes in {path} (the messages above; the rest of the session is lost)")
        print(f"  recover it onto a disk with free space: rhhi recover {path} OTHER_DISK/{name}-recovered.mcap")
    print("open it in Foxglove: File > Open local file... (plot /interaction.tau, 3D panel on /tf)")
    print("read it back in Python:")
    print("  from daq.recording import read_session")
    print(f"  s = read_session({path!r}); s.trials[0].tau  # (N, 10) N·m")
