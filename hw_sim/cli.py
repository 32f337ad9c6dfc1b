"""`rhhi sim ...` subcommands: write the synthetic cohort, run the simulated lab hardware live."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from daq import cli_values
from hw_sim.errors import SimError

USER_ERRORS: tuple[type[BaseException], ...] = (SimError,)


def register(subparsers: argparse._SubParsersAction, calibrator: Any = None) -> None:
    """calibrator: the calibration procedures the cohort's sessions are calibrated with (hw_sim.measurement.
    Calibrator; the console script wires in calibration's own, rhhi.wiring.CalibrationProcedures)."""
    parser = subparsers.add_parser(
        "sim",
        help="simulated hardware and synthetic cohort",
        description="Simulated RFT80 / Xsens hardware and a synthetic therapist-patient cohort.",
    )
    actions = parser.add_subparsers(dest="sim_command", metavar="ACTION")
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])

    cohort = actions.add_parser(
        "cohort",
        help="write a synthetic cohort as session files (MCAP)",
        description=(
            "Generate a synthetic therapist-patient cohort with a known ground-truth torque "
            "policy and write it as session files in the daemon's MCAP format: one file per "
            "pair and task (pairNN_P#_<task>.mcap), the same topics and events as a recorded "
            "session plus the ground-truth torques on /ground_truth/tau. Deterministic: the "
            "same --seed gives the same cohort."
        ),
    )
    cohort.add_argument(
        "--pairs",
        type=cli_values.integer(1, 10_000, "a number of pairs"),
        default=14,
        help="number of therapist-patient pairs (default 14)",
    )
    cohort.add_argument("--seed", type=cli_values.seed, default=0, help="cohort seed (default 0)")
    cohort.add_argument("--out", required=True, help="output directory (created if missing)")
    cohort.add_argument(
        "--tasks",
        nargs="+",
        default=["P1", "P2", "P3"],
        metavar="TASK",
        help="personas/tasks to generate: P1 (reach_cup), P2 (spoon_transport), P3 (jug_pour); default all",
    )
    cohort.add_argument(
        "--jobs",
        type=cli_values.integer(1, 64, "a number of workers"),
        default=None,
        help="worker processes, one session file each at a time (default: CPU count, at most 4)",
    )
    cohort.add_argument("--no-progress", action="store_true", help="do not show the progress bar")
    cohort.add_argument("--force", action="store_true", help="overwrite session files already in --out")
    cohort.set_defaults(func=_run_cohort, calibrator=calibrator)

    run = actions.add_parser(
        "run",
        help="run the simulated hardware of a lab configuration live",
        description=(
            "Run the simulated hardware of a lab configuration for a daemon in another process: "
            "three RFT80 sensors on the configured CAN bus (use interface udp_multicast across "
            "processes, only inside a private network namespace: unshare -n, ip link set lo up, "
            "ip route add 224.0.0.0/4 dev lo), one Xsens tracker per configured tracker on a "
            "pseudo-terminal (their paths are printed, and written to --ports-json), and the MVN "
            "stream to the configured UDP address. The signals are a synthetic session of one "
            "pair and task (the subject's height and mass from the configuration), repeated."
        ),
    )
    run.add_argument("--config", required=True, help="lab configuration TOML file (see `rhhi config show`)")
    run.add_argument(
        "--pair",
        type=cli_values.integer(1, 10_000, "a 1-based pair number"),
        default=1,
        help="which pair of the cohort plays (default 1)",
    )
    run.add_argument("--seed", type=cli_values.seed, default=0, help="cohort seed (default 0)")
    run.add_argument("--task", default="P1", help="P1 (reach_cup), P2 (spoon_transport) or P3 (jug_pour); default P1")
    run.add_argument(
        "--speed", type=cli_values.speed_factor, default=1.0, help="simulated seconds per real second (default 1)"
    )
    run.add_argument(
        "--duration",
        type=cli_values.positive_seconds,
        default=None,
        help="stop after this many simulated seconds (default: until Ctrl-C)",
    )
    run.add_argument("--mvn-rate", type=int, default=100, choices=(60, 100, 240), help="MVN stream rate (Hz)")
    run.add_argument("--ports-json", default=None, help="write {tracker name: pty path} to this JSON file")
    run.set_defaults(func=_run_lab)


def _run_cohort(args: argparse.Namespace) -> int:
    import os
    from pathlib import Path

    from hw_sim.cohort import write_cohort
    from hw_sim.scenario import task_spec

    if args.pairs < 1:
        raise SimError(f"--pairs: expected a positive number of pairs, got {args.pairs}")
    jobs = min(4, os.cpu_count() or 1) if args.jobs is None else args.jobs
    if jobs < 1:
        raise SimError(f"--jobs: expected a positive number of workers, got {jobs}")
    tasks = [task_spec(t).persona for t in args.tasks]
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise SimError(f"--out: {out}: expected a directory, got a file")
    paths = write_cohort(
        out,
        pairs=args.pairs,
        seed=args.seed,
        tasks=tasks,
        jobs=jobs,
        progress=not args.no_progress,
        calibrator=getattr(args, "calibrator", None),
        force=args.force,
    )
    print(f"wrote {len(paths)} session files to {out}", file=sys.stderr)
    return 0


def _run_lab(args: argparse.Namespace) -> int:
    from daq.config import load_config
    from hw_sim import scenario as sc

    if not args.speed > 0:
        raise SimError(f"--speed: expected a positive number, got {args.speed}")
    if args.duration is not None and not args.duration > 0:
        raise SimError(f"--duration: expected a positive number of seconds, got {args.duration}")
    if args.pair < 1:
        raise SimError(f"--pair: expected a 1-based pair number, got {args.pair}")
    config = load_config(args.config)
    persona = sc.task_spec(args.task).persona
    if args.ports_json:
        from daq.output import check_output

        check_output(args.ports_json, force=True)  # a directory or a missing one: now, not once running

    def ready(ports: dict[str, str]) -> None:
        for name, path in ports.items():
            print(f"tracker {name}: {path}", file=sys.stderr)
        if args.ports_json:
            import json

            from daq.output import atomic_output

            with atomic_output(args.ports_json, force=True, text=True) as f:  # a directory: one line
                json.dump(ports, f, indent=1)
        print(
            f"simulated lab running ({config.can.interface}:{config.can.channel}, MVN to "
            f"{config.xsens.mvn.host}:{config.xsens.mvn.port}); Ctrl-C stops",
            file=sys.stderr,
        )

    stats = run_lab(
        config,
        pair=args.pair,
        seed=args.seed,
        task=persona,
        speed=args.speed,
        duration_s=args.duration,
        mvn_rate_hz=args.mvn_rate,
        on_ready=ready,
    )
    print(f"stopped: {stats}", file=sys.stderr)
    return 0


def run_lab(
    config: object,
    pair: int = 1,
    seed: int = 0,
    task: str = "P1",
    speed: float = 1.0,
    duration_s: float | None = None,
    mvn_rate_hz: int = 100,
    stop: object | None = None,
    on_ready: object | None = None,
) -> dict[str, int]:
    """Run the simulated hardware of `config` (a daq.config.LabConfig) until `duration_s` simulated
    seconds pass, `stop` (a threading.Event) is set, or Ctrl-C.

    A hw_sim.lab.SimulatedLab serving what the configuration names (its CAN bus, its MVN address),
    the subject's height and mass from the configuration, the session repeated.
    on_ready({tracker name: pty path}) is called once everything streams. Returns counts of what was sent.
    """
    import threading

    from hw_sim.lab import SimulatedLab

    cfg: Any = config
    stop_event: Any = stop if stop is not None else threading.Event()
    lab = SimulatedLab(
        cfg,
        speed=speed,
        seed=seed,
        pair=pair,
        task=task,
        can_interface="config",
        mvn_address=(cfg.xsens.mvn.host, cfg.xsens.mvn.port),
        mvn_rate_hz=mvn_rate_hz,
        subject=(cfg.subject.height_m, cfg.subject.mass_kg),
        repeat=True,
    )
    try:
        reached = lab.start()
        lab.start_timeline()
        if on_ready is not None:
            on_ready({t.name: t.port for t in reached.xsens.trackers})  # type: ignore[operator]
        end = None if duration_s is None else lab.clock.now() + duration_s
        try:
            while not stop_event.is_set():
                if end is not None and lab.clock.now() >= end:
                    break
                stop_event.wait(0.05)
        except KeyboardInterrupt:
            pass
    finally:
        lab.stop()
    return {
        "can_frames": sum(s.stats.frames_sent for s in lab.rft80_bus.sensors) if lab.rft80_bus else 0,
        "xbus_packets": sum(t.packets_sent for t in lab.trackers.values()),
        "mvn_datagrams": lab.mvn.datagrams_sent if lab.mvn is not None else 0,
    }
