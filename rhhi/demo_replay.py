"""`rhhi demo`'s last stage: an unseen trial replayed through the daemon with the trained model loaded.

The daemon runs on the simulated lab with the TP-GMM loaded over the control socket (model.load with
the new variation's task frames); the UDP datagrams a robot controller would get are caught and
compared with the batch prediction on the same ticks and with the ground truth. If the live run is
unusable, the recorded trial's ticks are replayed into the Predictor consumer instead, and the demo
says so.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from daq.errors import DaqError
from rhhi.demo_settings import OVERRUN_TOLERANCE, DemoResult, DemoSettings, say
from rhhi.simulated_daemon import (
    PredictionReceiver,
    TickCapture,
    replay_duration_s,
    run_simulated_daemon,
)


def stage_replay(
    result: DemoResult, settings: DemoSettings, evaluation: dict[str, Any], replay_label: str, progress: bool
) -> None:
    import numpy as np

    from daq.control import ControlClient
    from learners.online import install_predictor
    from learners.online.output import FLAG_RATE_LIMITED, INVALID_FLAGS
    from learners.registry import load_model

    model_path = result.models["tpgmm"]
    frames = evaluation["ds"].variations[replay_label].frames()
    say(
        f"[5/5] on-line: replaying the first trial of unseen variation {replay_label!r} through the daemon "
        f"with {model_path.name} loaded (model.load over the control socket, the variation's task frames)"
    )
    t0 = time.perf_counter()
    out = result.out / "replay"
    out.mkdir(parents=True, exist_ok=True)
    receiver = PredictionReceiver()
    receiver.start()
    capture = TickCapture()
    holder: dict[str, Any] = {}

    def load(daemon: Any, socket_path: Path) -> None:
        # this host is shared: a few late steps in a row only zero their own ticks (counted, reported)
        holder["predictor"] = install_predictor(daemon, overrun_tolerance=OVERRUN_TOLERANCE)
        with ControlClient(socket_path) as client:
            reply = client.request(
                "model.load",
                path=str(model_path),
                frames={"q": frames.q.tolist(), "qdot": frames.qdot.tolist(), "variation": replay_label},
            )
        if not reply.get("ok"):
            raise DaqError(f"model.load refused: {reply.get('error')}")

    duration, expected_ticks = replay_duration_s()
    source = "daemon + simulated lab (live)"
    try:
        reply, _, lab = run_simulated_daemon(
            out,
            settings.replay_speed,
            duration,
            progress=progress,
            before_script=load,
            consumers=(capture,),
            prediction_port=receiver.port,
            own_process=settings.own_process,
        )
        truth_at = lab.ground_truth_tau
        failure = ""
    except Exception as exc:  # fall back below; the note says why
        reply, truth_at, failure = None, None, f" ({type(exc).__name__}: {exc})"
    finally:
        time.sleep(0.2)
        receiver.close()
    predictor = holder.get("predictor")
    valid = [d for d in receiver.datagrams if not d.flags & INVALID_FLAGS]
    if predictor is None or len(valid) < expected_ticks // 2 or not all(d.t_ns in capture.q for d in valid):
        state = "" if predictor is None else f", predictor {predictor.state}"
        if predictor is not None and predictor.disabled_reason:
            state += f": {predictor.disabled_reason}"
        note = (
            f"replay: the live daemon run gave {len(valid)} on-line predictions of a {expected_ticks}-tick "
            f"trial{failure}{state}; replayed the recorded trial's ticks through the Predictor consumer instead"
        )
        result.notes.append(note)
        say(f"      note: {note}")
        source = "recorded trial replayed into the Predictor consumer (the live daemon run was unusable)"
        receiver, capture, predictor, truth_at, replay_path = replay_recorded_trial(
            result.session, replay_label, model_path, frames, out
        )
        reply = {"path": str(replay_path)}
        valid = [d for d in receiver.datagrams if not d.flags & INVALID_FLAGS]
    replay: dict[str, Any] = {
        "variation": replay_label,
        "source": source,
        "datagrams": len(receiver.datagrams),
        "valid": len(valid),
        "bad_datagrams": receiver.bad,
        "session": reply.get("path") if reply else None,
        "predictor": predictor.counters(),
        "in_order": [d.sequence for d in receiver.datagrams] == sorted(d.sequence for d in receiver.datagrams),
    }
    if valid:
        q = np.array([capture.q[d.t_ns] for d in valid])
        qdot = np.array([capture.qdot[d.t_ns] for d in valid])
        online = np.array([d.tau_hat for d in valid])
        ramped = np.array([bool(d.flags & FLAG_RATE_LIMITED) for d in valid])
        learner = load_model(model_path)
        batch = learner.reproduce(frames).predict(q, qdot)
        truth = np.array([truth_at(d.t_ns) for d in valid])
        rms_truth = float(np.sqrt(np.mean(truth**2)))
        replay.update(
            {
                "ticks_predicted": len(valid),
                # where the rate limit held the output to a ramp, the robot got less than the learner said
                "max_abs_online_minus_batch_nm": float(np.abs(online - batch)[~ramped].max(initial=0.0)),
                "rate_limited_ticks": int(ramped.sum()),
                "rmse_vs_truth_nm": float(np.sqrt(np.mean((online - truth) ** 2))),
                "rms_truth_nm": rms_truth,
                "clamped_ticks": int(sum(1 for d in valid if d.flags & 1)),
            }
        )
        holder.update(online=online, batch=batch, truth=truth, t=np.array([d.t_ns for d in valid]))
    else:
        result.notes.append("replay: no valid on-line predictions were received (see the predictor counters)")
    result.replay = replay
    result.timings_s["replay"] = time.perf_counter() - t0
    lat = replay["predictor"].get("tick_to_send_us", {})
    step = replay["predictor"].get("step_us", {})
    say(
        f"      {replay['datagrams']} datagrams received in order: {replay['in_order']}; "
        f"{replay['valid']} carried a prediction (the trial), state now {replay['predictor']['state']}"
    )
    if "rmse_vs_truth_nm" in replay:
        say(
            f"      on-line vs batch predict on the same ticks: max |Δτ̂| = "
            f"{replay['max_abs_online_minus_batch_nm']:.2e} N·m (the {replay['rate_limited_ticks']} ticks the "
            "rate limit ramped left out)"
        )
        say(
            f"      on-line vs ground truth: RMSE {replay['rmse_vs_truth_nm']:.3f} N·m "
            f"(ground-truth RMS {replay['rms_truth_nm']:.3f} N·m)"
        )
    if lat:
        say(
            f"      latency tick → datagram sent: p50 {lat['p50']:.0f} µs, p99 {lat['p99']:.0f} µs "
            f"(learner step p50 {step.get('p50', float('nan')):.0f} µs, p99 {step.get('p99', float('nan')):.0f} µs)"
        )
    counters = replay["predictor"]
    say(
        f"      steps over the step budget: {counters.get('overruns', 0)} "
        f"(tolerated: {OVERRUN_TOLERANCE} in a row); safety stops: {counters.get('safety_stops', 0)}"
        + (f" ({counters.get('disabled_reason')})" if counters.get("disabled_reason") else "")
    )
    evaluation["replay_arrays"] = holder


def replay_recorded_trial(
    session_path: Path, label: str, model_path: Path, frames: Any, out_dir: Path
) -> tuple[Any, ...]:
    """The first recorded trial of `label`, tick by tick at 100 Hz, into a Predictor (UDP to a loopback receiver).

    Writes out_dir/replay.mcap (/interaction, /events, /ground_truth/tau, /prediction/<learner>).
    Returns (receiver, capture, predictor, ground_truth(t_ns), mcap path).
    """
    import dataclasses

    import numpy as np

    from daq.config import PredictionConfig
    from daq.consumers import ConsumerSet
    from daq.recording import SessionWriter, read_session
    from daq.samples import InteractionSample
    from learners.online import Predictor

    session = read_session(session_path, raw=False)
    trial = next(t for t in session.trials if str(t.variation) == label and t.t_ns.size)
    receiver = PredictionReceiver()
    receiver.start()
    capture = TickCapture()
    path = out_dir / "replay.mcap"
    meta = {**session.metadata, "notes": f"rhhi demo: trial {trial.index} of {session_path} replayed on-line"}
    with SessionWriter(path, meta) as writer:
        predictor = Predictor(
            dataclasses.replace(PredictionConfig(), host="127.0.0.1", port=receiver.port),
            recorder=writer,
            overrun_tolerance=OVERRUN_TOLERANCE,
        )
        fan = ConsumerSet([capture, predictor])
        predictor.handle(
            {
                "cmd": "model.load",
                "path": str(model_path),
                "frames": {"q": frames.q.tolist(), "qdot": frames.qdot.tolist(), "variation": label},
            }
        )
        start_ns = int(trial.t_ns[0]) - 1
        writer.write_event("trial.start", start_ns, variation=label, repetition=trial.repetition)
        fan.event("trial.start", start_ns, {"variation": label, "repetition": trial.repetition})
        start = time.perf_counter()
        for i, t_ns in enumerate(trial.t_ns):
            due = start + i * 0.01  # at the daemon's 100 Hz
            now = time.perf_counter()
            if due > now:
                time.sleep(due - now)
            sample = InteractionSample(
                t_ns=int(t_ns),
                q=trial.q[i].copy(),
                qdot=trial.qdot[i].copy(),
                tau=trial.tau[i].copy(),
                wrenches=trial.wrenches[i].copy(),
            )
            fan.interaction(sample)
            writer.write_interaction(sample)
            if trial.tau_true is not None:
                writer.write_ground_truth(int(t_ns), trial.tau_true[i])
        stop_ns = int(trial.t_ns[-1]) + 1
        fan.event("trial.stop", stop_ns, {})
        writer.write_event("trial.stop", stop_ns)
        time.sleep(0.2)
        receiver.close()
        predictor.close()
    truth = {int(t): trial.tau_true[i] for i, t in enumerate(trial.t_ns)}
    return receiver, capture, predictor, lambda t_ns: truth.get(int(t_ns), np.full(10, np.nan)), path
