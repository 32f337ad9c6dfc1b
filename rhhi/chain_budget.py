"""The measurement chain's error budget on one simulated session: each imperfection the simulator models
turned off one at a time (from the defaults) and on alone (from an ideal session), with the processed
measured τ's error against the processed true τ on the judged joints (learners.ground_truth.chain_errors).

    python -m rhhi.chain_budget --persona P1 --pair 1

A development tool behind the table in docs/simulation.md ("Where the error comes from"), not a lab
command: it generates a session per case (~20 s each) with `hw_sim`'s models and the calibration package's
procedures, exactly as `rhhi sim cohort` does, and reads it back through `learners.dataset`'s one road.
Turning a figure off keeps every random draw (the draws are scaled by zero), so the cases share their
realisation and differ only by what was turned off.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from rhhi.wiring import CalibrationProcedures

MVN_ANGLES = {"mvn_offset_deg": 0.0, "mvn_wander_deg": 0.0, "mvn_white_deg": 0.0}
MVN_LATENCY = {"mvn_latency_ms": 0.0}
TRACKERS = {
    "tracker_roll_pitch_deg": 0.0,
    "tracker_heading_deg": 0.0,
    "tracker_wander_deg": 0.0,
    "tracker_white_deg": 0.0,
    "tremor_deg": 0.0,
}
RFT_NOISE = {"noise_force_n": 0.0, "noise_torque_nm": 0.0}
BIAS_DRIFT = {"drift_force_n_per_s": 0.0, "drift_torque_nm_per_s": 0.0}
BIAS_OFFSET = {"bias_force_n": 0.0, "bias_torque_nm": 0.0}
SHOULDER_ROTATION = 7  # daq.body.JOINT_NAMES index


class TrueCuffs(CalibrationProcedures):
    """The calibration procedures, but the cuffs' masses and centres of mass are the simulator's truth."""

    def identify(self, wrenches, quats, sensors):
        from hw_sim import wrenches as wr

        cal = super().identify(wrenches, quats, sensors)
        for sensor, cuff in zip(sensors, wr.DEFAULT_CUFFS, strict=True):
            cal = cal.with_gravity(sensor, cuff.mass_kg, np.asarray(cuff.com_m), cal.offset(sensor), method="truth")
        return cal


@dataclass(frozen=True)
class Case:
    """One session of the budget: what is turned off (measurement / wrench model figures set to zero, the
    true cuffs instead of identified ones, MVN's angle errors kept only on `mvn_joints`)."""

    name: str
    measurement: dict[str, float] = field(default_factory=dict)
    wrench: dict[str, float] = field(default_factory=dict)
    true_cuffs: bool = False
    mvn_joints: tuple[int, ...] | None = None  # None: MVN's errors on every joint


_IDEAL_M = {**MVN_ANGLES, **MVN_LATENCY, **TRACKERS}
_IDEAL_W = {**RFT_NOISE, **BIAS_DRIFT, **BIAS_OFFSET}
_ALL_BUT_ROT = tuple(j for j in range(10) if j != SHOULDER_ROTATION)

CASES: tuple[Case, ...] = (
    Case("defaults (the cohort)"),
    Case("- MVN angle errors", MVN_ANGLES),
    Case("- MVN shoulder-rotation error", mvn_joints=_ALL_BUT_ROT),
    Case("- MVN latency", MVN_LATENCY),
    Case("- tracker errors", TRACKERS),
    Case("- RFT80 noise", wrench=RFT_NOISE),
    Case("- bias drift", wrench=BIAS_DRIFT),
    Case("- bias (offset and drift)", wrench={**BIAS_DRIFT, **BIAS_OFFSET}),
    Case("- identified cuffs (true ones)", true_cuffs=True),
    Case("ideal (filters, quantisation)", _IDEAL_M, _IDEAL_W, True),
    Case("+ MVN angle errors", {**MVN_LATENCY, **TRACKERS}, _IDEAL_W, True),
    Case("+ MVN shoulder-rotation error", {**MVN_LATENCY, **TRACKERS}, _IDEAL_W, True, (SHOULDER_ROTATION,)),
    Case("+ MVN latency", {**MVN_ANGLES, **TRACKERS}, _IDEAL_W, True),
    Case("+ tracker errors", {**MVN_ANGLES, **MVN_LATENCY}, _IDEAL_W, True),
    Case("+ RFT80 noise", _IDEAL_M, {**BIAS_DRIFT, **BIAS_OFFSET}, True),
    Case("+ bias drift", _IDEAL_M, {**RFT_NOISE, **BIAS_OFFSET}, True),
    Case("+ identified cuffs", _IDEAL_M, _IDEAL_W, False),
)


def case_session(case: Case, persona: str, pair_index: int, seed: int, out: Path, number: int = 0) -> Path:
    """Write `case`'s session of the pair and persona into `out` (as `rhhi sim cohort` writes it)."""
    from hw_sim import cohort as co
    from hw_sim import measurement as ms
    from hw_sim import scenario as sc
    from hw_sim import wrenches as wr

    pair = sc.make_pair(seed, pair_index)
    body = sc.patient_body(pair)
    calibrator = TrueCuffs() if case.true_cuffs else CalibrationProcedures()
    session = co.build_session(
        pair,
        persona,
        body,
        model=replace(wr.WrenchModel(), **case.wrench),
        calibrator=calibrator,
        measurement=replace(ms.MeasurementModel(), **case.measurement),
    )
    if case.mvn_joints is not None and session.q_mvn is not None:
        # MVN's errors on these joints only (the raw pose is written from q_mvn; /interaction keeps them all,
        # it is not what learners.dataset reads when raw streams are there)
        mask = np.zeros(session.q.shape[1])
        mask[list(case.mvn_joints)] = 1.0
        session.q_mvn = session.q + (session.q_mvn - session.q) * mask
    path = out / f"{persona}-pair{pair_index:02d}-case{number:02d}.mcap"
    co.write_session(session, path, body)
    return path


def budget(
    persona: str = "P1", pair_index: int = 1, seed: int = 0, cases: Sequence[Case] = CASES, out: Path | None = None
) -> Iterator[tuple[Case, list[dict[str, Any]]]]:
    """(case, learners.ground_truth.chain_errors rows) for each case, as they are computed."""
    from learners.dataset import dataset_from_file
    from learners.ground_truth import chain_errors

    with tempfile.TemporaryDirectory(prefix="chain-budget-") as tmp:
        where = Path(tmp) if out is None else out
        where.mkdir(parents=True, exist_ok=True)
        for number, case in enumerate(cases):
            path = case_session(case, persona, pair_index, seed, where, number)
            yield case, chain_errors([dataset_from_file(path, seed)])
            if out is None:
                path.unlink()


def main(argv: Sequence[str] | None = None, write: Callable[[str], Any] = print) -> int:
    from learners.ground_truth import CHAIN_JOINTS

    parser = argparse.ArgumentParser(prog="python -m rhhi.chain_budget", description=__doc__.split("\n\n")[0])
    parser.add_argument("--persona", choices=("P1", "P2", "P3"), default="P1")
    parser.add_argument("--pair", type=int, default=1, help="pair index (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="cohort seed (default 0)")
    args = parser.parse_args(argv)
    if args.pair < 1:
        parser.error("--pair: expected a pair index >= 1")
    write(f"{args.persona}, pair {args.pair} of seed {args.seed}: relative RMS of processed measured - true tau")
    write("| case | " + " | ".join(CHAIN_JOINTS) + " |")
    write("| --- |" + " ---: |" * len(CHAIN_JOINTS))
    for case, rows in budget(args.persona, args.pair, args.seed):
        by = {r["joint"]: r for r in rows}
        cells = [f"{100 * by[j]['relative']:.1f} % ({by[j]['rms_error_nm']:.3f} N·m)" for j in CHAIN_JOINTS]
        write(f"| {case.name} | " + " | ".join(cells) + " |")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
