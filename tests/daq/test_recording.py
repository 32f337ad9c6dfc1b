"""daq.recording: MCAP session round trip, what other MCAP readers see, chunk timing, recovery, damaged files."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import NonSeekingReader, SeekingReader
from scipy.spatial.transform import Rotation

from daq.errors import RecordingError
from daq.recording import (
    DECIMALS_ANGLE,
    DECIMALS_RATE,
    DECIMALS_TORQUE,
    DECIMALS_WRENCH_COMPENSATED,
    SCHEMAS,
    SessionWriter,
    Transform,
    iter_chunk_spans,
    read_session,
    recover,
    tf_from_poses,
)
from daq.samples import ImuSample, InteractionSample, PoseSample, WrenchSample
from rhhi.cli import main as rhhi_main

OFFSET_NS = 1_700_000_000_000_000_000  # wall - monotonic, fixed so files are reproducible
T0 = 5_000_000_000  # monotonic ns of the first sample
DT = 10_000_000  # 100 Hz

METADATA = {
    "pair": "P03",
    "persona": "spastic",
    "task": "reach_cup",
    "subject": {"height_m": 1.72, "mass_kg": 68.5},
    "sensors": {"forearm": {"serial": "RFT-1234", "firmware": "1.3"}},
}


def _half(decimals: int) -> float:
    """The rounding error of a value written with `decimals` decimals (plus float slack)."""
    return 0.5 * 10.0**-decimals + 1e-12


def _strict_json(data: bytes):
    def reject(name):
        raise AssertionError(f"non-JSON constant {name}")

    return json.loads(data, parse_constant=reject)


def _protobuf_class(name: str, data: bytes):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(data).file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def _profile(n: int, rng: np.random.Generator):
    t = T0 + DT * np.arange(n, dtype=np.int64)
    q = rng.uniform(-1.5, 1.5, (n, 10))
    qdot = rng.uniform(-3, 3, (n, 10))
    tau = rng.uniform(-20, 20, (n, 10))
    wrenches = rng.uniform(-50, 50, (n, 3, 6))
    return t, q, qdot, tau, wrenches


def _write_full_session(path: Path, n: int = 400) -> dict:
    """Every topic, two trials with marks; returns what was written."""
    rng = np.random.default_rng(7)
    t, q, qdot, tau, wrenches = _profile(n, rng)
    tau_true = tau + 0.01
    tau_hat = tau * 0.9
    raw = rng.integers(-30000, 30000, (n, 6))
    with SessionWriter(path, METADATA, wall_minus_monotonic_ns=OFFSET_NS) as w:
        w.attach_calibration("[cuffs.forearm]\nmass_kg = 0.41\n")
        w.write_event("session.start", T0 - 5)
        w.write_event("trial.start", T0 + DT * 10, variation="v1", repetition=1)
        w.write_event("mark", T0 + DT * 40 - 3, index=0)
        w.write_event("mark", T0 + DT * 90, index=1)
        w.write_event("trial.stop", T0 + DT * 150)
        w.write_event("bias.capture", T0 + DT * 160, variation="v2", bias=np.zeros((3, 6)))
        w.write_event("trial.start", T0 + DT * 200, variation="v2", repetition=3)
        w.write_event("mark", T0 + DT * 250, index=0)
        w.write_event("trial.stop", T0 + DT * 399)
        for i in range(n):
            ti = int(t[i])
            missing = ("mvn",) if i == 5 else ()
            w.write_interaction(InteractionSample(ti, q[i], qdot[i], tau[i], wrenches[i], missing))
            w.write_ground_truth(ti, tau_true[i])
            w.write_prediction("lut", ti, tau_hat[i], flags=("warmup",) if i < 3 else ())
            for k, sensor in enumerate(("clavicle", "upper_arm", "forearm")):
                w.write_wrench(
                    WrenchSample(sensor, ti + k, raw[i] / 50.0, overload=i % 2, raw=raw[i], bus_time_s=i * 0.01)
                )
            w.write_imu(
                ImuSample(
                    "forearm", ti + 7, np.array([1.0, 0, 0, 0]), packet_counter=i % 65536, sample_time_fine=i * 100
                )
            )
            w.write_pose(
                PoseSample(
                    ti + 9,
                    i,
                    i * 10,
                    {
                        1: (np.array([0.1, 0.2, 0.9]), np.array([1.0, 0, 0, 0])),
                        4: (np.array([0.0, 0.1, 1.4]), np.array([0.0, 1, 0, 0])),
                    },
                    {(1, 2): np.array([10.0, -5.0, 2.5])},
                )
            )
            if i % 10 == 0:
                w.write_tf(ti, [Transform("world", "pelvis", np.array([0, 0, 1.0]), np.array([1.0, 0, 0, 0]))])
                w.write_diagnostics(ti, {"rates_hz": {"forearm": 1000.0}, "drops": {"forearm": 0}})
        counts = dict(w.message_counts)
    return {
        "t": t,
        "q": q,
        "qdot": qdot,
        "tau": tau,
        "wrenches": wrenches,
        "tau_true": tau_true,
        "tau_hat": tau_hat,
        "raw": raw,
        "counts": counts,
    }


@pytest.fixture(scope="module")
def full_session(tmp_path_factory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("rec") / "session.mcap"
    return path, _write_full_session(path)


def test_round_trip_of_every_topic(full_session):
    path, w = full_session
    s = read_session(path)
    assert s.metadata == METADATA
    assert s.wall_minus_monotonic_ns == OFFSET_NS
    assert s.calibration_toml.startswith("[cuffs.forearm]")
    np.testing.assert_array_equal(s.interaction["t_ns"], w["t"])
    np.testing.assert_allclose(s.interaction["q"], w["q"], atol=_half(DECIMALS_ANGLE))
    np.testing.assert_allclose(s.interaction["qdot"], w["qdot"], atol=_half(DECIMALS_RATE))
    np.testing.assert_allclose(s.interaction["tau"], w["tau"], atol=_half(DECIMALS_TORQUE))
    np.testing.assert_allclose(s.interaction["wrenches"], w["wrenches"], atol=_half(DECIMALS_WRENCH_COMPENSATED))
    assert s.interaction_missing[5] == ("mvn",) and s.interaction_missing[6] == ()
    np.testing.assert_allclose(s.ground_truth["tau"], w["tau_true"], atol=_half(DECIMALS_TORQUE))
    np.testing.assert_allclose(s.predictions["lut"]["tau_hat"], w["tau_hat"], atol=_half(DECIMALS_TORQUE))
    assert set(s.wrench) == {"clavicle", "upper_arm", "forearm"}
    fa = s.wrench["forearm"]
    np.testing.assert_array_equal(fa["raw"], w["raw"])
    np.testing.assert_allclose(fa["wrench"], w["raw"] / 50.0, atol=1e-9)
    np.testing.assert_array_equal(fa["t_ns"], w["t"] + 2)
    assert fa["overload"][:3].tolist() == [0, 1, 0]
    np.testing.assert_allclose(fa["bus_time_s"][:3], [0.0, 0.01, 0.02])
    imu = s.imu["forearm"]
    assert imu["quaternion"].shape == (400, 4) and imu["packet_counter"][-1] == 399
    assert imu["sample_time_fine"][2] == 200
    assert s.pose["segment_ids"].tolist() == [1, 4]
    np.testing.assert_allclose(s.pose["positions"][0, 1], [0.0, 0.1, 1.4])
    np.testing.assert_allclose(s.pose["joint_angles_deg"][3, 0], [10.0, -5.0, 2.5])
    assert s.pose["joints"] == [(1, 2)]
    assert s.tf_count == 40 and len(s.diagnostics) == 40
    assert s.diagnostics[0][1]["rates_hz"]["forearm"] == 1000.0
    assert [e.kind for e in s.events][:3] == ["session.start", "trial.start", "mark"]
    assert s.message_counts == w["counts"]


def test_trials_are_split_by_events_with_marks_and_ground_truth(full_session):
    path, w = full_session
    trials = read_session(path).trials
    assert [(tr.variation, tr.repetition) for tr in trials] == [("v1", 1), ("v2", 3)]
    first, second = trials
    np.testing.assert_array_equal(first.t_ns, w["t"][10:151])
    np.testing.assert_allclose(first.q, w["q"][10:151], atol=_half(DECIMALS_ANGLE))
    assert first.t[0] == 0.0 and first.t[-1] == pytest.approx(1.40)
    # marks: the first sample at or after the mark time, indices within the trial
    assert first.task_points.tolist() == [30, 80] and first.task_point_ids.tolist() == [0, 1]
    assert second.task_points.tolist() == [50]
    np.testing.assert_allclose(second.tau_true, w["tau_true"][200:400], atol=_half(DECIMALS_TORQUE))
    assert second.wrenches.shape == (200, 3, 6)


def test_other_mcap_readers_see_schemas_and_all_messages(full_session):
    path, w = full_session
    with open(path, "rb") as f:
        counts: dict[str, int] = {}
        for schema, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
            assert schema is not None
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if schema.encoding == "protobuf":  # the device blocks (format 2): decodable from the file's schema alone
                assert channel.message_encoding == "protobuf"
                decoded = _protobuf_class(schema.name, schema.data).FromString(message.data)
                if schema.name.startswith("foxglove."):  # Foxglove's own types: /tf, /log (stamped in wall time)
                    assert channel.topic in ("/tf", "/log")
                    continue
                assert channel.topic.startswith(("/rft/", "/xsens/"))
                assert message.log_time == decoded.mono_ns + OFFSET_NS
                continue
            assert schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            assert json.loads(schema.data)["type"] == "object"
            body = _strict_json(message.data)
            if "mono_ns" in body:
                first = body["mono_ns"][0] if isinstance(body["mono_ns"], list) else body["mono_ns"]
                assert message.log_time == first + OFFSET_NS
    assert counts == w["counts"]
    with open(path, "rb") as f:
        summary = SeekingReader(f).get_summary()
    assert summary is not None
    assert all(c.schema_id in summary.schemas for c in summary.channels.values())
    by_topic = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    assert by_topic == w["counts"]
    assert summary.schemas[summary.channels[1].schema_id].name in SCHEMAS
    tf_schema = next(s for s in summary.schemas.values() if s.name == "foxglove.FrameTransforms")
    item = _protobuf_class(tf_schema.name, tf_schema.data).DESCRIPTOR.fields_by_name["transforms"].message_type
    assert set(item.fields_by_name) == {"timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"}
    with open(path, "rb") as f:
        meta = {m.name: m.metadata for m in SeekingReader(f).iter_metadata()}
    assert meta["session"]["subject.height_m"] == "1.72" and meta["session"]["pair"] == "P03"


def test_chunks_span_less_than_a_second_of_log_time(tmp_path):
    path = tmp_path / "long.mcap"
    n = 1000  # 10 s at 100 Hz, written in one go (as the cohort writer does)
    t, q, qdot, tau, wrenches = _profile(n, np.random.default_rng(1))
    with SessionWriter(path, {}, wall_minus_monotonic_ns=OFFSET_NS) as w:
        w.write_interaction_batch(t, q, qdot, tau, wrenches)
        w.write_ground_truth_batch(t, tau)
        host = T0 + 1_000_000 * np.arange(10 * n, dtype=np.int64)  # 1 kHz
        w.write_wrench_batch("forearm", host, np.zeros((10 * n, 6)), raw=np.zeros((10 * n, 6), int))
    with open(path, "rb") as f:
        summary = SeekingReader(f).get_summary()
    spans = [(c.message_end_time - c.message_start_time) for c in summary.chunk_indexes]
    assert len(spans) >= 30 and max(spans) < 1_000_000_000
    assert [c for c in iter_chunk_spans(path)][0][2] > 0
    s = read_session(path)
    assert s.interaction["q"].shape == (n, 10) and s.wrench["forearm"]["t_ns"].size == 10 * n


def test_non_finite_values_are_written_as_json_null(tmp_path):
    path = tmp_path / "nan.mcap"
    tau = np.full(10, np.nan)
    tau[0] = np.inf
    with SessionWriter(path, {"note": float("nan")}, wall_minus_monotonic_ns=OFFSET_NS) as w:
        w.write_prediction("tpgmm", T0, tau)
        w.write_interaction(InteractionSample(T0, np.zeros(10), -np.inf * np.ones(10), tau, np.zeros((3, 6))))
    with open(path, "rb") as f:
        for _, _, message in NonSeekingReader(f).iter_messages():
            _strict_json(message.data)
    s = read_session(path)
    assert np.isnan(s.predictions["tpgmm"]["tau_hat"]).all()
    assert np.isnan(s.interaction["qdot"]).all() and s.metadata == {"note": None}


def test_tf_from_poses_matches_rotation_matrices():
    rng = np.random.default_rng(3)
    mats = Rotation.random(50, random_state=4).as_matrix()
    for R in mats:
        p = rng.normal(size=3)
        (tf,) = tf_from_poses({"forearm": (R, p)}, parent="world")
        w, x, y, z = tf.rotation
        np.testing.assert_allclose(Rotation.from_quat([x, y, z, w]).as_matrix(), R, atol=1e-9)
        assert tf.parent == "world" and tf.child == "forearm"


def test_writer_rejects_bad_input_with_recording_error(tmp_path):
    w = SessionWriter(tmp_path / "bad.mcap", {})
    with pytest.raises(RecordingError, match="interaction batch"):
        w.write_interaction_batch(
            np.arange(3), np.zeros((2, 10)), np.zeros((3, 10)), np.zeros((3, 10)), np.zeros((3, 3, 6))
        )
    with pytest.raises(RecordingError, match="reserved"):
        w.write_event("mark", T0, kind="x")
    w.close()
    w.close()  # idempotent
    with pytest.raises(RecordingError, match="closed"):
        w.write_event("mark", T0, index=0)


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_full_disk_is_a_recording_error():
    w = SessionWriter("/dev/full", {})
    with pytest.raises(RecordingError, match="writing failed"):
        for i in range(100_000):
            w.write_interaction(
                InteractionSample(T0 + i * DT, np.zeros(10), np.zeros(10), np.zeros(10), np.zeros((3, 6)))
            )
        w.close()
    with pytest.raises(RecordingError, match="closed"):
        w.write_event("mark", T0, index=0)


def test_copy_mid_session_then_recover_keeps_all_but_the_open_chunk(tmp_path):
    path = tmp_path / "live.mcap"
    n = 350  # 3.5 s
    t, q, qdot, tau, wrenches = _profile(n, np.random.default_rng(2))
    w = SessionWriter(path, METADATA, wall_minus_monotonic_ns=OFFSET_NS)
    w.attach_calibration("a = 1\n")
    w.write_event("trial.start", T0, variation="v1", repetition=1)
    w.write_interaction_batch(t, q, qdot, tau, wrenches)
    snapshot = tmp_path / "killed.mcap"
    snapshot.write_bytes(path.read_bytes())  # what a SIGKILL now would leave
    w.close()
    with pytest.raises(RecordingError, match="rhhi recover"):
        read_session(snapshot)
    report = recover(snapshot, tmp_path / "fixed.mcap")
    s = read_session(tmp_path / "fixed.mcap")
    kept = s.interaction["t_ns"]
    assert report["messages"] == kept.size + 2 and report["bytes_dropped"] == 0  # + the event on /events and /log
    np.testing.assert_array_equal(kept, t[: kept.size])  # a prefix, nothing out of order
    assert t[-1] - kept[-1] <= 1_000_000_000
    assert s.metadata == METADATA and s.calibration_toml == "a = 1\n"
    assert len(s.trials) == 1 and s.trials[0].variation == "v1"


_CHILD = textwrap.dedent(
    """
    import os, sys, time
    import numpy as np
    from daq.recording import SessionWriter
    from daq.samples import InteractionSample, WrenchSample
    path, log = sys.argv[1], sys.argv[2]
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    w = SessionWriter(path, {"pair": "kill"})
    z = np.zeros(10)
    i = 0
    while True:
        now = time.monotonic_ns()
        w.write_interaction(InteractionSample(now, z + i, z, z, np.zeros((3, 6))))
        w.write_wrench(WrenchSample("forearm", now, np.zeros(6), raw=np.zeros(6, int)))
        os.write(fd, b"%d %d\\n" % (i, now))
        i += 1
        time.sleep(0.005)
    """
)


def test_sigkill_then_recover_loses_at_most_the_last_second(tmp_path):
    path, log = tmp_path / "killed.mcap", tmp_path / "written.log"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(path), str(log)], env=env)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            time.sleep(0.2)
            if log.exists() and log.read_text().count("\n") > 0:
                first_ns = int(log.read_text().split("\n")[0].split()[1])
                if time.monotonic_ns() - first_ns > 2_500_000_000:
                    break
        child.send_signal(signal.SIGKILL)
    finally:
        child.wait(10)
    lines = [ln.split() for ln in log.read_text().splitlines() if ln.count(" ") == 1]
    last_i, last_ns = int(lines[-1][0]), int(lines[-1][1])
    report = recover(path, tmp_path / "fixed.mcap")
    s = read_session(tmp_path / "fixed.mcap")
    kept = s.interaction["q"][:, 0].astype(int)
    assert report["chunks"] >= 2
    assert kept.tolist() == list(range(kept.size))  # every message up to the loss, in order
    assert last_ns - int(s.interaction["t_ns"][-1]) <= 1_000_000_000, (last_i, kept.size)
    # RFT80 samples go out in blocks of 100 (format 3; a recorder's flush_if_due also writes a partial block
    # once a second, this bare writer does not): up to 99 more were still in the writer's buffer, so the
    # wrench stream may end that many samples (here ~5 ms apart) before the last second
    wrench_t = s.wrench["forearm"]["t_ns"]
    block_ns = 100 * int(np.median(np.diff(wrench_t)))
    assert 0 <= kept.size - wrench_t.size < 100 and last_ns - int(wrench_t[-1]) <= 1_000_000_000 + block_ns


def test_recover_cli(tmp_path, full_session, capsys):
    path, _ = full_session
    damaged = tmp_path / "cut.mcap"
    damaged.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    out = tmp_path / "out.mcap"
    assert rhhi_main(["recover", str(damaged), str(out)]) == 0
    assert "kept" in capsys.readouterr().out
    assert read_session(out).interaction["t_ns"].size > 0
    assert rhhi_main(["recover", str(damaged), str(out)]) == 2  # exists, no --force
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not an mcap file at all")
    assert rhhi_main(["recover", "--force", str(garbage), str(out)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert read_session(out).interaction["t_ns"].size > 0  # a failed recover leaves OUT as it was
    assert not Path(str(out) + ".part").exists()


# ----------------------------------------------------------------- damaged files: only RecordingError


_SMALL: list[bytes] = []


def _small_file() -> bytes:
    """A valid 40-tick session with every topic (cached: hypothesis calls this hundreds of times)."""
    if not _SMALL:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp, "small.mcap")
            _write_full_session(path, n=40)
            _SMALL.append(path.read_bytes())
    return _SMALL[0]


def _check_damaged(data: bytes, full: bytes | None = None, recovered_reads: bool = True) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp, "in.mcap"), Path(tmp, "out.mcap")
        src.write_bytes(data)
        try:
            read_session(src)
        except RecordingError as exc:
            assert str(src) in str(exc)
        else:
            assert full is None or data == full
        try:
            report = recover(src, dst)
        except RecordingError as exc:
            assert str(src) in str(exc) or str(dst) in str(exc)
        else:
            assert report["messages"] >= 0
            if recovered_reads:  # a cut file's recovered prefix is a valid session
                read_session(dst)
            else:  # a flipped byte may sit in metadata (no CRC there): still only RecordingError
                try:
                    read_session(dst)
                except RecordingError:
                    pass


@settings(deadline=None)
@given(data=st.binary(max_size=2000))
def test_arbitrary_bytes_only_raise_recording_error(data):
    _check_damaged(data)


@settings(deadline=None)
@given(cut=st.integers(min_value=0, max_value=1_000_000))
def test_truncations_only_raise_recording_error(cut):
    full = _small_file()
    _check_damaged(full[: cut % (len(full) + 1)], full=full)


@settings(deadline=None)
@given(
    pos=st.integers(min_value=0, max_value=1_000_000),
    value=st.integers(0, 255),
    prefix=st.sampled_from([b"", b"\x89MCAP0\r\n"]),
)
def test_corrupted_bytes_only_raise_recording_error(pos, value, prefix):
    data = bytearray(_small_file())
    pos %= len(data)
    data[pos] = value
    _check_damaged(bytes(data), recovered_reads=False)
    _check_damaged(prefix + bytes(data[pos:]), recovered_reads=False)


def test_counts_only_wrench_channels_and_tf_rate_limit(tmp_path):
    path = tmp_path / "counts.mcap"
    raw = np.array([[100, -50, 2500, 1000, -3, 0], [1, 2, 3, 4, 5, 6]])
    scale = np.array([50.0, 50, 50, 1000, 1000, 1000])
    with SessionWriter(
        path, {}, wall_minus_monotonic_ns=OFFSET_NS, wrench_dividers={"forearm": (50.0, 1000.0)}, tf_max_rate_hz=30.0
    ) as w:
        w.write_wrench(WrenchSample("forearm", T0, raw[0] / scale, raw=raw[0]))
        w.write_wrench(WrenchSample("forearm", T0 + 1, np.full(6, 0.5)))  # no counts: written decoded
        w.write_wrench_batch("forearm", np.array([T0 + 2]), raw[1:] / scale, raw=raw[1:])
        w.write_wrench(WrenchSample("clavicle", T0, raw[0] / scale, raw=raw[0]))  # no dividers: both
        for i in range(100):  # 100 Hz for 1 s -> 30 Hz
            w.write_tf(T0 + i * DT, [Transform("world", "pelvis", np.zeros(3), np.array([1.0, 0, 0, 0]))])
    with open(path, "rb") as f:
        bodies = {}
        for schema, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
            if schema.encoding == "protobuf":
                bodies.setdefault(channel.topic, []).append(
                    _protobuf_class(schema.name, schema.data).FromString(message.data)
                )
            if channel.topic == "/rft/forearm/wrench":
                assert channel.metadata == {"force_divider": "50.0", "torque_divider": "1000.0"}
    assert not bodies["/rft/forearm/wrench"][0].wrench_e4 and bodies["/rft/clavicle/wrench"][0].wrench_e4
    s = read_session(path)
    np.testing.assert_allclose(s.wrench["forearm"]["wrench"], [raw[0] / scale, np.full(6, 0.5), raw[1] / scale])
    np.testing.assert_allclose(s.wrench["clavicle"]["wrench"], [raw[0] / scale])
    assert 30 <= s.tf_count <= 34


def _foxglove_compatible(schema: dict, where: str) -> None:
    """The subset of JSON Schema Foxglove's JSON channel decoder turns into plottable fields."""
    assert schema.get("type") == "object" and isinstance(schema.get("properties"), dict), where
    for name, field in schema["properties"].items():
        kind = field.get("type")
        assert kind in ("boolean", "string", "number", "integer", "object", "array"), f"{where}.{name}: {kind!r}"
        if kind == "object":
            _foxglove_compatible(field, f"{where}.{name}")
        elif kind == "array":
            item = field.get("items", {})
            assert item.get("type") in ("boolean", "string", "number", "integer", "object"), f"{where}.{name}[]"
            if item["type"] == "object":
                _foxglove_compatible(item, f"{where}.{name}[]")


def test_every_schema_is_one_foxglove_can_decode():
    for name, schema in SCHEMAS.items():
        _foxglove_compatible(schema, name)


def test_flush_if_due_closes_the_chunk_after_the_interval(tmp_path):
    path = tmp_path / "timer.mcap"
    w = SessionWriter(path, {}, chunk_interval_s=0.5)
    w.write_event("session.start", T0)
    size_before = path.stat().st_size
    assert not w.flush_if_due(time.monotonic_ns())  # the chunk is younger than 0.5 s
    assert w.flush_if_due(time.monotonic_ns() + 600_000_000)
    assert path.stat().st_size > size_before  # the chunk reached the file without close()
    recovered = recover(path, tmp_path / "fixed.mcap")
    assert recovered["messages"] == 2  # the event on /events and on /log
    w.close()


def test_an_offline_writer_chunks_by_log_time_alone_so_a_slow_machine_writes_the_same_bytes(tmp_path, monkeypatch):
    """hw_sim's cohort writer passes real_time_chunks=False: its files depend on their content, not the load."""
    from daq.recording import writer as writer_module

    n = 600  # 6 s at 100 Hz: six one-second chunks by log time
    t = 10**9 + np.arange(n, dtype=np.int64) * 10_000_000
    q = np.linspace(0, 1, n * 10).reshape(n, 10)
    wrenches = np.zeros((n, 3, 6))

    def write(path: Path, step_ns: int) -> bytes:
        ticks = iter(range(10**12, 10**18, step_ns))  # the writer's clock, read a step later each time
        monkeypatch.setattr(writer_module.time, "monotonic_ns", lambda: next(ticks))
        with SessionWriter(path, {"pair": "1"}, wall_minus_monotonic_ns=0, real_time_chunks=False) as w:
            for a in range(0, n, 50):
                w.write_interaction_batch(
                    t[a : a + 50], q[a : a + 50], q[a : a + 50], q[a : a + 50], wrenches[a : a + 50]
                )
        monkeypatch.undo()
        return path.read_bytes()

    # a quiet machine (1 µs between clock reads) and a busy one (0.7 s): the same bytes
    assert write(tmp_path / "quiet.mcap", 1_000) == write(tmp_path / "busy.mcap", 700_000_000)
