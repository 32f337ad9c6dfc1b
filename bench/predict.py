"""Benchmark of on-line prediction: latency from a tick's InteractionSample to its UDP datagram leaving, TP-GMM and LUT.

Run:  .venv/bin/python bench/predict.py [--seconds 20] [--quick]

Where it is measured: on the `learners.online.Predictor` consumer fed at a real
100 Hz (ticks paced by time.perf_counter, as the daemon's processing thread
hands them over), with a receiver on 127.0.0.1 checking that every datagram
arrives in order. Latency = `on_interaction` entry → `sendto` returned (the
Predictor's own tick_to_send ring, real ns). Not in the running daemon: its
simulated session did not yet give usable trials when this was written, so the
device threads' load is not included (the learner step and the sink are).

Baselines in the same run: a bare `sendto` of a 116-byte datagram in a tight
loop, and the same 100 Hz pacing running only `step` + encode + `sendto` (no
safety checks, flags or counters), so the Predictor's own overhead shows.
Models: TP-GMM (K fixed at 6) and LUT fitted on one hw_sim pair's reach_cup
task (4 variations), replaying trials of an unseen variation.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]  # bench/ must not shadow packages

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import socket  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from daq.config import PredictionConfig  # noqa: E402
from daq.samples import InteractionSample  # noqa: E402
from learners.base import Demonstration, TaskFrames  # noqa: E402
from learners.online import Predictor  # noqa: E402
from learners.online import output as out  # noqa: E402
from learners.registry import create_learner  # noqa: E402


def cohort_demos() -> tuple[list[Demonstration], list[Demonstration], str]:
    """hw_sim pair 1, reach_cup: the first 4 variations to train on, the last as the unseen one."""
    from hw_sim import scenario

    pair = scenario.make_cohort(1, 0)[0]
    trials = scenario.generate_task(pair, "reach_cup")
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
    train = [d for d in demos if d.variation in labels[:4]]
    unseen = [d for d in demos if d.variation == labels[-1]]
    return train, unseen, "hw_sim pair 1 reach_cup"


class Receiver(threading.Thread):
    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.sequences: list[int] = []
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                data = self.sock.recv(256)
            except TimeoutError:
                continue
            self.sequences.append(out.decode_datagram(data).sequence)


def pct(values: np.ndarray) -> str:
    return (
        f"p50 {np.percentile(values, 50):7.1f} µs  p99 {np.percentile(values, 99):7.1f} µs  max {values.max():8.1f} µs"
    )


def bench_learner(name: str, learner, unseen: list[Demonstration], seconds: float) -> dict[str, float]:
    frames = TaskFrames.mean_of(unseen)
    receiver = Receiver()
    receiver.start()
    config = dataclasses.replace(PredictionConfig(), host="127.0.0.1", port=receiver.port, torque_limits_nm=(1e6,) * 10)
    predictor = Predictor(config, overrun_tolerance=10**9)  # count late steps, never stop: this is a bench
    predictor.use_learner(learner, frames={"q": frames.q.tolist(), "qdot": frames.qdot.tolist()})
    q = np.concatenate([d.q for d in unseen])
    qdot = np.concatenate([d.qdot for d in unseen])
    n = int(seconds * 100)
    samples = [
        InteractionSample(
            t_ns=i * 10_000_000,
            q=q[i % len(q)].copy(),
            qdot=qdot[i % len(q)].copy(),
            tau=np.zeros(10),
            wrenches=np.zeros((3, 6)),
        )
        for i in range(n)
    ]
    predictor.on_event("trial.start", 0, {"variation": "unseen", "repetition": 1})
    lat = np.empty(n)
    late = 0
    start = time.perf_counter()
    for i, sample in enumerate(samples):
        due = start + i * 0.01
        now = time.perf_counter()
        if due > now:
            time.sleep(due - now)
        elif now - due > 0.01:
            late += 1
        predictor.on_interaction(sample)
        lat[i] = predictor._send_ns[i % len(predictor._send_ns)] / 1e3
    predictor.on_event("trial.stop", 0, {})
    time.sleep(0.3)
    receiver.stop.set()
    receiver.join()
    predictor.close()
    in_order = receiver.sequences == list(range(n))
    print(
        f"  {name:6s} Predictor, tick → datagram sent   {pct(lat)}   ({n} ticks at 100 Hz, "
        f"{len(receiver.sequences)} received {'in order' if in_order else 'NOT in order'}, "
        f"state {predictor.state}, {late} ticks >10 ms late)"
    )

    # baseline: the same pacing, a bare step + encode + sendto (no safety checks, no flags, no counters)
    rep = learner.reproduce(frames)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    address = ("127.0.0.1", receiver.port)
    m = min(n, 1000)
    bare = np.empty(m)
    start = time.perf_counter()
    for i in range(m):
        due = start + i * 0.01
        now = time.perf_counter()
        if due > now:
            time.sleep(due - now)
        t0 = time.perf_counter_ns()
        tau = rep.step(samples[i].q, samples[i].qdot)
        sock.sendto(out.encode_datagram(i, 0, 0, tau, 0), address)
        bare[i] = (time.perf_counter_ns() - t0) / 1e3
    sock.close()
    print(f"  {name:6s} bare step + sendto, same pacing    {pct(bare)}   (baseline)")
    return {
        "p50": float(np.percentile(lat, 50)),
        "p99": float(np.percentile(lat, 99)),
        "bare_p50": float(np.percentile(bare, 50)),
        "bare_p99": float(np.percentile(bare, 99)),
        "overruns": predictor.overruns,
    }


def bench_sendto(n: int = 2000) -> float:
    receiver = Receiver()
    receiver.start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    data = out.encode_datagram(0, 0, 0, np.zeros(10), 0)
    lat = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        sock.sendto(data, ("127.0.0.1", receiver.port))
        lat[i] = (time.perf_counter_ns() - t0) / 1e3
        if i % 50 == 0:
            time.sleep(0.001)
    receiver.stop.set()
    receiver.join()
    sock.close()
    print(f"  bare sendto of one 116-byte datagram (baseline) {pct(lat)}")
    return float(np.percentile(lat, 50))


class _Stamp:
    """A daemon consumer ahead of the predictor: when each InteractionSample reached the consumers."""

    name = "bench-stamp"

    def __init__(self) -> None:
        self.t = 0

    def on_interaction(self, sample) -> None:
        self.t = time.perf_counter_ns()

    def on_raw(self, sample) -> None: ...
    def on_event(self, kind, host_ns, fields) -> None: ...
    def on_diagnostics(self, host_ns, diagnostics) -> None: ...
    def close(self) -> None: ...


class _Collect(_Stamp):
    """After the predictor: sample handed to the consumers → its datagram sent, for predicted ticks."""

    name = "bench-collect"

    def __init__(self, stamp: _Stamp, predictor) -> None:
        super().__init__()
        self.stamp, self.predictor, self.latencies_us = stamp, predictor, []

    def on_interaction(self, sample) -> None:
        last = self.predictor.last
        if last is not None and last[2] & out.INVALID_FLAGS == 0:
            self.latencies_us.append((self.predictor.last_sent_timer_ns - self.stamp.t) / 1e3)


def bench_in_daemon(name: str, learner, frames: TaskFrames, folder: str, duration_s: float) -> None:
    """The running daemon on the simulated lab at speed 1 (full sensor rate), `learner` loaded by model.load."""
    import tempfile

    from daq.control import ControlClient
    from learners.online import install_predictor
    from learners.task_frames import frames_to_json
    from rhhi.simulated_daemon import run_simulated_daemon

    model = learner.save(os.path.join(folder, f"{name}.npz"))
    stamp = _Stamp()
    holder = {}
    receiver = Receiver()
    receiver.start()

    def load(daemon, socket_path) -> None:
        predictor = install_predictor(daemon, overrun_tolerance=10**9)
        collect = _Collect(stamp, predictor)
        daemon.consumers.add(collect)
        holder.update(predictor=predictor, collect=collect, daemon=daemon)
        with ControlClient(socket_path) as client:
            reply = client.request("model.load", path=str(model), frames=frames_to_json(frames))
        assert reply.get("ok"), reply

    with tempfile.TemporaryDirectory() as out_dir:
        run_simulated_daemon(
            __import__("pathlib").Path(out_dir),
            1.0,
            duration_s,
            progress=False,
            before_script=load,
            consumers=(stamp,),
            prediction_port=receiver.port,
        )
    receiver.stop.set()
    receiver.join()
    lat = np.array(holder["collect"].latencies_us)
    predictor = holder["predictor"]
    diag = np.array(getattr(holder["daemon"].diagnostics, "latencies_ns", []) or [0]) / 1e3
    if lat.size == 0:
        print(f"  {name:6s} in the daemon: no predicted ticks ({predictor.counters()})")
        return
    print(
        f"  {name:6s} in the daemon, sample → datagram sent {pct(lat)}   ({lat.size} predicted ticks, "
        f"{len(receiver.sequences)} datagrams, {predictor.overruns} late steps; the daemon's own last input → "
        f"sample p50 {np.percentile(diag, 50):.0f} µs)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="seconds of 100 Hz ticks per learner")
    parser.add_argument("--quick", action="store_true", help="3 s per learner")
    parser.add_argument(
        "--daemon",
        action="store_true",
        help="also measure in the running daemon on the simulated lab at full sensor rate "
        "(speed 1, the first trial of the scripted session)",
    )
    args = parser.parse_args()
    seconds = 3.0 if args.quick else args.seconds
    train, unseen, what = cohort_demos()
    print(f"on-line prediction latency ({what}: {len(train)} training trials, {len(unseen)} unseen trials replayed)")
    t0 = time.perf_counter()
    tpgmm = create_learner("tpgmm", n_components=6).fit(train)
    lut = create_learner("lut").fit(train)
    print(f"  (fitted TP-GMM K=6 and LUT in {time.perf_counter() - t0:.1f} s)")
    bench_sendto()
    results = {
        name: bench_learner(name, learner, unseen, seconds) for name, learner in (("tpgmm", tpgmm), ("lut", lut))
    }
    if args.daemon:
        import tempfile

        from rhhi.simulated_daemon import replay_duration_s

        duration, _ = replay_duration_s()
        print(
            f"\nin the running daemon (simulated lab, speed 1, {duration:.1f} s of the scripted session; the "
            f"unseen variation's frames applied to its first trial)"
        )
        with tempfile.TemporaryDirectory() as folder:
            for name, learner in (("tpgmm", tpgmm), ("lut", lut)):
                bench_in_daemon(name, learner, TaskFrames.mean_of(unseen), folder, duration)
    for name, r in results.items():
        verdict = "meets" if r["p99"] <= 1000.0 else "MISSES"
        print(
            f"  {name}: p99 {r['p99']:.1f} µs {verdict} the 1 ms target; Predictor/bare at p50 "
            f"{r['p50'] / r['bare_p50']:.2f}x, at p99 {r['p99'] / r['bare_p99']:.2f}x; "
            f"{r['overruns']} steps over the 5 ms budget"
        )


if __name__ == "__main__":
    main()
