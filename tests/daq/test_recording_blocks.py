"""Format 3's device blocks: first or second differences per field and block, format 2 files read as before,
and a damaged block is a one-line RecordingError, never another exception."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from daq.errors import RecordingError
from daq.recording import SessionWriter, binary, read_session
from daq.recording.schema import DECIMALS_DEG, DECIMALS_MVN_QUAT, DECIMALS_POSITION, DECIMALS_QUAT, DECIMALS_WRENCH

DATA = Path(__file__).parent / "data"
SCALE = np.array([50.0, 50, 50, 1000, 1000, 1000])


def _maker():
    spec = importlib.util.spec_from_file_location("make_old_encoding", DATA / "make_old_encoding.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_format_2_file_reads_back_the_arrays_format_1_gave():
    """tests/daq/data/format2.mcap: make_old_encoding.py's session as the format 2 writer wrote it."""
    with np.load(DATA / "old_encoding.npz", allow_pickle=False) as npz:
        expected = dict(npz)
    got = _maker().arrays(DATA / "format2.mcap")
    for key, value in expected.items():
        np.testing.assert_array_equal(got[key], value, err_msg=key, strict=True)
    s = read_session(DATA / "format2.mcap")
    assert s.metadata_records["rhhi.time"]["format_version"] == "2"
    assert s.schemas["/xsens/mvn/pose"] == "rhhi.MvnPoseBlock"


def _exact(values: np.ndarray, decimals: int) -> np.ndarray:
    """What any encoding must read back: the values rounded to their decimals (NaN where not finite)."""
    return binary.dequantize(binary.quantize(values, decimals), decimals).reshape(values.shape)


# a block's series: smooth (second differences win), noisy (first differences win) or anything at all
_finite = st.floats(-1e9, 1e9, allow_nan=False)
_any = st.one_of(_finite, st.just(float("nan")), st.just(float("inf")))


@st.composite
def _series(draw, width: int, scale: float) -> np.ndarray:
    n = draw(st.integers(1, 30))
    kind = draw(st.sampled_from(["smooth", "noisy", "any"]))
    if kind == "any":
        return draw(hnp.arrays(np.float64, (n, width), elements=_any))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    t = np.arange(n)[:, None] * 0.01
    values = scale * np.sin(t * rng.uniform(0.5, 3, width) + rng.uniform(0, 6, width))
    if kind == "noisy":
        values = values + rng.normal(0, scale * 1e-2, (n, width))
    return values


_orders = st.sampled_from([None, 1, 2])


@settings(deadline=None, max_examples=60)
@given(blocks=st.lists(st.tuples(_series(6, 10.0), _orders, st.booleans()), min_size=1, max_size=4))
def test_wrench_blocks_read_back_exactly_with_either_order_mixed_in_one_topic(blocks):
    payloads, expected_wrench, expected_bus = [], [], []
    t0 = 0
    for values, order, counts in blocks:
        n = values.shape[0]
        host = t0 + np.arange(n, dtype=np.int64) * 1_000_000
        t0 += n * 1_000_000
        raw = np.rint(np.nan_to_num(values, posinf=0, neginf=0).clip(-600, 600) * 50).astype(np.int64)
        bus = 1.765e9 + host / 1e9
        if counts:  # counts only: the reader divides by the channel's dividers
            payloads.append(binary.encode_wrench_arrays(host, raw, None, np.zeros(n), bus, order))
            expected_wrench.append(raw / SCALE)
        else:
            payloads.append(binary.encode_wrench_arrays(host, None, values, np.zeros(n), bus, order))
            expected_wrench.append(_exact(values, DECIMALS_WRENCH))
        expected_bus.append(_exact(bus, 6))
    cls = binary.message_class(binary.SCHEMA_WRENCH)
    got = binary.decode_wrench_blocks(cls, payloads, SCALE, "/rft/forearm/wrench")
    np.testing.assert_array_equal(got["wrench"], np.concatenate(expected_wrench))
    np.testing.assert_array_equal(got["bus_time_s"], np.concatenate(expected_bus))
    assert got["t_ns"].tolist() == list(range(0, t0, 1_000_000))


@settings(deadline=None, max_examples=60)
@given(blocks=st.lists(st.tuples(_series(4, 1.0), _orders), min_size=1, max_size=4))
def test_imu_blocks_read_back_exactly_with_either_order(blocks):
    payloads, expected = [], []
    t0 = 0
    for values, order in blocks:
        n = values.shape[0]
        host = t0 + np.arange(n, dtype=np.int64) * 10_000_000
        t0 += n * 10_000_000
        payloads.append(binary.encode_imu_arrays(host, values, list(range(n)), None, order))
        expected.append(_exact(values, DECIMALS_QUAT))
    got = binary.decode_imu_blocks(binary.message_class(binary.SCHEMA_IMU), payloads)
    np.testing.assert_array_equal(got["quaternion"], np.concatenate(expected))


@settings(deadline=None, max_examples=40)
@given(
    blocks=st.lists(st.tuples(_series(2 * 7 + 3, 1.0), _orders), min_size=1, max_size=3),
    changed=st.booleans(),
)
def test_pose_blocks_read_back_exactly_with_either_order(blocks, changed):
    """Two segments and one joint; `changed`: the last block has one segment only (the one-by-one path)."""
    payloads, positions, quaternions, angles = [], [], [], []
    t0 = 0
    changed = changed and len(blocks) > 1  # (a lone block with one segment is a file of one segment)
    for k, (values, order) in enumerate(blocks):
        n = values.shape[0]
        host = t0 + np.arange(n, dtype=np.int64) * 10_000_000
        t0 += n * 10_000_000
        pos = 30 * values[:, :6].reshape(n, 2, 3)
        quat = values[:, 6:14].reshape(n, 2, 4)
        ang = 90 * values[:, 14:].reshape(n, 1, 3)
        ids = [1, 5]
        if changed and k == len(blocks) - 1:
            ids, pos, quat = [1], pos[:, :1], quat[:, :1]
        payloads.append(
            binary.encode_pose_arrays(host, np.arange(n), np.arange(n), ids, pos, quat, [(1, 2)], ang, order)
        )
        pad = np.full((n, 2 - len(ids), 1), np.nan)
        positions.append(np.concatenate([_exact(pos, DECIMALS_POSITION), np.repeat(pad, 3, axis=2)], axis=1))
        quaternions.append(np.concatenate([_exact(quat, DECIMALS_MVN_QUAT), np.repeat(pad, 4, axis=2)], axis=1))
        angles.append(_exact(ang, DECIMALS_DEG))
    got = binary.decode_pose_blocks(binary.message_class(binary.SCHEMA_POSE), payloads)
    np.testing.assert_array_equal(got["positions"], np.concatenate(positions))
    np.testing.assert_array_equal(got["quaternions"], np.concatenate(quaternions))
    np.testing.assert_array_equal(got["joint_angles_deg"], np.concatenate(angles))
    assert got["segment_ids"].tolist() == [1, 5] and got["joints"] == [(1, 2)]


def test_the_encoder_picks_second_differences_for_smooth_series_and_first_for_noise():
    t = np.arange(50)[:, None] * 0.01
    smooth = 0.5 * np.sin(t + np.arange(4))
    noisy = smooth + np.random.default_rng(0).normal(0, 0.1, smooth.shape)  # noise far over the motion per tick
    cls = binary.message_class(binary.SCHEMA_IMU)
    host = np.arange(50, dtype=np.int64)
    picked = {}
    for name, values in (("smooth", smooth), ("noisy", noisy)):
        sizes = {order: len(binary.encode_imu_arrays(host, values, None, None, order)) for order in (1, 2)}
        auto = binary.encode_imu_arrays(host, values, None, None)
        picked[name] = cls.FromString(auto).quaternion_second_order
        assert len(auto) == min(sizes.values()), (name, sizes)
    assert picked == {"smooth": True, "noisy": False}


def test_extreme_integers_wrap_and_come_back_exactly():
    """Second differences of int64 values near the limits overflow; they wrap, and so do their sums."""
    big = np.array([[4.5e18], [-4.5e18], [4.5e18], [0.0]]) / 10**DECIMALS_WRENCH
    values = np.repeat(big, 6, axis=1)
    for order in (1, 2):
        payload = binary.encode_wrench_arrays(np.arange(4), None, values, np.zeros(4), None, order)
        got = binary.decode_wrench_blocks(binary.message_class(binary.SCHEMA_WRENCH), [payload], None, "/rft/x/wrench")
        np.testing.assert_array_equal(got["wrench"], _exact(values, DECIMALS_WRENCH))


# ----------------------------------------------------------------- damaged blocks: only RecordingError


def _valid_payloads() -> dict[str, bytes]:
    t = np.arange(20)[:, None] * 0.01
    smooth = np.sin(t + np.arange(6))
    host = np.arange(20, dtype=np.int64) * 1_000_000
    return {
        binary.SCHEMA_WRENCH: binary.encode_wrench_arrays(
            host, np.rint(smooth * 500).astype(np.int64), smooth, np.zeros(20), 1.7e9 + host / 1e9
        ),
        binary.SCHEMA_IMU: binary.encode_imu_arrays(host, smooth[:, :4], list(range(20)), None),
        binary.SCHEMA_POSE: binary.encode_pose_arrays(
            host,
            range(20),
            range(20),
            [1],
            smooth[:, :3, None].reshape(20, 1, 3),
            smooth[:, :4, None].reshape(20, 1, 4),
            [(1, 2)],
            smooth[:, 3:6].reshape(20, 1, 3),
        ),
    }


_VALID = _valid_payloads()
_TOPICS = {
    binary.SCHEMA_WRENCH: "/rft/forearm/wrench",
    binary.SCHEMA_IMU: "/xsens/imu/forearm",
    binary.SCHEMA_POSE: "/xsens/mvn/pose",
}


def _read_with(tmp_path: Path, schema: str, payloads: list[bytes]) -> None:
    path = tmp_path / "damaged.mcap"
    with SessionWriter(path, wall_minus_monotonic_ns=0) as w:
        for k, payload in enumerate(payloads):
            w._add(_TOPICS[schema], schema, 1000 + k, payload)
    try:
        read_session(path)
    except RecordingError as exc:
        assert str(path) in str(exc) and "\n" not in str(exc)


@settings(deadline=None, max_examples=150)
@given(
    schema=st.sampled_from(sorted(_VALID)),
    pos=st.integers(0, 10_000),
    value=st.integers(0, 255),
    cut=st.integers(0, 10_000),
    extra=st.binary(max_size=12),
)
def test_a_damaged_block_only_raises_recording_error(tmp_path_factory, schema, pos, value, cut, extra):
    data = bytearray(_VALID[schema])
    data[pos % len(data)] = value
    damaged = bytes(data[: cut % (len(data) + 1)]) + extra
    _read_with(tmp_path_factory.mktemp("blk"), schema, [_VALID[schema], damaged])


def test_a_pose_block_protobuf_cannot_parse_is_a_recording_error(tmp_path):
    # hypothesis's find: after a valid block, b"\x00\x00" (field 0) made protobuf raise its DecodeError
    _read_with(tmp_path, binary.SCHEMA_POSE, [_VALID[binary.SCHEMA_POSE], b"\x00\x00"])


@settings(deadline=None, max_examples=100)
@given(schema=st.sampled_from(sorted(_VALID)), data=st.binary(max_size=300))
def test_arbitrary_block_bytes_only_raise_recording_error(tmp_path_factory, schema, data):
    _read_with(tmp_path_factory.mktemp("blk"), schema, [data])


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        (bytes([7 << 3 | 2, 1, 1]), "second-order flag is not a varint"),  # field 7, the flag, as bytes
        (_VALID[binary.SCHEMA_IMU] + bytes([7 << 3 | 2, 1, 1]), "field 7 is both a varint and length-delimited"),
    ],
)
def test_a_second_order_flag_sent_as_bytes_is_named(tmp_path, payload, message):
    assert binary.message_class(binary.SCHEMA_IMU).FromString(_VALID[binary.SCHEMA_IMU]).quaternion_second_order
    path = tmp_path / "flag.mcap"
    with SessionWriter(path, wall_minus_monotonic_ns=0) as w:
        w._add("/xsens/imu/forearm", binary.SCHEMA_IMU, 1000, payload)
    with pytest.raises(RecordingError, match=message):
        read_session(path)
