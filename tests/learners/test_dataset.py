"""learners.dataset: session files to aligned per pair-task datasets (hw_sim cohort sessions)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from daq.recording import Event, Session, SessionWriter, split_trials
from daq.rotations import matrix_to_quat
from learners.dataset import (
    MIN_REPETITIONS,
    PairTaskDataset,
    dataset_from_file,
    dataset_from_session,
    filter_interaction,
)
from learners.errors import DatasetError
from tests.learners.test_evaluation import cohort_dataset, cohort_session


def write_session_file(session, path: Path) -> Path:
    """The in-memory cohort session as a real session file (events and /interaction, as the daemon writes)."""
    inter = session.interaction
    with SessionWriter(path, session.metadata, wall_minus_monotonic_ns=0) as writer:
        for event in session.events:
            writer.write_event(event.kind, event.t_ns, **event.fields)
        writer.write_interaction_batch(inter["t_ns"], inter["q"], inter["qdot"], inter["tau"], inter["wrenches"])
    return path


def test_dataset_from_a_session_file(tmp_path: Path) -> None:
    session = cohort_session(1)
    ds = dataset_from_file(write_session_file(session, tmp_path / "pair01.mcap"), seed=0)
    assert (ds.pair, ds.persona, ds.task) == ("1", "P1", "reach_cup")
    assert ds.factors == ("cup_distance", "shoulder_rotation")
    assert ds.excluded == {}
    assert len(ds.variations) == 6
    assert any("no raw device topics" in n for n in ds.notes) and "interaction" in ds.processing
    for label, var in ds.variations.items():
        assert var.levels == tuple(label.split("/"))
        assert var.repetitions == [1, 2, 3, 4] and var.reference in var.repetitions
        lengths = {d.n_samples for d in var.demos}
        assert len(lengths) == 1  # all aligned to the reference's J samples
        ref = var.demo(var.reference)
        assert ref.meta["samples"] == ref.n_samples  # the reference maps onto itself
        for d in var.demos:
            assert d.t[0] == 0.0 and d.t[-1] == 1.0 and np.all(np.diff(d.t) > 0)
            assert d.task_points.size == 3 and d.task_points[0] == 0  # segmented at the first task point
            assert d.variation == label
        frames = var.frames()
        assert frames.q.shape == (3, 10)
        band = var.band()
        assert np.all(band.hi >= band.lo) and band.mid.shape == (ref.n_samples, 10)
    # the file path gives the same dataset as the in-memory session it was written from
    same = dataset_from_session(session, seed=0)
    for label, var in same.variations.items():
        for a, b in zip(var.demos, ds.variations[label].demos, strict=True):
            assert np.allclose(a.tau, b.tau, atol=1e-3)  # /interaction stores tau to 1 mN·m


def test_reference_is_random_under_the_seed() -> None:
    session = cohort_session(1)
    refs = {
        seed: {k: v.reference for k, v in dataset_from_session(session, seed).variations.items()} for seed in (0, 1, 2)
    }
    assert refs[0] == {k: v.reference for k, v in dataset_from_session(session, 0).variations.items()}
    assert len({tuple(sorted(r.items())) for r in refs.values()}) > 1


def test_cache_round_trip_and_bad_cache(tmp_path: Path) -> None:
    ds = cohort_dataset(1)
    back = PairTaskDataset.load(ds.save(tmp_path / "ds.npz"))
    assert back.levels() == ds.levels() and back.excluded == ds.excluded and back.notes == ds.notes
    for label, var in ds.variations.items():
        for a, b in zip(var.demos, back.variations[label].demos, strict=True):
            assert np.array_equal(a.q, b.q) and np.array_equal(a.tau, b.tau)
            assert np.array_equal(a.task_points, b.task_points) and a.repetition == b.repetition
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match="bad.npz"):
        PairTaskDataset.load(tmp_path / "bad.npz")


def test_trial_without_marks_is_dropped_and_its_variation_excluded() -> None:
    session = cohort_session(3)
    starts = [
        i
        for i, e in enumerate(session.events)
        if e.kind == "trial.start" and e.fields["variation"] == "close/none" and e.fields["repetition"] == 3
    ]
    i = starts[0]
    events = [e for k, e in enumerate(session.events) if not (i < k < i + 4 and e.kind == "mark")]
    session = dataclasses.replace(session, events=events, trials=split_trials(events, session.interaction))
    ds = dataset_from_session(session, seed=0)
    reason = ds.excluded["close/none"]
    assert f"3 usable trial(s), the protocol needs {MIN_REPETITIONS}" in reason
    assert "no task-point marks" in reason
    assert len(ds.variations) == 5


def test_session_without_levels_is_refused() -> None:
    session = cohort_session(1)
    events = [
        dataclasses.replace(e, fields={k: v for k, v in e.fields.items() if k != "levels"})
        if e.kind == "trial.start"
        else e
        for e in session.events
    ]
    renamed = [
        dataclasses.replace(e, fields={**e.fields, "variation": "V" + e.fields["variation"][0]})
        if e.kind == "trial.start"
        else e
        for e in events
    ]
    session = dataclasses.replace(session, events=renamed, trials=split_trials(renamed, session.interaction))
    with pytest.raises(DatasetError, match="no variation levels"):
        dataset_from_session(session)


def test_offline_filter_is_zero_phase() -> None:
    t = np.arange(600) * 0.01
    q = np.tile(np.sin(2 * np.pi * 0.5 * t)[:, None], (1, 10))
    qf, qdot, tauf = filter_interaction(q, q.copy())
    mid = slice(100, 500)  # away from the ends
    assert np.allclose(qf[mid], q[mid], atol=1e-3)  # 0.5 Hz passes a 10 Hz low-pass without lag
    expected = 2 * np.pi * 0.5 * np.cos(2 * np.pi * 0.5 * (t + 0.005))  # forward difference: half-step ahead
    assert np.allclose(qdot[mid, 0], expected[mid], atol=0.02)


def test_raw_topics_with_calibration_are_reprocessed() -> None:
    """A cohort session with its raw device topics and a calibration of its cuffs: τ from the raw wrenches."""
    from daq.calibration_file import Calibration
    from hw_sim import cohort
    from hw_sim import scenario as sc
    from hw_sim import wrenches as wr
    from learners.dataset import PROCESSING_RAW, process_session_trials

    pair = sc.make_pair(0, 1)
    body = sc.patient_body(pair)
    sim = cohort.build_session(pair, "P1", body)
    t_ns = sim.t_ns
    keep = t_ns <= t_ns[0] + 40 * 10**9  # the first variation (bias capture and its four trials)
    seg_q, _, _ = cohort.mvn_pose_arrays(body, sim.q[keep])
    ids = sorted(seg_q)
    pose = {"t_ns": t_ns[keep], "segment_ids": np.array(ids), "quaternions": np.stack([seg_q[i] for i in ids], 1)}
    # a sample whose segment datagram was lost is recorded with its joint angles only: NaN segments
    pose["quaternions"][::97] = np.nan
    quats = matrix_to_quat(sim.rotations[keep])
    wrench = {n: {"t_ns": t_ns[keep], "wrench": sim.readings.wrench[keep, s]} for s, n in enumerate(wr.SENSOR_NAMES)}
    imu = {n: {"t_ns": t_ns[keep], "quaternion": quats[:, s]} for s, n in enumerate(wr.SENSOR_NAMES)}
    cal = Calibration()
    for cuff, name in zip(sim.model.cuffs, wr.SENSOR_NAMES, strict=True):
        cal = cal.with_gravity(name, cuff.mass_kg, cuff.com_m, np.zeros(6))
    events = [Event(kind, int(t_ns[i]), fields) for i, kind, fields in sim.events if keep[i]]
    interaction = {
        "t_ns": t_ns[keep],
        "q": sim.q[keep],
        "qdot": sim.qdot[keep],
        "tau": sim.tau[keep],
        "wrenches": sim.wrenches[keep],
    }
    truth = {"t_ns": t_ns[keep], "tau": sim.tau_true[keep]}
    session = Session(
        path="memory:raw",
        metadata=sim.metadata,
        metadata_records={},
        wall_minus_monotonic_ns=0,
        attachments={"calibration.toml": cal.to_toml().encode()},
        events=events,
        interaction=interaction,
        interaction_missing=[],
        wrench=wrench,
        imu=imu,
        pose=pose,
        predictions={},
        ground_truth=truth,
        diagnostics=[],
        tf_count=0,
        message_counts={},
        schemas={},
        trials=split_trials(events, interaction, None, truth),
    )
    notes: list[str] = []
    processed = process_session_trials(session, notes)
    assert notes == [] and len(processed) == 4
    for tr, trial in zip(processed, session.trials, strict=True):
        first = int(trial.task_points[np.argsort(trial.task_point_ids)][0])
        true = trial.tau_true[first:]
        err = np.sqrt(np.mean((tr.tau - true) ** 2))
        assert err < 0.1 * np.sqrt(np.mean(true**2))  # filters, sensor noise and bias drift only
        assert np.allclose(tr.q, trial.q[first:], atol=0.02)  # q from the MVN segments, filtered
    ds = dataset_from_session(session)
    assert ds.processing == PROCESSING_RAW and len(ds.excluded) == 0 and len(ds.variations) == 1
