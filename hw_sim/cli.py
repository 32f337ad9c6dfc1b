"""`rhhi sim ...` subcommands: write the synthetic cohort, run the simulated lab hardware live."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from hw_sim.errors import SimError

USER_ERRORS: tuple[type[BaseException], ...] = (SimError,)


def register(subparsers: argparse._SubParsersAction) -> None:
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
    cohort.add_argument("--pairs", type=int, default=14, help="number of therapist-patient pairs (default 14)")
    cohort.add_argument("--seed", type=int, default=0, help="cohort seed (default 0)")
    cohort.add_argument("--out", required=True, help="output directory (created if missing)")
    cohort.add_argument(
        "--tasks",
        nargs="+",
        default=["P1", "P2", "P3"],
        metavar="TASK",
        help="personas/tasks to generate: P1 (reach_cup), P2 (spoon_transport), P3 (jug_pour); default all",
    )
    cohort.add_argument("--jobs", type=int, default=None,
                        help="worker processes, one session file each at a time (default: CPU count, at most 4)")
    cohort.add_argument("--no-progress", action="store_true", help="do not show the progress bar")
    cohort.set_defaults(func=_run_cohort)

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
    run.add_argument("--pair", type=int, default=1, help="which pair of the cohort plays (default 1)")
    run.add_argument("--seed", type=int, default=0, help="cohort seed (default 0)")
    run.add_argument("--task", default="P1", help="P1 (reach_cup), P2 (spoon_transport) or P3 (jug_pour); default P1")
    run.add_argument("--speed", type=float, default=1.0, help="simulated seconds per real second (default 1)")
    run.add_argument("--duration", type=float, default=None,
                     help="stop after this many simulated seconds (default: until Ctrl-C)")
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
    paths = write_cohort(out, pairs=args.pairs, seed=args.seed, tasks=tasks, jobs=jobs,
                         progress=not args.no_progress)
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

    def ready(ports: dict[str, str]) -> None:
        for name, path in ports.items():
            print(f"tracker {name}: {path}", file=sys.stderr)
        if args.ports_json:
            import json

            with open(args.ports_json, "w", encoding="utf-8") as f:
                json.dump(ports, f, indent=1)
        print(f"simulated lab running ({config.can.interface}:{config.can.channel}, MVN to "
              f"{config.xsens.mvn.host}:{config.xsens.mvn.port}); Ctrl-C stops", file=sys.stderr)

    stats = run_lab(config, pair=args.pair, seed=args.seed, task=persona, speed=args.speed,
                    duration_s=args.duration, mvn_rate_hz=args.mvn_rate, on_ready=ready)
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
    can_bus: object | None = None,
) -> dict[str, int]:
    """Run the simulated hardware of `config` (a daq.config.LabConfig) until `duration_s` simulated
    seconds pass, `stop` (a threading.Event) is set, or Ctrl-C.

    on_ready({tracker name: pty path}) is called once everything streams. can_bus: a python-can bus
    to serve instead of opening the configured one. Returns counts of what was sent.
    """
    import dataclasses
    import threading

    import can

    from hw_sim import cohort as co
    from hw_sim import scenario as sc
    from hw_sim.clock import SimClock
    from hw_sim.rft80 import SimulatedRft80, SimulatedRft80Bus, open_udp_multicast_bus
    from hw_sim.wrenches import SENSOR_NAMES
    from hw_sim.xsens import MvnStreamer, SimulatedXbusTracker

    cfg: Any = config
    spec = dataclasses.replace(sc.make_pair(seed, pair), height_m=cfg.subject.height_m,
                               mass_kg=cfg.subject.mass_kg)
    body = sc.patient_body(spec)
    sources = co.SessionSources(co.build_session(spec, task, body), body)
    clock = SimClock(speed=speed)
    stop_event = stop if stop is not None else threading.Event()

    def wrench_source(index: int) -> Any:  # one closure per sensor
        return lambda t: sources.wrench(index, t)

    def orientation_source(index: int) -> Any:
        return lambda t: sources.orientation(index, t)

    owns_bus = can_bus is None
    if can_bus is None:
        if cfg.can.interface == "udp_multicast":
            # the channel is the multicast group when it is an address, else the simulator's default
            is_group = cfg.can.channel.count(".") == 3 or ":" in cfg.can.channel
            can_bus = open_udp_multicast_bus(cfg.can.channel) if is_group else open_udp_multicast_bus()
        else:
            try:
                can_bus = can.Bus(interface=cfg.can.interface, channel=cfg.can.channel)
            except (OSError, can.CanError, ValueError) as exc:
                raise SimError(f"{cfg.source}: can: cannot open {cfg.can.interface}:{cfg.can.channel} ({exc})") from exc
    sensors = []
    for sensor in cfg.sensors:
        index = SENSOR_NAMES.index(sensor.frame)
        sensors.append(SimulatedRft80(
            None, *sensor.can_ids, wrench_source=wrench_source(index), clock=clock,
            serial=f"SIM{pair:02d}{index + 1:03d}", force_divider=sensor.force_divider,
            torque_divider=sensor.torque_divider,
        ))
    rft_bus = SimulatedRft80Bus(can_bus, sensors, clock)
    trackers: dict[str, SimulatedXbusTracker] = {}
    for tracker in cfg.xsens.trackers:
        index = SENSOR_NAMES.index(cfg.sensor(tracker.sensor).frame)
        trackers[tracker.name] = SimulatedXbusTracker(orientation_source(index), clock=clock,
                                                      device_id=0x0380_0000 + index + 1, rate_hz=tracker.rate_hz)
    mvn = MvnStreamer(sources.pose, host=cfg.xsens.mvn.host, port=cfg.xsens.mvn.port, rate_hz=mvn_rate_hz,
                      clock=clock, character_id=cfg.xsens.mvn.character_id)
    try:
        rft_bus.start()
        for t in trackers.values():
            t.start()
        mvn.start()
        if on_ready is not None:
            on_ready({name: t.port for name, t in trackers.items()})  # type: ignore[operator]
        end = None if duration_s is None else clock.now() + duration_s
        try:
            while not stop_event.is_set():  # type: ignore[attr-defined]
                if end is not None and clock.now() >= end:
                    break
                stop_event.wait(0.05)  # type: ignore[attr-defined]
        except KeyboardInterrupt:
            pass
    finally:
        mvn.close()
        for t in trackers.values():
            t.close()
        rft_bus.stop()
        if owns_bus:
            can_bus.shutdown()
    return {
        "can_frames": sum(s.stats.frames_sent for s in sensors),
        "xbus_packets": sum(t.packets_sent for t in trackers.values()),
        "mvn_datagrams": mvn.datagrams_sent,
    }
