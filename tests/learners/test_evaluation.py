"""learners.evaluation on the hw_sim cohort: exact protocol counts, scores through the pipeline, Dask, resume."""

from __future__ import annotations

import functools
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from daq.recording import Event, Session, split_trials
from learners.dataset import PairTaskDataset, dataset_from_session
from learners.errors import LearnerError
from learners.evaluation import (
    COLUMNS,
    PARTIAL,
    evaluate,
    plan_fits,
    read_partial,
    write_results,
)
from learners.params import parse_learner_params

T0_NS = 1_000_000_000_000
DT_NS = 10_000_000
FAST_TPGMM = {"n_components": 1, "max_iter": 5}


def cohort_session(
    pair_index: int, persona: str = "P1", drop: tuple[tuple[str, int], ...] = (), decimate: int = 5
) -> Session:
    """A session of hw_sim's cohort (seed 0) in memory, as read_session would return it.

    The trials are hw_sim.scenario's, laid end to end with trial.start / mark / trial.stop
    events; `decimate` keeps every n-th sample (shorter trials, faster tests; the
    protocol's counts do not depend on length). `drop`: (variation label, repetition)
    whose trial is left out.
    """
    from hw_sim import scenario as sc

    trials = _trials(pair_index, persona)
    events, q, qdot, tau = [], [], [], []
    n = 0
    events.append(Event("session.start", T0_NS, {}))
    for tr in trials:
        label = "/".join(str(v) for v in tr.levels.values())
        if (label, tr.repetition) in drop:
            continue
        k = np.arange(0, tr.n_samples, decimate)
        start = T0_NS + n * DT_NS
        events.append(
            Event("trial.start", start, {"variation": label, "repetition": tr.repetition, "levels": dict(tr.levels)})
        )
        for p, tp in enumerate(tr.task_points.tolist()):
            events.append(Event("mark", start + (tp // decimate) * DT_NS, {"index": p}))
        events.append(Event("trial.stop", start + (len(k) - 1) * DT_NS, {}))
        q.append(tr.q[k])
        qdot.append(tr.qdot[k])
        tau.append(tr.tau[k])
        n += len(k) + 20  # a rest between trials
        q.append(np.repeat(tr.q[-1:], 20, axis=0))
        qdot.append(np.zeros((20, 10)))
        tau.append(np.zeros((20, 10)))
    q_all = np.concatenate(q)
    interaction = {
        "t_ns": T0_NS + np.arange(len(q_all), dtype=np.int64) * DT_NS,
        "q": q_all,
        "qdot": np.concatenate(qdot),
        "tau": np.concatenate(tau),
        "wrenches": np.zeros((len(q_all), 3, 6)),
    }
    spec = sc.task_spec(persona)
    metadata = {"pair": str(pair_index), "persona": spec.persona, "task": spec.name}
    return Session(
        path=f"memory:pair{pair_index:02d}_{persona}",
        metadata=metadata,
        metadata_records={},
        wall_minus_monotonic_ns=0,
        attachments={},
        events=events,
        interaction=interaction,
        interaction_missing=[],
        wrench={},
        imu={},
        pose=None,
        predictions={},
        ground_truth=None,
        diagnostics=[],
        tf_count=0,
        message_counts={},
        schemas={},
        trials=split_trials(events, interaction),
    )


@functools.cache
def _trials(pair_index: int, persona: str):
    from hw_sim import scenario as sc

    pair = sc.make_pair(0, pair_index)
    return sc.generate_task(pair, persona, sc.patient_body(pair))


@functools.cache
def cohort_dataset(pair_index: int, persona: str = "P1") -> PairTaskDataset:
    return dataset_from_session(cohort_session(pair_index, persona), seed=0)


def cohort_datasets(n_pairs: int, persona: str = "P1") -> list[tuple[str, PairTaskDataset]]:
    return [("", cohort_dataset(i, persona)) for i in range(1, n_pairs + 1)]


ORACLE = '''
import numpy as np
from learners.base import Learner, Reproducer, TaskFrames
from learners.dataset import PairTaskDataset
from learners.hookspecs import hookimpl


class _Fixed(Reproducer):
    def __init__(self, tau):
        self.tau = tau

    def predict(self, q, qdot):
        assert q.shape == self.tau.shape
        return self.tau.copy()

    def step(self, q, qdot):
        raise NotImplementedError

    def reset(self):
        pass


class Oracle(Learner):
    """Reproduces the band's mid-range (where=0) or upper bound (where=1) of the variation it is conditioned on."""

    name = "oracle"

    def __init__(self, dataset: str = "", where: float = 0.0):
        super().__init__(dataset=dataset, where=where)
        self._ds = None

    @property
    def is_fitted(self):
        return self._ds is not None

    def fit(self, demos):
        self._ds = PairTaskDataset.load(self.params["dataset"])
        return self

    def reproduce(self, frames):
        for var in self._ds.variations.values():
            # conditioned on a trial's own frames (the default) or on the variation's mean
            for f in [var.frames()] + [TaskFrames.from_demonstration(d) for d in var.demos]:
                if np.array_equal(f.q, frames.q) and np.array_equal(f.qdot, frames.qdot):
                    band = var.band()
                    return _Fixed(band.mid + self.params["where"] * (band.hi - band.mid))
        raise AssertionError("frames of no variation")

    def get_state(self):
        return {}

    def set_state(self, arrays):
        pass


@hookimpl
def rhhi_learners():
    return [Oracle]
'''


@pytest.fixture
def oracle(make_plugin) -> str:
    make_plugin("rhhi-oracle-test", {"rhhi_oracle_test": ORACLE}, {"oracle": "rhhi_oracle_test"})
    return "oracle"


def test_protocol_counts_are_exact(tmp_path: Path) -> None:
    """2 pairs x 1 task x 1 learner: 6 combinations x 4 samplings = 24 fits per pair-task; 12 rows per fit."""
    datasets = cohort_datasets(2)
    assert len(plan_fits(datasets, ["lut", "tpgmm"])) == 2 * 2 * 24
    tasks = plan_fits(datasets, ["tpgmm"])
    assert len(tasks) == 2 * 24
    rows = evaluate(datasets, tmp_path, ["tpgmm"], {"tpgmm": FAST_TPGMM})
    frame = pd.DataFrame(rows)
    assert list(frame.columns) == COLUMNS
    per_fit = frame.groupby(["pair", "combination", "sampling"]).size()
    assert len(per_fit) == 48 and set(per_fit) == {12}
    for (_pair,), g in frame.groupby(["pair"]):
        assert len(g) == 288
        assert Counter(g["case"]) == {"validation": 96, "generalisation": 192}
        assert sorted(g["combination"].unique()) == list(range(6))
        for _c, gc in g.groupby("combination"):
            val = gc[gc["case"] == "validation"]
            # every training trial held out exactly once over the 4 samplings
            assert len(val) == 16 and not val.duplicated(["variation", "repetition"]).any()
            assert sorted(val["sampling"].unique()) == [0, 1, 2, 3]
            gen = gc[gc["case"] == "generalisation"]
            assert gen["variation"].nunique() == 2 and len(gen) == 8 * 4  # 2 unseen x 4 reps x 4 samplings
            unseen = gen["variation"].unique()
            levels = datasets[0][1].levels()
            assert all(a != b for a, b in zip(levels[unseen[0]], levels[unseen[1]], strict=True))
            assert not set(val["variation"]) & set(unseen)
    assert np.all(np.isfinite(frame[["epsilon", "delta_peak", "coverage"]].to_numpy()))
    assert frame["coverage"].between(0, 100).all()


def test_mid_range_reconstruction_scores_zero_and_full_coverage(tmp_path: Path, oracle: str) -> None:
    path, ds = "", cohort_dataset(1)
    cache = ds.save(tmp_path / "ds.npz")
    params = {"oracle": {"dataset": str(cache), "where": 0.0}}
    rows = pd.DataFrame(evaluate([(str(cache), ds)], tmp_path / "mid", [oracle], params))
    assert len(rows) == 288
    assert np.allclose(rows["epsilon"], 0.0, atol=1e-12)
    assert np.allclose(rows["coverage"], 100.0)
    assert np.allclose(rows[[f"epsilon_{d}" for d in range(10)]], 0.0, atol=1e-12)
    params = {"oracle": {"dataset": str(cache), "where": 1.0}}
    rows = pd.DataFrame(evaluate([(str(cache), ds)], tmp_path / "bound", [oracle], params))
    # on the upper bound: epsilon 1 wherever the band is wider than its floor (below 1 where narrower);
    # coverage is not asserted there: mid + (hi - mid) may round one ulp above hi
    assert rows["epsilon"].between(0.9, 1.0 + 1e-9).all()
    assert np.isclose(rows["epsilon"].max(), 1.0)
    assert path == ""


def test_same_results_with_workers_and_resume(tmp_path: Path) -> None:
    datasets = cohort_datasets(1)
    params = {"tpgmm": FAST_TPGMM}
    learners = ["tpgmm"]  # the one of the two whose arithmetic goes through BLAS
    one = evaluate(datasets, tmp_path / "w1", learners, params, workers=1)
    write_results(one, tmp_path / "w1.csv")

    # interrupted after 5 fits: the partial file keeps them, plus a torn line
    class Stop(Exception):
        pass

    def stop_after(n):
        seen = []

        def on_fit(key):
            seen.append(key)
            if len(seen) == n:
                raise Stop

        return on_fit

    with pytest.raises(Stop):
        evaluate(datasets, tmp_path / "w2", learners, params, workers=2, on_fit=stop_after(5))
    assert len(read_partial(tmp_path / "w2")) == 5
    with open(tmp_path / "w2" / PARTIAL, "a") as fh:
        fh.write('{"fit": "1/reach_cup/tpgmm/c9/s9", "rows": [')  # a write cut short
    done = []
    two = evaluate(datasets, tmp_path / "w2", learners, params, workers=2, on_fit=done.append)
    assert len(done) == 24 - 5  # only the missing fits ran
    write_results(two, tmp_path / "w2.csv")
    assert (tmp_path / "w1.csv").read_bytes() == (tmp_path / "w2.csv").read_bytes()
    lines = (tmp_path / "w2" / PARTIAL).read_text().splitlines()
    assert len(lines) == 24 and all(json.loads(line)["rows"] for line in lines)
    # a rerun does nothing; other settings are refused
    again = []
    evaluate(datasets, tmp_path / "w2", learners, params, workers=1, on_fit=again.append)
    assert again == []
    with pytest.raises(LearnerError, match="other settings"):
        evaluate(datasets, tmp_path / "w2", ["lut"], {}, workers=1)


def test_dask_local_cluster_gives_the_same_results(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    datasets = cohort_datasets(1)
    params = {"tpgmm": FAST_TPGMM}
    local = evaluate(datasets, tmp_path / "local", ["tpgmm"], params, workers=1)
    write_results(local, tmp_path / "local.csv")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        remote = evaluate(datasets, tmp_path / "dask", ["tpgmm"], params, dask_address=cluster.scheduler_address)
    write_results(remote, tmp_path / "dask.csv")
    assert (tmp_path / "local.csv").read_bytes() == (tmp_path / "dask.csv").read_bytes()


def test_excluded_variation_shrinks_the_protocol(tmp_path: Path) -> None:
    session = cohort_session(2, drop=(("far/none", 2), ("far/none", 4)))
    ds = dataset_from_session(session, seed=0)
    assert "far/none" in ds.excluded and "2 usable" in ds.excluded["far/none"]
    assert len(ds.variations) == 5
    tasks = plan_fits([("", ds)], ["tpgmm"])
    # without far/none: the unseen pairs differing in both factors that avoid it
    assert len(tasks) == 4 * 4
    rows = pd.DataFrame(evaluate([("", ds)], tmp_path, ["tpgmm"], {"tpgmm": FAST_TPGMM}))
    assert len(rows) == 4 * 4 * (3 + 8)  # 3 training variations: 3 held out + 8 unseen per fit
    assert "far/none" not in set(rows["variation"])


def test_two_files_of_one_pair_and_task_are_refused(tmp_path: Path) -> None:
    from learners.errors import DatasetError

    ds = cohort_dataset(1)
    with pytest.raises(DatasetError, match="one session file per pair and task"):
        evaluate([("", ds), ("", ds)], tmp_path, ["tpgmm"], {"tpgmm": FAST_TPGMM})


def test_learner_params_parse_and_errors() -> None:
    assert parse_learner_params(["tpgmm.n_components=3", "lut.cutoff_hz=2.5"], ["tpgmm", "lut"]) == {
        "tpgmm": {"n_components": 3},
        "lut": {"cutoff_hz": 2.5},
    }
    from learners.errors import PluginError

    for bad in (["n_components=3"], ["ridge.alpha=1"], ["tpgmm.k=1", "tpgmm.k=2"]):
        with pytest.raises(PluginError):
            parse_learner_params(bad, ["tpgmm", "lut"])


def test_conditioning_on_the_trial_own_task_points_is_the_default(tmp_path: Path) -> None:
    """τ̂ of an unseen trial = GMR of the TP-GMM conditioned by hand on that trial's aligned task-point kinematics."""
    from learners.base import TaskFrames
    from learners.evaluation import PROTOCOL_DEFAULTS, conditioning_frames, fit_learner, reconstruct
    from learners.gmm.gaussians import product_of_gaussians
    from learners.splits import generalisation_combinations, monte_carlo_samplings

    assert PROTOCOL_DEFAULTS["conditioning"] == "trial"
    ds = cohort_dataset(1)
    combo = generalisation_combinations(ds.levels())[0]
    sampling = monte_carlo_samplings(combo, ds.repetitions(), 4, 0)[0]
    learner = fit_learner(ds, "tpgmm", {"n_components": 2, "max_iter": 20}, combo, sampling)
    label = combo.unseen[0]
    demo = ds.variations[label].demos[1]
    tp = demo.task_points
    # b_new^(p) = [q_tp, q̇_tp, 0]; μ̂_k^(p) = μ_k^(p) + b^(p), Σ̂ = Σ; product over p; GMR q, q̇ -> τ
    b = np.concatenate([demo.q[tp], demo.qdot[tp], np.zeros_like(demo.q[tp])], axis=1)
    model = learner.model
    mu, cov = product_of_gaussians(model.means + b[None], model.covariances)
    x = np.hstack([demo.q, demo.qdot])
    i, o = slice(0, 20), slice(20, 30)
    logw = np.stack(
        [
            np.log(model.priors[k])
            - 0.5 * np.linalg.slogdet(cov[k][i, i])[1]
            - 0.5 * np.einsum("nf,fg,ng->n", x - mu[k][i], np.linalg.inv(cov[k][i, i]), x - mu[k][i])
            for k in range(model.n_components)
        ],
        axis=1,
    )
    w = np.exp(logw - logw.max(axis=1, keepdims=True))
    w /= w.sum(axis=1, keepdims=True)
    cond = [mu[k][o] + (x - mu[k][i]) @ np.linalg.solve(cov[k][i, i], cov[k][i, o]) for k in range(model.n_components)]
    want = sum(w[:, k : k + 1] * cond[k] for k in range(model.n_components))
    got = reconstruct(learner, ds, label, demo.repetition)
    assert np.allclose(got, want, rtol=1e-7, atol=1e-9)
    # the variation's mean frames are the option, and differ
    mean = conditioning_frames(ds, label, demo.repetition, "mean")
    own = conditioning_frames(ds, label, demo.repetition)
    assert isinstance(own, TaskFrames) and np.array_equal(own.q, demo.q[tp])
    assert not np.allclose(mean.q, own.q)
    assert not np.allclose(reconstruct(learner, ds, label, demo.repetition, "mean"), got)
    with pytest.raises(LearnerError, match="conditioning"):
        plan_fits([("", ds)], ["lut"], protocol={"conditioning": "median"})


def test_fit_records_and_progress_line(tmp_path: Path) -> None:
    import io

    from learners.fitlog import FitProgress, write_fits

    records: dict = {}
    evaluate(cohort_datasets(1), tmp_path, ["tpgmm"], {"tpgmm": {"k_range": [1, 2], "k_cap": 3, "max_iter": 5}},
             fit_records=records)  # fmt: skip
    assert len(records) == 24
    fits = pd.read_csv(write_fits(records, tmp_path / "fits.csv"))
    assert len(fits) == 24
    for _, r in fits.iterrows():
        bic = {int(k): v for k, v in json.loads(r["bic"]).items()}
        assert r["k"] == min(bic, key=bic.get) and max(bic) <= 3
        assert bool(r["k_at_cap"]) == (r["k"] == 3)
    # a resumed run keeps the records
    again: dict = {}
    evaluate(cohort_datasets(1), tmp_path, ["tpgmm"], {"tpgmm": {"k_range": [1, 2], "k_cap": 3, "max_iter": 5}},
             fit_records=again)  # fmt: skip
    assert again == records
    stream = io.StringIO()
    with FitProgress(10, 0, desc="fits", stream=stream) as bar:
        bar.update(5)
        bar.update(5)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("fits: 0/10") and "ETA" in lines[1] and lines[-1].startswith("fits: 10/10 (100 %)")
