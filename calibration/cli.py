"""`rhhi calibrate ...` subcommands: bias capture, cuff gravity identification, sensor set-up."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from calibration.errors import CalibrationError
from daq import cli_values
from daq.errors import DaqError

if TYPE_CHECKING:
    from calibration.acquire import LabStreams
    from calibration.stillness import StillnessThresholds
    from daq.config import LabConfig

# DaqError covers the config and calibration-file errors (daq.errors.ConfigError, CalibrationFileError).
USER_ERRORS: tuple[type[BaseException], ...] = (CalibrationError, DaqError)


def _can_id(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a CAN ID such as 0x64 or 100, got {text!r}") from None
    if not 1 <= value <= 255:
        raise argparse.ArgumentTypeError(f"expected a CAN ID 1-255 (0x01-0xFF), got {text!r}")
    return value


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not 0 < value <= 60:
        raise argparse.ArgumentTypeError(f"expected seconds in (0, 60], got {text!r}")
    return value


def _common(p: argparse.ArgumentParser, out: bool = True) -> None:
    p.add_argument(
        "--config",
        metavar="FILE",
        help="lab configuration file (required unless --simulate; `rhhi config init` writes one)",
    )
    if out:
        p.add_argument(
            "--out",
            metavar="FILE",
            help="calibration file to update (default: the lab configuration's [calibration] file)",
        )
    p.add_argument(
        "--simulate",
        action="store_true",
        help="run against simulated hardware in this process (the 'rhhi.simulators' provider), no lab needed",
    )
    p.add_argument("--simulator", default="lab", metavar="NAME", help="simulated-hardware provider name (default: lab)")
    p.add_argument("--seed", type=cli_values.seed, default=0, help="simulator seed (with --simulate)")


def _still(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--timeout",
        type=cli_values.number(0.0, 3600.0, low_open=True, what="a number of seconds"),
        default=60.0,
        help="seconds to wait for stillness (default: 60)",
    )
    p.add_argument(
        "--still-window",
        type=_positive,
        default=1.0,
        metavar="S",
        help="stillness is judged over windows of S seconds (default: 1)",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "calibrate",
        help="stationary bias capture, cuff gravity identification, sensor set-up",
        description="Calibration before and during a session: see docs/calibration.md for the order.",
    )
    steps = parser.add_subparsers(dest="calibrate_command", metavar="STEP")
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])

    bias = steps.add_parser(
        "bias",
        help="capture the stationary bias of every cuff for a variation",
        description=(
            "Wait until the wearer is still (live readout), average --seconds of the gravity-compensated "
            "wrench per sensor, and store it as --variation's bias in the calibration file. Refused when "
            "the wearer moved during the window. With --via-daemon the running daemon captures it instead, "
            "so the capture lands in the session recording."
        ),
    )
    _common(bias)
    bias.add_argument("--seconds", type=_positive, default=5.0, help="averaging window in seconds (default: 5)")
    bias.add_argument("--variation", metavar="NAME", help="variation the bias is for (required without --via-daemon)")
    bias.add_argument("--via-daemon", action="store_true", help="ask the running daemon (bias.capture on its socket)")
    _still(bias)
    bias.set_defaults(func=_bias)

    gravity = steps.add_parser(
        "gravity",
        help="identify each cuff's mass, centre of mass and offsets from static poses",
        description=(
            "Guide the operator through static poses of the cuffs (off the arm), wait for stillness at each, "
            "then solve the linear least-squares problem for mass, centre of mass and F/T offsets per cuff. "
            "Prints residuals and the condition number; refuses a pose set that does not excite every "
            "parameter and says which poses to add."
        ),
    )
    _common(gravity)
    gravity.add_argument(
        "--poses",
        type=cli_values.integer(what="a number of poses"),
        default=None,
        help="number of poses, 4-14 (default: 10)",
    )
    gravity.add_argument("--seconds", type=_positive, default=2.0, help="recording per pose in seconds (default: 2)")
    gravity.add_argument(
        "--non-interactive",
        action="store_true",
        help="do not wait for Enter at each pose (scripts; the poses must be held on time)",
    )
    gravity.add_argument(
        "--sensor", action="append", metavar="NAME", help="only store these sensors' cuffs (repeatable; default: all)"
    )
    _still(gravity)
    gravity.set_defaults(func=_gravity, simulator_needs=("hold_pose",))

    sensors = steps.add_parser(
        "sensors",
        help="check every RFT80: identity, rate, filter, overloads; set rate and filter from the config",
        description=(
            "For each configured sensor: model name, serial number, firmware, output rate, filter and "
            "overload counts; the rate and filter are set from the configuration (use --check-only to leave "
            "them). --readdress gives a new sensor, alone on the bus, its three CAN IDs."
        ),
    )
    _common(sensors, out=False)
    sensors.add_argument("--check-only", action="store_true", help="read only; do not set rate and filter")
    sensors.add_argument(
        "--readdress",
        nargs=4,
        type=_can_id,
        metavar=("OLD_CMD_ID", "NEW_CMD_ID", "NEW_TX1", "NEW_TX2"),
        help="re-address the one sensor on the bus answering OLD_CMD_ID (factory: 0x64); then power-cycle it",
    )
    sensors.set_defaults(func=_sensors)

    mvn = steps.add_parser(
        "mvn",
        help="estimate MVN's joint-angle signs and offsets from a recorded session; write them to the calibration file",
        description=(
            "Read SESSION.mcap's MVN stream (segment poses and joint angles both: MVN's Network Streamer sends "
            "'Position + Quaternion' and 'Joint Angles'), compare q from the joint angles with q from the segment "
            "poses for the shoulder, elbow and forearm, and store the sign (+1/-1) and zero offset (deg) per joint "
            "that make them agree in the calibration file's [mvn] table, which the daemon applies. The daemon "
            "makes the same comparison on-line (/diagnostics, `rhhi daq ctl status`, stderr warnings)."
        ),
    )
    mvn.add_argument("session", metavar="SESSION.mcap", help="a recorded session with MVN poses and joint angles")
    mvn.add_argument("--config", metavar="FILE", help="lab configuration (for its [calibration] file)")
    mvn.add_argument(
        "--out", metavar="FILE", help="calibration file to update (default: the configuration's [calibration] file)"
    )
    mvn.add_argument("--dry-run", action="store_true", help="print the estimate, write nothing")
    mvn.set_defaults(func=_mvn)


# ---------------------------------------------------------------- shared plumbing


@contextlib.contextmanager
def _hardware(args: argparse.Namespace) -> Iterator[tuple[LabConfig, Any]]:
    """(lab configuration that reaches the hardware, simulator or None) for the duration of a command."""
    from daq import clock
    from daq.config import load_lab_config

    config = load_lab_config(args.config, args.simulate, f"rhhi calibrate {args.calibrate_command}")
    if not args.simulate:
        yield config, None
        return
    from daq.hardware import load_provider

    provider = load_provider(args.simulator)
    for method in getattr(args, "simulator_needs", ()):
        if not callable(getattr(provider, method, None)):
            raise CalibrationError(
                f"calibrate {args.calibrate_command} --simulate: the simulator {args.simulator!r} has no "
                f"{method}() (a static-pose mode); it cannot hold the cuffs in the prompted poses"
            )
    sim = provider(config, speed=1.0, seed=args.seed)
    try:
        reached = sim.start()
        sim_clock = getattr(sim, "clock", None)
        if sim_clock is None:
            yield reached, sim
        else:
            with clock.installed(sim_clock.monotonic_ns, sim_clock.sleep, getattr(sim_clock, "speed", 1.0)):
                yield reached, sim
    finally:
        sim.stop()


def _thresholds(args: argparse.Namespace) -> StillnessThresholds:
    from calibration.stillness import StillnessThresholds

    return StillnessThresholds(window_s=args.still_window)


def _calibration_path(args: argparse.Namespace, config: LabConfig) -> Path:
    from daq.output import check_output

    # the file is read, extended and written back (daq.output.atomic_output): refuse a directory now
    return check_output(Path(args.out) if args.out else Path(config.calibration.file), force=True)


def _open_streams(config: LabConfig) -> LabStreams:
    from calibration.acquire import LabStreams

    streams = LabStreams(config)
    try:
        streams.open()
        streams.start_streaming()
        streams.wait_for_data()
    except BaseException:
        streams.close()
        raise
    return streams


# ---------------------------------------------------------------- handlers


def _bias(args: argparse.Namespace) -> int:
    if args.via_daemon:
        return _bias_via_daemon(args)
    if not args.variation:
        raise CalibrationError("calibrate bias: --variation: expected the variation the bias is for (e.g. V1)")
    from calibration.guided import Operator, capture_bias
    from daq.calibration_file import load_calibration, save_calibration
    from daq.processing import Compensation

    with _hardware(args) as (config, _sim):
        path = _calibration_path(args, config)
        cal = load_calibration(path, missing_ok=True)
        cal.check_sensors([s.name for s in config.sensors], str(path))
        streams = _open_streams(config)
        with streams:
            comp = Compensation.from_calibration(cal, streams.sensors, biases=False)
            if not any(comp.masses):
                print(
                    f"note: {path} has no cuff weights yet: the bias includes the cuffs' weight "
                    "(run `rhhi calibrate gravity` first)"
                )
            operator = Operator(interactive=False)
            capture = capture_bias(
                streams,
                operator,
                seconds=args.seconds,
                compensation=comp,
                still_timeout_s=args.timeout,
                thresholds=_thresholds(args),
            )
    for name, b in capture.by_sensor().items():
        print(f"{name}: bias F [{b[0]:.3f}, {b[1]:.3f}, {b[2]:.3f}] N  T [{b[3]:.4f}, {b[4]:.4f}, {b[5]:.4f}] N·m")
    save_calibration(capture.apply_to(cal, args.variation), path)
    print(f"wrote variation {args.variation}'s bias to {path} ({capture.n_samples} samples, {capture.seconds:g} s)")
    return 0


def _mvn(args: argparse.Namespace) -> int:
    from calibration.mvn import estimate_mvn_convention
    from daq.calibration_file import load_calibration, save_calibration
    from daq.config import load_config

    config = load_config(args.config)  # only its [calibration] file
    path = Path(args.out) if args.out else config.calibration.file
    cal = load_calibration(path, missing_ok=True)
    estimate = estimate_mvn_convention(args.session, None if cal.mvn is None else cal.mvn.table())
    print(f"{args.session}: {estimate.samples} MVN samples with segment poses and joint angles")
    for line in estimate.lines():
        print("  " + line)
    if args.dry_run:
        return 0
    save_calibration(
        cal.with_mvn(
            {**(cal.mvn.signs if cal.mvn else {}), **estimate.signs},
            {**(cal.mvn.offsets_deg if cal.mvn else {}), **estimate.offsets_deg},
            method=f"rhhi calibrate mvn {Path(args.session).name}, {estimate.samples} samples",
        ),
        path,
    )
    print(f"wrote MVN signs and offsets of {', '.join(estimate.signs)} to {path}")
    return 0


def _bias_via_daemon(args: argparse.Namespace) -> int:
    from daq.config import load_config
    from daq.control import ControlClient

    config = load_config(args.config)  # only its control socket
    params: dict[str, Any] = {"seconds": args.seconds}
    if args.variation:
        params["variation"] = args.variation
    with ControlClient(config.control.socket_path, timeout_s=args.seconds + args.timeout + 5.0) as client:
        reply = client.request("bias.capture", **params)
    if not reply.get("ok"):
        raise CalibrationError(f"daemon refused bias.capture: {reply.get('error', reply)}")
    shown = {k: v for k, v in reply.items() if k != "ok"}
    print(f"bias captured by the daemon: {shown}")
    return 0


def _gravity(args: argparse.Namespace) -> int:
    import numpy as np

    from calibration.gravity import DEFAULT_POSES, default_poses
    from calibration.guided import Operator, identify_gravity
    from daq.calibration_file import load_calibration, save_calibration

    poses = default_poses(DEFAULT_POSES if args.poses is None else args.poses)
    with _hardware(args) as (config, sim):
        names = [s.name for s in config.sensors]
        for name in args.sensor or []:
            if name not in names:
                raise CalibrationError(f"--sensor: expected one of {names}, got {name!r}")
        on_pose = None
        if sim is not None:
            hold = sim.hold_pose
            rng = np.random.default_rng(args.seed)

            def on_pose(pose: Any) -> None:
                hold({name: pose.rotation(rng.uniform(-np.pi, np.pi)) for name in names})

        path = _calibration_path(args, config)
        cal = load_calibration(path, missing_ok=True)
        cal.check_sensors([s.name for s in config.sensors], str(path))
        streams = _open_streams(config)
        with streams:
            fits = identify_gravity(
                streams,
                Operator(interactive=not args.non_interactive),
                poses,
                seconds_per_pose=args.seconds,
                still_timeout_s=args.timeout,
                on_pose=on_pose,
                thresholds=_thresholds(args),
            )
    for name in args.sensor or list(fits):
        print(fits[name].summary())
        cal = fits[name].apply_to(cal)
    save_calibration(cal, path)
    print(f"wrote cuff gravity of {', '.join(args.sensor or list(fits))} to {path}")
    return 0


def _sensors(args: argparse.Namespace) -> int:
    from calibration.sensors import check_sensors, readdress
    from daq.can_bus import open_lab_bus

    with _hardware(args) as (config, _sim):
        bus = open_lab_bus(config)
        try:
            if args.readdress:
                old, *new = args.readdress
                print(f"re-addressing the sensor on command ID 0x{old:02X}: it must be the only sensor on the bus")
                had = readdress(bus, old, tuple(new))
                print(
                    f"done: IDs {_hex(had)} -> {_hex(new)} after a power cycle. Power-cycle the sensor now "
                    "(unplug its cable for 2 s), then put command_id/tx1_id/tx2_id = "
                    f"{', '.join(f'0x{i:02X}' for i in new)} in its [[sensors]] table."
                )
                return 0
            reports, errors = check_sensors(bus, config, apply=not args.check_only)
        finally:
            bus.shutdown()
    for report in reports:
        print("\n".join(report.lines()))
    if errors:
        raise CalibrationError(f"{len(errors)} of {len(config.sensors)} sensors failed: " + " | ".join(errors))
    return 0


def _hex(ids: Any) -> str:
    return "/".join(f"0x{int(i):02X}" for i in ids)
