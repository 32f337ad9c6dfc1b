"""`rhhi model`: print the scaled body model, and the joint torques of given cuff wrenches at a given q."""

from __future__ import annotations

import argparse
import math
import sys
from typing import TextIO

from daq.errors import BodyModelError

_SENSORS = ("clavicle", "upper_arm", "forearm")
_N_JOINTS = 10

_EPILOG = """\
q and wrench values:
  --q takes 10 comma-separated joint angles in the model's order (radians; degrees with --deg).
  Write a list that starts with a minus sign as --q=-0.1,0.2,... (or --wrench=-5,...) so that it is
  not taken for an option.
  --wrench takes either all 18 numbers (clavicle, upper_arm, forearm, each Fx,Fy,Fz,Tx,Ty,Tz in N and
  N*m, in that sensor's frame, applied to the patient), or SENSOR=Fx,Fy,Fz,Tx,Ty,Tz, repeatable, the
  other sensors then being zero. Torques are tau = sum_i J_i^T w_i with LOCAL frame Jacobians.

examples:
  rhhi model --height 1.70 --mass 65
  rhhi model --q 0,0,0,0,0,1.57,0,0,0,0 --wrench forearm=0,0,-20,0,0,0
  rhhi model --deg --q=-10,0,0,0,0,90,-20,0,45,0 --wrench 0,0,0,0,0,0,0,0,5,0,0,0,0,0,-20,0,0,0
  rhhi model --urdf body.urdf
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "model",
        help="print the scaled 10-DOF body model; with --q and --wrench, the joint torques",
        description=(
            "Build the patient's 10-DOF upper-body model (pelvis to right wrist, de Leva 1996 male "
            "fractions scaled by height and mass) and print its segments, joints and sensor mounts. "
            "Axes are ISB-aligned: X anterior, Y superior, Z to the right; the world is MVN's "
            "(X forward, Y left, Z up)."
        ),
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--height", type=str, default="1.70", help="stature in metres (default 1.70)")
    parser.add_argument("--mass", type=str, default="65", help="body mass in kilograms (default 65)")
    parser.add_argument("--q", metavar="Q0,...,Q9", help="joint angles, 10 comma-separated numbers")
    parser.add_argument("--deg", action="store_true", help="--q is in degrees (printed angles too)")
    parser.add_argument(
        "--wrench",
        action="append",
        metavar="W",
        help="18 comma-separated numbers, or SENSOR=6 numbers (repeatable); needs --q",
    )
    parser.add_argument(
        "--urdf", metavar="FILE", help="also write the scaled model as URDF to FILE (an existing one needs --force)"
    )
    parser.add_argument("--force", action="store_true", help="overwrite the --urdf FILE if it exists")
    parser.set_defaults(func=run_model)


def parse_number(text: str, name: str) -> float:
    """One finite number from the command line, or BodyModelError naming the option."""
    try:
        value = float(text)
    except ValueError:
        raise BodyModelError(f"{name}: expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise BodyModelError(f"{name}: expected a finite number, got {text!r}")
    return value


def parse_numbers(text: str, count: int, name: str) -> list[float]:
    """`count` comma-separated finite numbers, or BodyModelError naming the option."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != count:
        raise BodyModelError(f"{name}: expected {count} comma-separated numbers, got {len(parts)} in {text!r}")
    return [parse_number(p, name) for p in parts]


def parse_wrenches(values: list[str]) -> list[list[float]]:
    """--wrench values -> 3 × 6 numbers (rows in sensor order)."""
    if len(values) == 1 and "=" not in values[0]:
        flat = parse_numbers(values[0], 18, "--wrench")
        return [flat[6 * i : 6 * i + 6] for i in range(3)]
    rows = [[0.0] * 6 for _ in _SENSORS]
    seen: set[str] = set()
    for value in values:
        sensor, sep, numbers = value.partition("=")
        sensor = sensor.strip()
        if not sep or sensor not in _SENSORS:
            raise BodyModelError(
                f"--wrench: expected 18 numbers or SENSOR=Fx,Fy,Fz,Tx,Ty,Tz with SENSOR one of "
                f"{', '.join(_SENSORS)}, got {value!r}"
            )
        if sensor in seen:
            raise BodyModelError(f"--wrench: sensor {sensor} given twice")
        seen.add(sensor)
        rows[_SENSORS.index(sensor)] = parse_numbers(numbers, 6, f"--wrench {sensor}")
    return rows


def run_model(args: argparse.Namespace, out: TextIO | None = None) -> int:
    out = out or sys.stdout
    height = parse_number(args.height, "--height")
    mass = parse_number(args.mass, "--mass")
    q_values = parse_numbers(args.q, _N_JOINTS, "--q") if args.q is not None else None
    if args.wrench and q_values is None:
        raise BodyModelError("--wrench: needs --q (the torques depend on the posture)")
    wrench_rows = parse_wrenches(args.wrench) if args.wrench else None
    if args.urdf:
        from daq.output import check_output

        check_output(args.urdf, force=args.force)

    import numpy as np

    from daq.body import JOINT_AXES, UpperBodyModel

    model = UpperBodyModel.from_anthropometrics(height, mass)
    unit = "deg" if args.deg else "rad"
    scale = 180.0 / math.pi if args.deg else 1.0

    def vec(v: np.ndarray, fmt: str = "{:+.4f}") -> str:
        return "(" + ", ".join(fmt.format(float(x)) for x in v) + ")"

    print(f"rhhi upper-body model: height {height:.3f} m, mass {mass:.1f} kg (de Leva 1996, male)", file=out)
    print("axes: X anterior, Y superior, Z right (ISB); world: X forward, Y left, Z up", file=out)
    print("\nsegments", file=out)
    print(f"  {'name':<10} {'length_m':>9} {'mass_kg':>8}  com_m (segment frame)", file=out)
    for seg in model.segments.values():
        print(f"  {seg.name:<10} {seg.length:9.4f} {seg.mass:8.3f}  {vec(seg.com)}", file=out)
    print("\njoints", file=out)
    print(f"  {'#':>2} {'name':<22} axis {'lower_' + unit:>10} {'upper_' + unit:>10}", file=out)
    for i, name in enumerate(model.joint_names):
        lo, hi = model.lower_limits[i] * scale, model.upper_limits[i] * scale
        print(f"  {i:>2} {name:<22} {JOINT_AXES[i]:>4} {lo:10.3f} {hi:10.3f}", file=out)
    print("\nsensor mounts (segment frame)", file=out)
    for name in model.sensor_frames:
        mount = model.mounts[name]
        axes = ", ".join(f"{a}={vec(mount.rotation[:, k], '{:+.3f}')}" for k, a in enumerate("xyz"))
        print(f"  {name:<10} on {mount.segment:<10} at {vec(mount.translation)} m; axes {axes}", file=out)

    if q_values is not None:
        q = np.array(q_values) / scale
        gravity = model.gravity_torques(q)
        header = f"  {'#':>2} {'name':<22} {'q_' + unit:>10} {'gravity_Nm':>11}"
        tau = None
        if wrench_rows is not None:
            tau = model.joint_torques(q, np.array(wrench_rows))
            header += f" {'tau_Nm':>10}"
        print("\njoint torques (gravity: the patient's own segments, g(q); tau: sum J_i^T w_i)", file=out)
        print(header, file=out)
        for i, name in enumerate(model.joint_names):
            line = f"  {i:>2} {name:<22} {q[i] * scale:10.4f} {gravity[i]:11.4f}"
            if tau is not None:
                line += f" {tau[i]:10.4f}"
            print(line, file=out)

    if args.urdf:
        from daq.body.urdf import model_to_urdf
        from daq.output import atomic_output

        with atomic_output(args.urdf, force=args.force, text=True) as fh:
            fh.write(model_to_urdf(model))
        print(f"\nwrote {args.urdf}", file=out)
    return 0
