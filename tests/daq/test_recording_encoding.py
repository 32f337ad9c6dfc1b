"""Format 2 (protobuf device blocks) against format 1 (JSON): old files read as before, both give identical arrays."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from daq.errors import RecordingError
from daq.recording import SessionWriter, read_session
from daq.recording.binary import SCHEMA_NAMES

DATA = Path(__file__).parent / "data"


def _maker():
    spec = importlib.util.spec_from_file_location("make_old_encoding", DATA / "make_old_encoding.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def added_since(key: str) -> bool:
    """What read_session returns that it did not when old_encoding.npz was made (each prediction's flags)."""
    return key.startswith("predictions.") and key.endswith(".flags")


def _assert_same(actual: dict[str, np.ndarray], expected: dict[str, np.ndarray]) -> None:
    assert sorted(actual) == sorted({*expected, *filter(added_since, actual)})  # the arrays before stay identical
    for key, value in expected.items():
        np.testing.assert_array_equal(actual[key], value, err_msg=key, strict=True)


def test_a_format_1_file_reads_back_the_arrays_it_read_before():
    maker = _maker()
    with np.load(DATA / "old_encoding.npz", allow_pickle=False) as npz:
        expected = dict(npz)
    _assert_same(maker.arrays(DATA / "old_encoding.mcap"), expected)
    s = read_session(DATA / "old_encoding.mcap")
    assert s.metadata_records["rhhi.time"]["format_version"] == "1"
    assert s.schemas["/rft/forearm/wrench"] == "rhhi.RftWrench"


@pytest.mark.parametrize("level", [3, 19])
def test_format_2_gives_the_arrays_format_1_gives_for_the_same_samples(tmp_path, level, monkeypatch):
    maker = _maker()
    new = tmp_path / "new.mcap"
    real = SessionWriter

    def format_2(*args, **kwargs):
        return real(*args, zstd_level=level, **kwargs)

    monkeypatch.setattr(maker, "SessionWriter", format_2)
    maker.write(new)
    with np.load(DATA / "old_encoding.npz", allow_pickle=False) as npz:
        expected = dict(npz)
    got = maker.arrays(new)
    _assert_same(got, expected)
    old = maker.arrays(DATA / "old_encoding.mcap")
    for key in filter(added_since, got):  # and what was added reads the same from both formats
        np.testing.assert_array_equal(got[key], old[key], err_msg=key, strict=True)
    s = read_session(new)
    assert s.metadata_records["rhhi.time"]["format_version"] == "3"
    assert s.schemas["/rft/forearm/wrench"] == SCHEMA_NAMES["RftWrenchBlock"]
    assert s.schemas["/xsens/mvn/pose"] == SCHEMA_NAMES["MvnPoseBlock"]
    with open(new, "rb") as f:  # any MCAP reader: the schema is a FileDescriptorSet it can decode with
        encodings = {(c.topic, c.message_encoding, s.encoding) for s, c, _ in make_reader(f).iter_messages()}
    assert ("/rft/clavicle/wrench", "protobuf", "protobuf") in encodings
    assert ("/interaction", "json", "jsonschema") in encodings


def test_format_2_blocks_decode_with_the_protobuf_runtime_from_the_files_own_schema(tmp_path):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    maker = _maker()
    path = tmp_path / "new.mcap"
    maker.write(path)
    seen = set()
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema.encoding != "protobuf" or schema.name.startswith("foxglove."):
                continue
            pool = descriptor_pool.DescriptorPool()
            for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                pool.Add(file)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
            m = cls.FromString(message.data)
            assert m.mono_ns + 1_700_000_000_000_000_000 == message.log_time
            seen.add(channel.topic)
    assert {"/rft/forearm/wrench", "/xsens/imu/clavicle", "/xsens/mvn/pose"} <= seen


def test_writer_rejects_a_bad_encoding_or_zstd_level(tmp_path):
    with pytest.raises(RecordingError, match="encoding"):
        SessionWriter(tmp_path / "a.mcap", encoding="xml")
    with pytest.raises(RecordingError, match="zstd_level"):
        SessionWriter(tmp_path / "b.mcap", zstd_level=30)


def test_old_file_copy_still_recovers(tmp_path):
    from daq.recording import recover

    copy = tmp_path / "old.mcap"
    shutil.copy(DATA / "old_encoding.mcap", copy)
    assert recover(copy, tmp_path / "fixed.mcap")["messages"] > 0


def test_bulk_writes_give_the_arrays_per_sample_writes_give(tmp_path):
    from daq.samples import ImuSample, PoseSample, WrenchSample

    rng = np.random.default_rng(3)
    n = 123  # not a multiple of any block size
    t = 5_000_000_000 + np.arange(n, dtype=np.int64) * 10_000_000 + rng.integers(0, 1000, n)
    raw = rng.integers(-3000, 3000, (n, 6))
    wrench = raw / np.array([50, 50, 50, 1000, 1000, 1000.0])
    quat = rng.normal(0, 1, (n, 4))
    pos = {1: rng.normal(0, 1, (n, 3)), 7: rng.normal(0, 1, (n, 3))}
    seg_q = {1: rng.normal(0, 1, (n, 4)), 7: rng.normal(0, 1, (n, 4))}
    angles = {(1, 2): rng.normal(0, 30, (n, 3))}
    dividers = {"forearm": (50.0, 1000.0)}
    one, bulk = tmp_path / "one.mcap", tmp_path / "bulk.mcap"
    with SessionWriter(one, wrench_dividers=dividers) as w:
        for i in range(n):
            w.write_wrench(WrenchSample("forearm", int(t[i]), wrench[i], i % 3, raw[i], None))
            w.write_imu(ImuSample("forearm", int(t[i]), quat[i], i, i * 100))
            segments = {k: (pos[k][i], seg_q[k][i]) for k in pos}
            w.write_pose(PoseSample(int(t[i]), i, 10 * i, segments, {k: v[i] for k, v in angles.items()}))
    with SessionWriter(bulk, wrench_dividers=dividers) as w:
        w.write_wrench_batch("forearm", t, wrench, raw, np.arange(n) % 3)
        w.write_imu_batch("forearm", t, quat, np.arange(n), np.arange(n) * 100)
        w.write_pose_batch(t, np.arange(n), 10 * np.arange(n), {k: (pos[k], seg_q[k]) for k in pos}, angles)
    a, b = read_session(one), read_session(bulk)
    for key in ("t_ns", "wrench", "raw", "overload", "bus_time_s"):
        np.testing.assert_array_equal(a.wrench["forearm"][key], b.wrench["forearm"][key], err_msg=key)
    for key in a.imu["forearm"]:
        np.testing.assert_array_equal(a.imu["forearm"][key], b.imu["forearm"][key], err_msg=key)
    assert a.pose is not None and b.pose is not None
    for key in (
        "t_ns",
        "sample_counter",
        "time_code_ms",
        "segment_ids",
        "positions",
        "quaternions",
        "joint_angles_deg",
    ):
        np.testing.assert_array_equal(a.pose[key], b.pose[key], err_msg=key)
    np.testing.assert_allclose(a.pose["positions"], np.stack([pos[1], pos[7]], axis=1), atol=5e-4)
