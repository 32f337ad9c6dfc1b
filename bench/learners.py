"""Benchmark of the learner numerics: EM against scikit-learn, the TP-GMM BIC fit, step latency, batch rate.

Run:  .venv/bin/python bench/learners.py [--repeats 3] [--quick] [--baseline /tmp/base]

Prints medians and ratios against in-process baselines (scikit-learn's
GaussianMixture and NearestNeighbors, the numpy paths of the compiled kernels, and
with --baseline the LUT step of another tree) measured in the same run. Step
latencies are taken round-robin in chunks of 1000 calls per variant, so a change
of load hits every variant alike. BLAS runs on one thread unless
OPENBLAS_NUM_THREADS is set: on a shared machine a second BLAS thread mostly
waits for a busy core.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
# this file is bench/learners.py: keep its directory from shadowing the `learners` package
_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]

import argparse  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from learners.base import Demonstration, TaskFrames  # noqa: E402
from learners.gmm import GMM, select_tpgmm  # noqa: E402
from learners.testing import synthetic_demonstrations  # noqa: E402
from plugins.lut import Lut  # noqa: E402
from plugins.tpgmm import IN_IDX, OUT_IDX, TpGmm, demonstrations_as_frames, frame_offsets  # noqa: E402


def paper_size_demos() -> tuple[list[Demonstration], list[Demonstration]]:
    """12 training trials x 1500 samples, D = 10, P = 5 (6 variations x 2), and 2 trials of an unseen one."""
    demos = synthetic_demonstrations(
        variations=tuple("ABCDEFG"), n_repetitions=2, n_samples=1500, n_task_points=5, seed=0, noise=0.05
    )
    return [d for d in demos if d.variation != "G"], [d for d in demos if d.variation == "G"]


def hw_sim_demos() -> tuple[list[Demonstration], list[Demonstration]] | None:
    """One pair's reach_cup task from hw_sim's cohort: 4 variations to train, 2 unseen (None if unavailable)."""
    try:
        from hw_sim import scenario
    except Exception:
        return None
    try:
        pair = scenario.make_cohort(1, 0)[0]
        trials = scenario.generate_task(pair, "reach_cup")
    except Exception as exc:  # the cohort is being written in parallel
        print(f"  (hw_sim cohort not usable: {type(exc).__name__}: {exc})")
        return None
    demos = [
        Demonstration(
            t=tr.t,
            q=tr.q,
            qdot=tr.qdot,
            tau=tr.tau,
            task_points=np.asarray(tr.task_points),
            variation=str(tr.variation.index),
            repetition=tr.repetition,
        )
        for tr in trials
    ]
    labels = list(dict.fromkeys(d.variation for d in demos))
    unseen = {labels[0], labels[-1]}
    return [d for d in demos if d.variation not in unseen], [d for d in demos if d.variation == labels[-1]]


def timed(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def heldout_rmse(model, held: list[Demonstration]) -> float:
    frames = TaskFrames.mean_of(held)
    gmr = model.condition(frame_offsets(frames.q, frames.qdot)).gmr(IN_IDX, OUT_IDX)
    return float(np.mean([np.sqrt(np.mean((gmr.predict(np.hstack([d.q, d.qdot])) - d.tau) ** 2)) for d in held]))


def bench_em(train: list[Demonstration], repeats: int) -> None:
    from sklearn.mixture import GaussianMixture

    from learners.gmm import em_kernels

    X = np.concatenate([np.hstack([d.q, d.qdot, d.tau]) for d in train])
    t0 = time.perf_counter()
    compiled = em_kernels.load()  # numba compiles (or loads from its cache) here, outside the timing
    print(f"\n(EM kernels: {'numba, loaded in %.1f s' % (time.perf_counter() - t0) if compiled else 'numpy path'})")
    print(f"\n[1] EM, K = 10, X {X.shape}, tol 1e-3, k-means++ init, {repeats} seeds")
    ours_t, ours_ll, sk_t, sk_ll, iters = [], [], [], [], []
    for seed in range(repeats):
        t0 = time.perf_counter()
        g = GMM.fit(X, 10, tol=1e-3, init="kmeans++", random_state=seed, max_iter=300)
        ours_t.append(time.perf_counter() - t0)
        ours_ll.append(g.score(X))
        iters.append(g.fit_info["n_iter"])
        t0 = time.perf_counter()
        sk = GaussianMixture(10, tol=1e-3, init_params="k-means++", random_state=seed, max_iter=300).fit(X)
        sk_t.append(time.perf_counter() - t0)
        sk_ll.append(sk.score(X))
        iters.append(sk.n_iter_)
    mo, ms = statistics.median(ours_t), statistics.median(sk_t)
    print(
        f"  GMM.fit          median {mo:7.2f} s   mean log-lik median {statistics.median(ours_ll):.3f}"
        f"  (iterations {iters[0::2]})"
    )
    print(
        f"  sklearn GMM      median {ms:7.2f} s   mean log-lik median {statistics.median(sk_ll):.3f}"
        f"  (iterations {iters[1::2]})"
    )
    print(
        f"  speed-up {ms / mo:.1f}x; per-iteration speed-up "
        f"{(ms / np.median(iters[1::2])) / (mo / np.median(iters[0::2])):.1f}x"
    )


def bench_tpgmm_fit(
    name: str, train: list[Demonstration], held: list[Demonstration], repeats: int, kmeans: bool = False
) -> TpGmm:
    data = demonstrations_as_frames(train)
    n, p = data.data.shape[0], data.n_frames
    print(f"\n[2] TP-GMM fit with BIC over K = 1..12 ({name}: {len(train)} trials, {n} samples, P = {p})")
    from learners.gmm import em as em_module

    t_fast, learner = timed(lambda: TpGmm().fit(train), repeats)
    fast = learner.model
    kernels = em_module.use_kernels
    em_module.use_kernels = False  # the same fit on the numpy path: the in-process baseline of the kernels
    try:
        t_plain, plain = timed(lambda: TpGmm().fit(train).model, 1)
    finally:
        em_module.use_kernels = kernels
    e_fast, e_plain = heldout_rmse(fast, held), heldout_rmse(plain, held)
    print(
        f"  tpgmm defaults (BIC on all samples, bracketing), EM kernels {'on' if kernels else 'off (numba missing)'}"
        f" median {t_fast:6.2f} s  K = {fast.n_components:2d}  held-out RMSE {e_fast:.4f} N·m"
    )
    print(
        f"  the same on the numpy path (no compiled EM kernels)  {t_plain:13.2f} s  "
        f"K = {plain.n_components:2d}  held-out RMSE {e_plain:.4f} N·m"
    )
    print(f"  speed-up {t_plain / t_fast:.1f}x; held-out error ratio kernels/numpy {e_fast / e_plain:.4f}")
    if kmeans:
        t_km, (km, _) = timed(lambda: select_tpgmm(data, range(1, 13), tol=1e-4, init="kmeans++", random_state=0), 1)
        print(
            f"  (for reference: k-means++ init, all samples, {t_km:.2f} s, K = {km.n_components}, "
            f"held-out RMSE {heldout_rmse(km, held):.4f} N·m)"
        )
    return learner


def percentile_us(samples: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(samples) * 1e6, q))


def baseline_lut(root: str) -> type:
    """The Lut class of the tree at root (its plugins.lut and plugins.lut_kernels), imported beside this tree's."""
    saved = {m: sys.modules.pop(m) for m in list(sys.modules) if m == "plugins" or m.startswith("plugins.")}
    sys.path.insert(0, os.path.abspath(root))
    try:
        import plugins.lut as other

        other.lut_kernels.load()
        return other.Lut
    finally:
        sys.path.remove(os.path.abspath(root))
        for m in [m for m in sys.modules if m == "plugins" or m.startswith("plugins.")]:
            del sys.modules[m]
        sys.modules.update(saved)


def bench_step(
    learner: TpGmm, train: list[Demonstration], held: list[Demonstration], n_calls: int, baseline: str | None = None
) -> None:
    from scipy.spatial import cKDTree
    from sklearn.neighbors import NearestNeighbors

    print(f"\n[3] step latency over {n_calls} calls each (one sample, (10,) + (10,) -> (10,)), round-robin")
    demo = held[0]
    frames = TaskFrames.mean_of(held)
    rows = [(demo.q[i % demo.n_samples].copy(), demo.qdot[i % demo.n_samples].copy()) for i in range(n_calls)]

    tp = learner.reproduce(frames)
    lut_model = Lut().fit(train)
    lut = lut_model.reproduce(frames)
    lut_search = lut_model.reproduce(frames)  # the compiled search alone, the step's numpy around it
    lut_search._state = None
    lut_numpy = lut_model.reproduce(frames)  # the same search without the compiled kernels (plugins.lut_kernels)
    lut_numpy._state = None
    lut_numpy._index._kernel = None
    X = np.concatenate([np.hstack([d.q, d.qdot]) for d in train])
    nn = NearestNeighbors(n_neighbors=1).fit(X)
    tree = cKDTree(X)
    steps = {
        "tpgmm step": tp.step,
        "lut step": lut.step,
        "lut step, search kernel only": lut_search.step,
        "lut step, numpy search": lut_numpy.step,
    }
    if baseline is not None:
        steps[f"lut step, {baseline}"] = baseline_lut(baseline)().fit(train).reproduce(frames).step
    steps["cKDTree.query alone"] = lambda q, qd: tree.query(np.concatenate([q, qd]), k=1)
    steps["sklearn 1-NN (baseline)"] = lambda q, qd: nn.kneighbors(np.concatenate([q, qd])[None])
    results: dict[str, list[float]] = {name: [] for name in steps}
    quiet: dict[str, list[float]] = {name: [] for name in steps}  # the calls without a context switch
    clock = time.perf_counter
    usage = resource.getrusage
    who = getattr(resource, "RUSAGE_THREAD", resource.RUSAGE_SELF)
    chunk = 1000
    for a in range(0, n_calls, chunk):  # round-robin: every variant sees the same spells of load
        for name, step in steps.items():
            out, alone = results[name], quiet[name]
            for q, qd in rows[a : a + chunk]:
                r0 = usage(who)
                t0 = clock()
                step(q, qd)
                t = clock() - t0
                r1 = usage(who)
                out.append(t)
                if r1.ru_nivcsw == r0.ru_nivcsw and r1.ru_nvcsw == r0.ru_nvcsw:
                    alone.append(t)
    base = percentile_us(results["sklearn 1-NN (baseline)"], 99)
    lut50, lut99 = percentile_us(results["lut step"], 50), percentile_us(results["lut step"], 99)
    for name, xs in results.items():
        p50, p99 = percentile_us(xs, 50), percentile_us(xs, 99)
        print(
            f"  {name:30s} median {p50:8.1f} us  p99 {p99:8.1f} us  (sklearn p99 / p99 = {base / p99:4.0f}x; "
            f"/ lut step: median {p50 / lut50:4.2f}x, p99 {p99 / lut99:4.2f}x; without a context switch "
            f"({100 * (1 - len(quiet[name]) / len(xs)):.2f} % had one): p99 {percentile_us(quiet[name], 99):8.1f} us)"
        )
    print(
        f"  (K = {learner.model.n_components} for the TP-GMM; LUT compiled step: "
        f"{'numba' if lut._state is not None and lut._index._kernel is not None else 'not available (numba missing)'})"
    )


def bench_batch(learner: TpGmm, train: list[Demonstration], held: list[Demonstration], repeats: int) -> None:
    from scipy.spatial import cKDTree

    frames = TaskFrames.mean_of(held)
    tp = learner.reproduce(frames)
    lut = Lut().fit(train).reproduce(frames)
    q = np.concatenate([d.q for d in train])
    qd = np.concatenate([d.qdot for d in train])
    hq = np.concatenate([d.q for d in held])
    hqd = np.concatenate([d.qdot for d in held])
    tree = cKDTree(np.hstack([q, qd]))
    print(f"\n[4] batch predict over the {q.shape[0]} training samples and the {hq.shape[0]} unseen-variation samples")
    from learners.gmm import gmr as gmr_module
    from learners.gmm import gmr_kernels

    t0 = time.perf_counter()
    compiled = gmr_module.use_kernels and gmr_kernels.load()
    if compiled:
        gmr_kernels.warm_up()  # numba compiles (or loads from its cache) here, outside the timing
    print(f"  (GMR kernel: {'numba, loaded in %.1f s' % (time.perf_counter() - t0) if compiled else 'numpy path'})")
    for name, (a, b) in (("training", (q, qd)), ("unseen", (hq, hqd))):
        # the compiled GMR and its numpy path alternately, thread CPU time: the ratio holds under load
        times: dict[bool, list[float]] = {True: [], False: []}
        same = 0.0
        for _ in range(repeats):
            outs = {}
            for kernels in (True, False):
                gmr_module.use_kernels = kernels and bool(compiled)
                t0 = time.thread_time()
                outs[kernels] = tp.predict(a, b)
                times[kernels].append(time.thread_time() - t0)
            gmr_module.use_kernels = bool(compiled)
            same = max(same, float(np.abs(outs[True] - outs[False]).max() / np.abs(outs[False]).max()))
        n = a.shape[0]
        fast, plain = statistics.median(times[True]), statistics.median(times[False])
        print(
            f"  tpgmm predict ({name:8s})    median {fast * 1e3:7.1f} ms CPU = {n / fast / 1e6:5.2f} million samples/s"
            f"; numpy path {n / plain / 1e6:5.2f} M/s: {plain / fast:.2f}x (largest difference {same:.1e} relative)"
        )
    for name, fn, n in (
        ("lut predict (training)", lambda: lut.predict(q, qd), q.shape[0]),
        ("lut predict (unseen)", lambda: lut.predict(hq, hqd), hq.shape[0]),
        ("cKDTree.query (unseen)", lambda: tree.query(np.hstack([hq, hqd]), k=1), hq.shape[0]),
    ):
        t, _ = timed(fn, repeats)
        print(f"  {name:26s} median {t * 1e3:7.1f} ms  = {n / t / 1e6:5.2f} million samples/s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="repetitions (medians are reported)")
    ap.add_argument("--quick", action="store_true", help="skip the scikit-learn EM comparison")
    ap.add_argument("--kmeans", action="store_true", help="also time the k-means++-initialised BIC search")
    ap.add_argument("--baseline", metavar="TREE", help="another tree whose LUT step [3] also times, in this process")
    ap.add_argument("--only", choices=("step", "batch"), help="only [3] or [4] (after one TP-GMM fit)")
    ap.add_argument("--n-components", type=int, help="with --only: the TP-GMM's K (default: by BIC, as tpgmm)")
    args = ap.parse_args()
    if args.baseline is not None and not os.path.isfile(os.path.join(args.baseline, "plugins", "lut.py")):
        print(f"learners.py: --baseline: no plugins/lut.py in {args.baseline}", file=sys.stderr)
        raise SystemExit(2)
    print(
        f"load average before: {os.getloadavg()}  (2 cores shared with other work; BLAS threads: "
        f"{os.environ.get('OPENBLAS_NUM_THREADS')})"
    )
    train, held = paper_size_demos()
    if args.only is not None:
        learner = TpGmm(n_components=args.n_components).fit(train)
        if args.only == "step":
            bench_step(learner, train, held, 20000, args.baseline)
        else:
            bench_batch(learner, train, held, 10)
        print(f"\nload average after: {os.getloadavg()}")
        return
    if not args.quick:
        bench_em(train, args.repeats)
    learner = bench_tpgmm_fit("synthetic paper-size", train, held, args.repeats, kmeans=args.kmeans)
    bench_step(learner, train, held, 20000, args.baseline)
    bench_batch(learner, train, held, 10)
    sim = hw_sim_demos()
    if sim is not None:
        bench_tpgmm_fit("hw_sim cohort, pair 0, reach_cup", *sim, repeats=1)
    print(f"\nload average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
