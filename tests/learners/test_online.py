"""learners.online (predictor, output): on-line step equals batch predict, every tick's UDP datagram, safety stops."""

from __future__ import annotations

import dataclasses
import json
import socket
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.config import LabConfig, PredictionConfig
from daq.consumers import Consumer, ConsumerSet
from daq.errors import ControlError, DaqError, PredictionError, ProtocolError
from daq.recording import SessionWriter, read_session
from daq.samples import InteractionSample
from learners.base import Learner, Reproducer, TaskFrames
from learners.online import output as out
from learners.online.predictor import Predictor, parse_frames
from learners.registry import create_learner
from learners.task_frames import frames_to_json, store_task_frames, stored_task_frames
from learners.testing import synthetic_demonstrations

T0_NS = 5_000_000_000
BIG_LIMITS = (1e6,) * 10


# --------------------------------------------------------------------------- helpers


@pytest.fixture(scope="module")
def demos():
    return synthetic_demonstrations(variations=("A", "B", "C", "D"), n_repetitions=2, n_samples=120, seed=3)


@pytest.fixture(scope="module")
def model_files(demos, tmp_path_factory):
    """tpgmm and lut fitted on variations A-C (D unseen), with their task frames stored, saved as model files."""
    train = [d for d in demos if d.variation != "D"]
    folder = tmp_path_factory.mktemp("models")
    files = {}
    for name, params in (("tpgmm", {"n_components": 3}), ("lut", {})):
        learner = create_learner(name, **params).fit(train)
        store_task_frames(learner, train)
        files[name] = learner.save(folder / f"{name}.npz")
    return files


@pytest.fixture
def receiver():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    yield sock
    sock.close()


def config_for(receiver, **changes) -> PredictionConfig:
    port = receiver.getsockname()[1]
    # a generous step budget unless a test is about it: a loaded CI host must not trip a safety stop
    # and no rate limit unless a test is about it: these compare the sent τ̂ with the learner's own
    values = {
        "host": "127.0.0.1",
        "port": port,
        "torque_limits_nm": BIG_LIMITS,
        "step_budget_ms": 1000.0,
        "rate_limit_nm_per_s": None,
        **changes,
    }
    return dataclasses.replace(PredictionConfig(), **values)


def ticks(q, qdot, start=0):
    """InteractionSamples of one trial on the 100 Hz grid."""
    return [
        InteractionSample(
            t_ns=T0_NS + (start + i) * 10_000_000,
            q=q[i].copy(),
            qdot=qdot[i].copy(),
            tau=np.zeros(10),
            wrenches=np.zeros((3, 6)),
        )
        for i in range(q.shape[0])
    ]


def receive(sock, n):
    got = []
    for _ in range(n):
        got.append(out.decode_datagram(sock.recv(4096)))
    return got


def run_trial(predictor, demo, variation, repetition=1):
    predictor.on_event("trial.start", T0_NS, {"variation": variation, "repetition": repetition})
    samples = ticks(demo.q, demo.qdot)
    for s in samples:
        predictor.on_interaction(s)
    predictor.on_event("trial.stop", samples[-1].t_ns + 1, {})
    return samples


class Collect(Consumer):
    """What acquisition hands on: every tick reaches the other consumers."""

    name = "collect"

    def __init__(self):
        self.ticks = []

    def on_interaction(self, sample):
        self.ticks.append(sample.t_ns)


# --------------------------------------------------------------------------- on-line == batch


@pytest.mark.parametrize("learner", ["tpgmm", "lut"])
def test_online_step_over_a_replayed_trial_equals_batch_predict(learner, model_files, demos, receiver, tmp_path):
    unseen = next(d for d in demos if d.variation == "D")
    frames = TaskFrames.from_demonstration(unseen)
    path = tmp_path / "session.mcap"
    with SessionWriter(path, {"pair": "1", "task": "cup"}) as writer:
        predictor = Predictor(config_for(receiver), recorder=writer)
        info = predictor.handle_command(
            {
                "cmd": "model.load",
                "path": str(model_files[learner]),
                "frames": {**frames_to_json(frames), "variation": "D"},
            }
        )
        assert info["learner"] == learner and info["variations"] == ["A", "B", "C"]
        samples = run_trial(predictor, unseen, "D")
        predictor.close()
    datagrams = receive(receiver, len(samples))
    online = np.array([d.tau_hat for d in datagrams])

    from learners.registry import load_model

    batch = load_model(model_files[learner]).reproduce(frames).predict(unseen.q, unseen.qdot)
    assert all(d.flags == 0 for d in datagrams)
    np.testing.assert_allclose(online, batch, rtol=1e-9, atol=1e-9)
    assert np.abs(batch).max() > 0.1  # a real prediction, not zeros

    recorded = read_session(path).predictions[learner]
    np.testing.assert_array_equal(recorded["t_ns"], [s.t_ns for s in samples])
    np.testing.assert_allclose(recorded["tau_hat"], batch, atol=1e-3)  # the recording keeps mN·m


def test_a_training_variation_is_conditioned_on_its_stored_frames(model_files, demos, receiver):
    predictor = Predictor(config_for(receiver))
    predictor.load(model_files["tpgmm"])
    demo = next(d for d in demos if d.variation == "B")
    samples = run_trial(predictor, demo, "B")
    online = np.array([d.tau_hat for d in receive(receiver, len(samples))])

    from learners.registry import load_model

    learner = load_model(model_files["tpgmm"])
    stored = stored_task_frames(learner.provenance)["B"]
    mean_b = TaskFrames.mean_of([d for d in demos if d.variation == "B"])
    np.testing.assert_allclose(stored.q, mean_b.q)
    np.testing.assert_allclose(online, learner.reproduce(stored).predict(demo.q, demo.qdot), rtol=1e-9, atol=1e-9)


def test_every_tick_gets_a_datagram_in_order_with_flags_saying_why(model_files, demos, receiver):
    predictor = Predictor(config_for(receiver))
    demo = next(d for d in demos if d.variation == "A")
    before = ticks(demo.q[:5], demo.qdot[:5], start=0)
    for s in before:  # no model yet
        predictor.on_interaction(s)
    predictor.load(model_files["lut"])
    idle = ticks(demo.q[:5], demo.qdot[:5], start=5)
    for s in idle:  # a model, but no trial
        predictor.on_interaction(s)
    predictor.on_event("trial.start", T0_NS, {"variation": "Z", "repetition": 1})  # no frames for Z
    unknown = ticks(demo.q[:5], demo.qdot[:5], start=10)
    for s in unknown:
        predictor.on_interaction(s)
    predictor.on_event("trial.stop", T0_NS, {})
    trial = run_trial(predictor, demo, "A")
    sent = before + idle + unknown + trial
    got = receive(receiver, len(sent))
    assert [d.sequence for d in got] == list(range(len(sent)))
    assert [d.t_ns for d in got] == [s.t_ns for s in sent]
    assert {d.flags for d in got[:5]} == {out.FLAG_NO_MODEL}
    assert {d.flags for d in got[5:10]} == {out.FLAG_IDLE}
    assert {d.flags for d in got[10:15]} == {out.FLAG_NO_FRAMES}
    assert all(not d.tau_hat.any() and not d.valid for d in got[:15])
    assert all(d.valid and d.flags == 0 for d in got[15:])
    assert predictor.counters()["udp"]["sent"] == len(sent)


def test_clamped_to_the_configured_limits_and_flagged(model_files, demos, receiver):
    limits = np.full(10, 0.05)
    predictor = Predictor(dataclasses.replace(config_for(receiver), torque_limits_nm=tuple(limits)))
    predictor.load(model_files["tpgmm"])
    demo = next(d for d in demos if d.variation == "A")
    samples = run_trial(predictor, demo, "A")
    got = receive(receiver, len(samples))
    assert all(np.all(np.abs(d.tau_hat) <= limits + 1e-12) for d in got)
    clamped = [d for d in got if d.flags & out.FLAG_CLAMPED]
    assert clamped and all(d.valid for d in clamped)
    assert any(np.isclose(np.abs(d.tau_hat), 0.05).any() for d in clamped)
    assert predictor.clamped == len(clamped)


def test_non_finite_input_is_flagged_for_that_tick_only(model_files, demos, receiver):
    predictor = Predictor(config_for(receiver))
    predictor.load(model_files["lut"])
    demo = next(d for d in demos if d.variation == "A")
    predictor.on_event("trial.start", T0_NS, {"variation": "A", "repetition": 1})
    samples = ticks(demo.q[:3], demo.qdot[:3])
    samples[1].q[4] = np.nan
    for s in samples:
        predictor.on_interaction(s)
    got = receive(receiver, 3)
    assert [d.flags for d in got] == [0, out.FLAG_BAD_INPUT, 0]
    assert predictor.state == "predicting"


# --------------------------------------------------------------------------- safety


class _Broken(Reproducer):
    def __init__(self, mode, fail_at, sleep_s):
        self.mode, self.fail_at, self.sleep_s, self.n = mode, fail_at, sleep_s, 0

    def predict(self, q, qdot):
        return np.zeros_like(q)

    def step(self, q, qdot):
        self.n += 1
        if self.n >= self.fail_at:
            if self.mode == "raise":
                raise RuntimeError("the plugin broke")
            if self.mode == "nan":
                return np.full(10, np.nan)
            if self.mode == "sleep":
                time.sleep(self.sleep_s)
            if self.mode == "shape":
                return np.zeros(3)
            if self.mode == "exit":  # issue 15 item 2: a plugin calling sys.exit() in step
                raise SystemExit(3)
            if self.mode == "interrupt":
                raise KeyboardInterrupt
        return np.full(10, 0.5)

    def reset(self):
        self.n = 0


class Misbehaving(Learner):
    """A test plugin that raises, returns NaN, returns the wrong shape or sleeps past its budget at step `fail_at`."""

    name = "misbehaving"

    def __init__(self, mode="raise", fail_at=5, sleep_s=0.05):
        super().__init__(mode=mode, fail_at=fail_at, sleep_s=sleep_s)
        self._fitted = True

    @property
    def is_fitted(self):
        return True

    def fit(self, demos):
        return self

    def reproduce(self, frames):
        return _Broken(self.params["mode"], self.params["fail_at"], self.params["sleep_s"])

    def get_state(self):
        return {"x": np.zeros(1)}

    def set_state(self, arrays):
        pass


FRAMES = {"q": [[0.0] * 10] * 2, "qdot": [[0.0] * 10] * 2}


@pytest.mark.parametrize(
    ("mode", "cause"),
    [
        ("raise", out.FLAG_ERROR),
        ("nan", out.FLAG_NAN),
        ("sleep", out.FLAG_OVERRUN),
        ("shape", out.FLAG_ERROR),
        ("exit", out.FLAG_ERROR),
        ("interrupt", out.FLAG_ERROR),
    ],
)
def test_a_misbehaving_step_disables_prediction_while_acquisition_and_recording_go_on(mode, cause, receiver, tmp_path):
    path = tmp_path / "s.mcap"
    collect = Collect()
    with SessionWriter(path, {"pair": "1"}) as writer:
        predictor = Predictor(config_for(receiver, step_budget_ms=2.0), recorder=writer)
        predictor.use_learner(Misbehaving(mode=mode, fail_at=5), frames=FRAMES)
        fan = ConsumerSet([predictor, collect], max_failures=3)
        fan.event("trial.start", T0_NS, {"variation": "new", "repetition": 1})
        q = np.zeros((12, 10))
        samples = ticks(q, q)
        for s in samples[:8]:
            fan.interaction(s)
            writer.write_interaction(s)
        assert predictor.state == "disabled"
        reason = predictor.disabled_reason
        assert reason and predictor.counters()["disabled_reason"] == reason
        reply = predictor.handle_command({"cmd": "prediction.enable"})  # only an explicit command re-enables
        assert reply == {"enabled": True, "was_disabled": reason}
        for s in samples[8:10]:
            fan.interaction(s)
            writer.write_interaction(s)
        predictor.close()
    got = receive(receiver, 10)
    assert [d.flags for d in got[:4]] == [0] * 4
    np.testing.assert_allclose(got[0].tau_hat, 0.5)
    assert all(d.flags == out.FLAG_DISABLED | cause and not d.tau_hat.any() for d in got[4:8])
    assert [d.flags for d in got[8:]] == [0, 0]  # re-enabled and reconditioned: a fresh reproducer
    assert collect.ticks == [s.t_ns for s in samples[:10]]  # acquisition intact
    assert fan.failures == {}  # the predictor never raised into the fan-out
    session = read_session(path)
    assert session.interaction["t_ns"].size == 10
    assert session.predictions["misbehaving"]["t_ns"].size == 10
    kinds = [e.kind for e in session.events]
    assert kinds.count("prediction.disabled") == 1 and kinds.count("prediction.enabled") == 1
    disabled = next(e for e in session.events if e.kind == "prediction.disabled")
    assert disabled.fields["cause"] == out.FLAG_NAMES[cause] and disabled.fields["variation"] == "new"
    entries = [d["prediction"] for _, d in session.diagnostics if "prediction" in d]
    assert any(e.get("state") == "disabled" and e.get("reason") for e in entries)


def test_a_safety_stop_stays_until_prediction_enable(receiver):
    predictor = Predictor(config_for(receiver, step_budget_ms=2.0))
    predictor.use_learner(Misbehaving(mode="raise", fail_at=1), frames=FRAMES)
    q = np.zeros((6, 10))
    predictor.on_event("trial.start", T0_NS, {"variation": "x", "repetition": 1})
    for s in ticks(q, q)[:3]:
        predictor.on_interaction(s)
    predictor.on_event("trial.stop", T0_NS, {})
    predictor.on_event("trial.start", T0_NS, {"variation": "x", "repetition": 2})  # a new trial does not re-enable
    for s in ticks(q, q, start=3)[:3]:
        predictor.on_interaction(s)
    got = receive(receiver, 6)
    assert all(d.flags & out.FLAG_DISABLED for d in got)
    assert predictor.trips == 1


def test_tolerated_overruns_zero_only_their_own_tick(receiver):
    predictor = Predictor(config_for(receiver, step_budget_ms=2.0), overrun_tolerance=1)
    predictor.use_learner(Misbehaving(mode="sleep", fail_at=3, sleep_s=0.01), frames=FRAMES)
    predictor.on_event("trial.start", T0_NS, {"variation": "x", "repetition": 1})
    q = np.zeros((4, 10))
    for s in ticks(q, q):
        predictor.on_interaction(s)
    got = receive(receiver, 4)
    assert [d.flags for d in got] == [0, 0, out.FLAG_OVERRUN, out.FLAG_DISABLED | out.FLAG_OVERRUN]
    assert [d.valid for d in got] == [True, True, False, False] and not got[2].tau_hat.any()
    assert predictor.overruns == 2 and predictor.trips == 1


def test_prediction_commands_reject_bad_requests_with_one_line(receiver, tmp_path):
    predictor = Predictor(config_for(receiver))
    with pytest.raises(ControlError, match="no model is loaded"):
        predictor.handle_command({"cmd": "prediction.enable"})
    with pytest.raises(ControlError, match="no such model file"):
        predictor.handle_command({"cmd": "model.load", "path": str(tmp_path / "missing.npz")})
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ControlError, match="junk.npz") as info:
        predictor.handle_command({"cmd": "model.load", "path": str(tmp_path / "junk.npz")})
    assert "\n" not in str(info.value)
    with pytest.raises(ControlError, match="frames: q"):
        predictor.handle_command({"cmd": "model.load", "path": "x.npz", "frames": {"q": [[1, 2]], "qdot": [[1, 2]]}})
    assert predictor.unload() == {"unloaded": None}
    assert predictor.state == "no_model"


def test_wrong_number_of_task_frames_for_tpgmm_is_a_safety_stop_not_a_crash(model_files, receiver):
    predictor = Predictor(config_for(receiver))
    predictor.load(model_files["tpgmm"], frames={"q": [[0.0] * 10], "qdot": [[0.0] * 10]})  # trained with 3
    predictor.on_event("trial.start", T0_NS, {"variation": "A", "repetition": 1})
    assert predictor.state == "disabled" and "reproduce" in predictor.disabled_reason
    q = np.zeros((2, 10))
    for s in ticks(q, q):
        predictor.on_interaction(s)
    assert all(d.flags & out.FLAG_DISABLED and d.flags & out.FLAG_ERROR for d in receive(receiver, 2))


# --------------------------------------------------------------------------- in the daemon


def test_the_daemon_routes_model_commands_to_the_installed_predictor(model_files, demos, receiver, tmp_path):
    daemon_module = pytest.importorskip("daq.daemon")
    from daq.config import load_config
    from learners.online import install_predictor

    config = load_config(None)
    config = dataclasses.replace(config, prediction=config_for(receiver))
    daemon = daemon_module.Daemon(config, out_dir=tmp_path)
    try:
        with pytest.raises(PredictionError, match="no such model file"):
            install_predictor(daemon, tmp_path / "missing.npz")  # what --model does with a bad path
        predictor = install_predictor(daemon)
        assert daemon.predictor is predictor and predictor in daemon.consumers.consumers
        reply = daemon.handle({"cmd": "model.load", "path": str(model_files["lut"])})
        assert reply["learner"] == "lut"
        with pytest.raises(ControlError, match="no such model file"):
            daemon.handle({"cmd": "model.load", "path": str(tmp_path / "nope.npz")})
        demo = next(d for d in demos if d.variation == "C")
        daemon.consumers.event("trial.start", T0_NS, {"variation": "C", "repetition": 1})
        samples = ticks(demo.q, demo.qdot)
        for sample in samples:
            daemon.consumers.interaction(sample)
        got = receive(receiver, len(samples))
        assert all(d.valid for d in got) and daemon.consumers.counters()["failures"] == {}
        assert daemon.handle({"cmd": "model.unload"}) == {"unloaded": "lut"}
    finally:
        daemon.stop()


# --------------------------------------------------------------------------- codecs and parsers


def test_datagram_layout_is_the_documented_one():
    data = out.encode_datagram(7, -3, 11, np.arange(10.0), out.FLAG_CLAMPED | out.FLAG_STREAM_MISSING)
    assert len(data) == 116 == out.DATAGRAM_SIZE
    assert data[:4] == b"RHTP"
    assert int.from_bytes(data[4:6], "little") == 1 and int.from_bytes(data[6:8], "little") == 10
    assert int.from_bytes(data[8:16], "little") == 7
    assert int.from_bytes(data[16:24], "little", signed=True) == -3
    assert np.frombuffer(data[32:112], "<f8").tolist() == list(range(10))
    assert int.from_bytes(data[112:116], "little") == 0b10_0000_0001
    d = out.decode_datagram(data)
    assert d.flag_names == ["clamped", "stream_missing"] and d.valid


@given(
    st.integers(0, 2**64 - 1),
    st.integers(-(2**63), 2**63 - 1),
    st.integers(-(2**63), 2**63 - 1),
    st.lists(st.floats(allow_nan=False), min_size=10, max_size=10),
    st.integers(0, out.KNOWN_FLAGS),
)
def test_datagram_round_trip(seq, t_ns, sent_ns, tau, flags):
    flags &= out.KNOWN_FLAGS
    d = out.decode_datagram(out.encode_datagram(seq, t_ns, sent_ns, tau, flags))
    assert (d.sequence, d.t_ns, d.sent_ns, d.flags) == (seq, t_ns, sent_ns, flags)
    assert d.tau_hat.tolist() == tau


@given(st.binary(max_size=200))
@settings(max_examples=300)
def test_arbitrary_bytes_decode_or_raise_protocol_error(data):
    try:
        d = out.decode_datagram(data)
    except ProtocolError as exc:
        assert "prediction datagram" in str(exc)
    else:
        assert len(data) == out.DATAGRAM_SIZE and d.tau_hat.shape == (10,)


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=12) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=40,
)
_rows = st.lists(st.lists(st.floats(-10, 10) | st.integers(-5, 5), min_size=10, max_size=10), min_size=1, max_size=4)


@given(_json | st.fixed_dictionaries({"q": _rows, "qdot": _rows}, optional={"variation": _json}))
@settings(max_examples=300)
def test_arbitrary_frames_parameters_parse_or_raise_prediction_error(value):
    try:
        frames = parse_frames(value)
    except PredictionError as exc:
        assert str(exc).startswith("model.load: frames") and "\n" not in str(exc)
    else:
        assert frames.q.shape == frames.qdot.shape and frames.q.shape[1] == 10
        assert np.isfinite(frames.q).all()


@given(
    _json | st.dictionaries(st.text(max_size=6), _json | st.fixed_dictionaries({"q": _rows, "qdot": _rows}), max_size=3)
)
@settings(max_examples=300)
def test_arbitrary_task_frames_in_a_model_provenance_load_or_raise_model_file_error(value):
    from learners.errors import ModelFileError

    try:
        found = stored_task_frames({"task_frames": value}, "m.npz: provenance")
    except ModelFileError as exc:
        assert str(exc).startswith("m.npz: provenance: task_frames") and "\n" not in str(exc)
    else:
        assert value is None or isinstance(value, dict)
        assert all(isinstance(f, TaskFrames) and f.q.shape[1] == 10 for f in found.values())


def test_frames_from_a_control_line_round_trip_through_json():
    frames = TaskFrames(q=np.arange(30.0).reshape(3, 10) / 10, qdot=np.ones((3, 10)))
    parsed = parse_frames(json.loads(json.dumps({**frames_to_json(frames), "variation": "far/internal"})))
    np.testing.assert_array_equal(parsed.q, frames.q)
    assert parsed.variation == "far/internal"


# --------------------------------------------------------------------------- the rate limit of the output


def test_rate_limit_is_on_by_default_and_configurable():
    from daq.config import DEFAULT_RATE_LIMIT_NM_PER_S, load_config

    assert PredictionConfig().rate_limit_nm_per_s == DEFAULT_RATE_LIMIT_NM_PER_S > 0
    assert load_config().prediction.rate_limit_nm_per_s == DEFAULT_RATE_LIMIT_NM_PER_S
    data = {"can": {"interface": "virtual"}, "prediction": {"rate_limit_nm_per_s": "off"}}
    assert LabConfig.from_mapping(data, "x.toml", lab=False).prediction.rate_limit_nm_per_s is None
    with pytest.raises(
        DaqError, match=r"prediction\.rate_limit_nm_per_s: expected \"off\" or a torque rate in N·m/s > 0"
    ):
        LabConfig.from_mapping({**data, "prediction": {"rate_limit_nm_per_s": -1.0}}, "x.toml", lab=False)


@pytest.mark.parametrize("learner", ["tpgmm", "lut"])
def test_rate_limit_ramps_the_output_and_flags_the_ticks_it_acted_on(model_files, demos, receiver, learner, tmp_path):
    rate = 5.0  # N·m/s: 0.05 N·m a tick, so it acts on the trial's first ticks (a ramp up from 0) and more
    demo = next(d for d in demos if d.variation == "A")
    free = Predictor(config_for(receiver))
    free.load(model_files[learner])
    run_trial(free, demo, "A")
    unlimited = np.array([d.tau_hat for d in receive(receiver, demo.q.shape[0])])
    free.close()
    path = tmp_path / "session.mcap"
    with SessionWriter(path, {"pair": "1", "task": "reach_cup"}) as writer:
        predictor = Predictor(config_for(receiver, rate_limit_nm_per_s=rate), recorder=writer)
        predictor.load(model_files[learner])
        run_trial(predictor, demo, "A")
        predictor.close()
    got = receive(receiver, demo.q.shape[0])
    sent = np.array([d.tau_hat for d in got])
    step = rate * 0.01
    deltas = np.abs(np.diff(np.vstack([np.zeros(10), sent]), axis=0))
    assert deltas.max() <= step + 1e-12  # never a step, from the first tick (from 0) on
    limited = np.array([bool(d.flags & out.FLAG_RATE_LIMITED) for d in got])
    assert limited[0] and limited.any() and predictor.rate_limited == limited.sum()
    assert all(d.valid for d in got)  # a ramp is a valid output
    # where it did not act, the output is the learner's own; where it did, one joint moved by exactly the step
    np.testing.assert_allclose(sent[~limited], unlimited[~limited], atol=1e-12)
    assert np.all(np.isclose(deltas[limited], step).any(axis=1))
    assert predictor.counters()["rate_limited"] == limited.sum()
    # and it is recorded: the flag names of each tick are in the session file
    from mcap.reader import make_reader

    with path.open("rb") as f:
        flags = [
            json.loads(m.data)["flags"] for _, _, m in make_reader(f).iter_messages(topics=[f"/prediction/{learner}"])
        ]
    assert ["rate_limited" in f for f in flags] == limited.tolist()


def test_rate_limit_does_not_hold_a_safety_stop_or_idle_output_off_zero(model_files, demos, receiver):
    predictor = Predictor(config_for(receiver, rate_limit_nm_per_s=1.0))
    predictor.load(model_files["lut"])
    demo = next(d for d in demos if d.variation == "A")
    samples = run_trial(predictor, demo, "A")
    predictor.on_interaction(ticks(demo.q[:1], demo.qdot[:1], start=len(samples))[0])  # after trial.stop: idle
    got = receive(receiver, len(samples) + 1)
    assert got[-1].flags == out.FLAG_IDLE and not got[-1].tau_hat.any()


def test_model_load_that_does_not_finish_in_time_is_refused(receiver, tmp_path, monkeypatch):
    """Issue 15 item 3: model.load runs off the acquisition path with a time limit; the reply comes."""
    import learners.registry

    release = threading.Event()
    monkeypatch.setattr(learners.registry, "load_model", lambda path: release.wait(30))
    predictor = Predictor(config_for(receiver))
    predictor.load_timeout_s = 0.2
    started = time.monotonic()
    try:
        with pytest.raises(ControlError, match="did not finish within 0.2 s"):
            predictor.handle_command({"cmd": "model.load", "path": str(tmp_path / "slow.npz")})
    finally:
        release.set()
    assert time.monotonic() - started < 10 and predictor.state == "no_model"
