"""The binary encoding of the raw device topics (format 2): protobuf blocks of samples, encoded and decoded with numpy.

/rft/<sensor>/wrench, /xsens/imu/<tracker> and /xsens/mvn/pose carry most of a
session's bytes and messages. Each message is a block of consecutive samples of
one device (packed repeated fields, sample after sample), so a block is one
protobuf message Foxglove decodes natively (schema encoding "protobuf", the
FileDescriptorSet below) and one numpy conversion per field when read back.

Values are written exactly as format 1's JSON text wrote them: integer counts
as they are, quantities as integers in units of their decimals (a field named
`..._e5` holds round(value * 1e5)), and read back as integer / 10^decimals, the
same double the JSON text parsed to. A value that is not finite (JSON null in
format 1) is written as `MISSING` and reads back as NaN. Times are the block's
first host monotonic ns plus per-sample offsets.

Format 3 adds, per delta-coded field, a flag `<field>_second_order`: when set the
field holds second differences (the first sample, the second minus the first, then
x[k] - 2 x[k-1] + x[k-2]), which the encoder picks per block where they are shorter
(smooth signals: MVN's segment quaternions and joint angles, a tracker in motion);
noisy ones (RFT80 counts) stay first differences. Format 2 files have no such flags
and read as before.

No official Foxglove schema covers these messages (a block of F/T samples, a
tracker's quaternions, an MVN pose); the 100 Hz topics and the low-rate ones stay
JSON, where Foxglove's plots and any JSON tool read them as they are.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from daq.recording.schema import DECIMALS_DEG, DECIMALS_MVN_QUAT, DECIMALS_POSITION, DECIMALS_QUAT, DECIMALS_WRENCH
from daq.recording.wire import decode_varints, walk
from daq.samples import ImuSample, PoseSample, WrenchSample

MISSING = -(1 << 63)  # int64 min: the value was not finite (NaN / inf)
_MISSING32 = -(1 << 31)  # the same in sint32 fields (time offsets, counters)

_F = descriptor_pb2.FieldDescriptorProto
# (name, number, type, repeated) per field; every message is proto3, package rhhi. "delta-coded": the
# block's first sample as it is, then each sample minus the one before (per component; exact integers,
# read back with a cumulative sum), or second differences where "..._second_order" is set (format 3);
# "..._missing": the flat indices of values that were not finite.
_MESSAGES: dict[str, list[tuple[str, int, int, bool]]] = {
    "RftWrenchBlock": [
        ("mono_ns", 1, _F.TYPE_INT64, False),  # host monotonic ns of the first sample
        ("dt_ns", 2, _F.TYPE_SINT64, True),  # (n) host ns minus the previous sample's (0 for the first)
        ("raw", 3, _F.TYPE_SINT32, True),  # (n 6) int16 counts, delta-coded; empty if the driver gave none
        ("wrench_e4", 4, _F.TYPE_SINT64, True),  # (n 6) N, N·m × 1e4, delta-coded; empty: raw / channel dividers
        ("overload", 5, _F.TYPE_UINT32, True),  # (n) OVL bits
        ("bus_time_us", 6, _F.TYPE_SINT64, True),  # (n) CAN interface timestamps, µs, delta-coded
        ("bus_time_missing", 7, _F.TYPE_UINT32, True),  # samples without a CAN timestamp
        ("wrench_missing", 8, _F.TYPE_UINT32, True),
        ("raw_second_order", 9, _F.TYPE_BOOL, False),  # format 3: `raw` holds second differences
        ("wrench_second_order", 10, _F.TYPE_BOOL, False),
        ("bus_time_second_order", 11, _F.TYPE_BOOL, False),
    ],
    "XsensImuBlock": [
        ("mono_ns", 1, _F.TYPE_INT64, False),
        ("dt_ns", 2, _F.TYPE_SINT64, True),
        ("quaternion_e7", 3, _F.TYPE_SINT64, True),  # (n 4) [w, x, y, z] world<-sensor × 1e7, delta-coded
        ("packet_counter", 4, _F.TYPE_SINT32, True),  # (n) uint16 PacketCounter, -1: none
        ("sample_time_fine", 5, _F.TYPE_SINT64, True),  # (n) 10 kHz ticks, -1: none
        ("quaternion_missing", 6, _F.TYPE_UINT32, True),
        ("quaternion_second_order", 7, _F.TYPE_BOOL, False),
    ],
    "MvnPoseBlock": [
        ("mono_ns", 1, _F.TYPE_INT64, False),
        ("dt_ns", 2, _F.TYPE_SINT64, True),
        ("sample_counter", 3, _F.TYPE_INT64, True),  # (n)
        ("time_code_ms", 4, _F.TYPE_INT64, True),  # (n)
        ("segment_ids", 5, _F.TYPE_UINT32, True),  # (S) MVN segment IDs, the same for every sample of a block
        ("position_e3", 6, _F.TYPE_SINT64, True),  # (n S 3) m × 1e3, MVN world frame, delta-coded
        ("quaternion_e5", 7, _F.TYPE_SINT64, True),  # (n S 4) [w, x, y, z] × 1e5, delta-coded
        ("joint_parent", 8, _F.TYPE_UINT32, True),  # (J) parent point IDs
        ("joint_child", 9, _F.TYPE_UINT32, True),  # (J) child point IDs
        ("angles_e3", 10, _F.TYPE_SINT64, True),  # (n J 3) ZXY Euler angles, degrees × 1e3, delta-coded
        ("position_missing", 11, _F.TYPE_UINT32, True),
        ("quaternion_missing", 12, _F.TYPE_UINT32, True),
        ("angles_missing", 13, _F.TYPE_UINT32, True),
        ("position_second_order", 14, _F.TYPE_BOOL, False),
        ("quaternion_second_order", 15, _F.TYPE_BOOL, False),
        ("angles_second_order", 16, _F.TYPE_BOOL, False),
    ],
}
SCHEMA_NAMES = {name: f"rhhi.{name}" for name in _MESSAGES}
SCHEMA_WRENCH, SCHEMA_IMU, SCHEMA_POSE = (SCHEMA_NAMES[n] for n in ("RftWrenchBlock", "XsensImuBlock", "MvnPoseBlock"))


def _file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    fd = descriptor_pb2.FileDescriptorProto(name="rhhi/blocks.proto", package="rhhi", syntax="proto3")
    for name, fields in _MESSAGES.items():
        msg = fd.message_type.add(name=name)
        for field_name, number, kind, repeated in fields:
            msg.field.add(
                name=field_name,
                number=number,
                type=kind,
                label=_F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL,
                json_name=field_name,
            )
    return fd


_FILE = _file_descriptor()
# the MCAP schema data of each block type: a FileDescriptorSet holding the one file
SCHEMA_DATA: bytes = descriptor_pb2.FileDescriptorSet(file=[_FILE]).SerializeToString()
_pool = descriptor_pool.DescriptorPool()
_pool.Add(_FILE)
_CLASSES: dict[str, Any] = {
    SCHEMA_NAMES[name]: message_factory.GetMessageClass(_pool.FindMessageTypeByName(f"rhhi.{name}"))
    for name in _MESSAGES
}


def message_class(schema_name: str, schema_data: bytes | None = None) -> Any:
    """The protobuf class of a block schema: this module's, or built from a file's own FileDescriptorSet."""
    if schema_data is None or schema_data == SCHEMA_DATA:
        return _CLASSES[schema_name]
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(schema_data).file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


# --------------------------------------------------------------------------- quantisation


def _split(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = 134217729.0 * a  # Veltkamp: a = high + low, each with 26 significant bits
    high = c - (c - a)
    return high, a - high


def quantize(values: Any, decimals: int) -> list[int]:
    """round(value * 10^decimals) as ints (MISSING where not finite): the digits printf("%.{decimals}f") writes.

    The product is rounded once more than the exact value is: where it lands on a
    half exactly, the product's rounding error (Dekker's exact product) says which
    way the exact value lies, so the integer is the one printf's decimal rounding gives.
    """
    return _quantized(values, decimals).tolist()


def _quantized(values: Any, decimals: int) -> np.ndarray:
    """`quantize` as a flat int64 array."""
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    scale = 10.0**decimals
    with np.errstate(invalid="ignore", over="ignore"):
        p = x * scale
        n = np.rint(p)
        half = np.abs(p - np.trunc(p)) == 0.5
        if half.any():
            xh, xl = _split(x[half])
            sh, sl = _split(np.array(scale))
            ph = p[half]
            err = ((xh * sh - ph) + xh * sl + xl * sh) + xl * sl
            n[half] = np.where(err > 0, np.floor(ph) + 1, np.where(err < 0, np.floor(ph), n[half]))
    ok = np.isfinite(n) & (np.abs(n) < 4.6e18)  # 2^62: deltas of two stay inside int64
    if ok.all():
        return n.astype(np.int64)
    out = np.full(x.shape, MISSING, dtype=np.int64)
    out[ok] = n[ok].astype(np.int64)
    return out


def dequantize(values: Any, decimals: int) -> np.ndarray:
    """integer / 10^decimals (correctly rounded: the double the decimal text parses to), NaN where MISSING."""
    v = np.asarray(values, dtype=np.int64)
    out = v / 10.0**decimals
    out[v == MISSING] = np.nan
    return out


def _size(d: np.ndarray) -> float:
    """Σ log2(1 + |d|): the bits of the differences `d` (int64), what the choice of the order compares."""
    return float(np.log2(np.abs(d.astype(np.float64)) + 1.0).sum())


def _deltas(
    values: Any, n: int, decimals: int | None = None, order: int | None = None
) -> tuple[list[int], list[int], bool]:
    """Delta-code (n, w) values along the samples: (flat differences, flat indices of non-finite values,
    whether they are second differences).

    decimals None: the values are integers already (counts). order 1 or 2: first or second differences;
    None: whichever has fewer bits (about what zstd keeps of the varints). Differences wrap around in
    int64, as their cumulative sums do when read back, so every value that fits int64 comes back exactly."""
    if decimals is None:
        q = np.asarray(values, dtype=np.int64).reshape(n, -1)
        missing: list[int] = []
    else:
        flat = _quantized(values, decimals)
        gone = flat == MISSING
        missing = np.flatnonzero(gone).tolist() if gone.any() else []
        flat[gone] = 0
        q = flat.reshape(n, -1)
    with np.errstate(over="ignore"):
        d = q.copy()  # the first sample as it is, then each minus the one before (np.diff, without its copies)
        np.subtract(q[1:], q[:-1], out=d[1:])
        second = False
        if n > 2 and order != 1:
            d2 = d.copy()
            np.subtract(d[2:], d[1:-1], out=d2[2:])
            if order == 2 or _size(d2[2:]) < _size(d[2:]):
                d, second = d2, True
    return d.reshape(-1).tolist(), missing, second


def _first_differences(d: np.ndarray, lengths: np.ndarray, second: np.ndarray) -> np.ndarray:
    """(M, w) differences of blocks of `lengths` rows -> first differences, undoing the second ones of the
    blocks where `second` is set (each row from the block's third on: the running sum from its second)."""
    if not second.any():
        return d
    starts = np.concatenate(([0], np.cumsum(lengths, dtype=np.int64)[:-1]))
    keep = lengths > 0
    e = d.copy()
    e[starts[keep]] = 0
    with np.errstate(over="ignore"):
        c = _segmented_cumsum(e, lengths)
    rows = np.repeat(second, lengths)
    out = np.where(rows[:, None], c, d)
    first = starts[keep & second]
    out[first] = d[first]
    return out


def _undelta(deltas: Any, n: int, decimals: int | None, missing: Any = (), second: bool = False) -> np.ndarray:
    """The inverse of `_deltas`: (n, w) integers (decimals None) or values (NaN at the missing indices)."""
    d = np.array(deltas, dtype=np.int64).reshape(n, -1)
    d = _first_differences(d, np.array([n]), np.array([bool(second)]))
    with np.errstate(over="ignore"):
        q = np.cumsum(d, axis=0)
    if decimals is None:
        return q
    out = q / 10.0**decimals
    if len(missing):
        out.reshape(-1)[np.array(missing, dtype=np.int64)] = np.nan
    return out


def _times_of(message: Any, host_ns: Any) -> None:
    t = np.asarray(host_ns, dtype=np.int64).reshape(-1)
    message.mono_ns = int(t[0])
    message.dt_ns.extend(np.diff(t, prepend=t[:1]).tolist())


# --------------------------------------------------------------------------- encoders (one block per message)


def encode_wrench_arrays(
    host_ns: np.ndarray,
    raw: np.ndarray | None,
    wrench: np.ndarray | None,
    overload: np.ndarray,
    bus_time_s: np.ndarray | None,
    order: int | None = None,
) -> bytes:
    """A /rft block from arrays: host_ns (n,), raw (n, 6) counts or None, wrench (n, 6) or None, bus_time_s (n,).

    order: 1 or 2 forces first or second differences (tests); None picks the shorter per field."""
    m = _CLASSES[SCHEMA_WRENCH]()
    n = len(host_ns)
    _times_of(m, host_ns)
    if raw is not None:
        deltas, _, m.raw_second_order = _deltas(raw, n, order=order)
        m.raw.extend(deltas)
    if wrench is not None:
        deltas, missing, m.wrench_second_order = _deltas(wrench, n, DECIMALS_WRENCH, order)
        m.wrench_e4.extend(deltas)
        m.wrench_missing.extend(missing)
    m.overload.extend(np.asarray(overload, dtype=np.int64).reshape(-1).tolist())
    if bus_time_s is None:
        m.bus_time_missing.extend(range(n))
    else:
        deltas, missing, second = _deltas(bus_time_s, n, 6, order)
        if len(missing) < n:
            m.bus_time_us.extend(deltas)
            m.bus_time_second_order = second
        m.bus_time_missing.extend(missing)
    return m.SerializeToString()


def encode_wrench_samples(samples: Sequence[WrenchSample], decoded: bool) -> bytes:
    """A /rft block of WrenchSamples (all with counts, or all without); decoded=False leaves N/N·m out of counts."""
    with_raw = all(s.raw is not None for s in samples)
    raw = np.array([s.raw for s in samples], dtype=np.int64) if with_raw else None
    wrench = np.array([s.wrench for s in samples], dtype=np.float64) if decoded or not with_raw else None
    bus = np.array([np.nan if s.bus_time_s is None else s.bus_time_s for s in samples], dtype=np.float64)
    return encode_wrench_arrays(
        np.array([s.host_ns for s in samples], dtype=np.int64),
        raw,
        wrench,
        np.array([s.overload for s in samples], dtype=np.int64),
        bus,
    )


def _none_as(values: Sequence[int | None] | np.ndarray | None, n: int) -> list[int]:
    if values is None:
        return [-1] * n
    return [-1 if v is None else int(v) for v in (values.tolist() if isinstance(values, np.ndarray) else values)]


def encode_imu_arrays(
    host_ns: np.ndarray,
    quaternion: np.ndarray,
    packet_counter: Sequence[int | None] | np.ndarray | None,
    sample_time_fine: Sequence[int | None] | np.ndarray | None,
    order: int | None = None,
) -> bytes:
    """A /xsens/imu block: host_ns (n,), quaternion (n, 4), counters (n,) (None: none); order as for /rft."""
    m = _CLASSES[SCHEMA_IMU]()
    n = len(host_ns)
    _times_of(m, host_ns)
    deltas, missing, m.quaternion_second_order = _deltas(quaternion, n, DECIMALS_QUAT, order)
    m.quaternion_e7.extend(deltas)
    m.quaternion_missing.extend(missing)
    m.packet_counter.extend(_none_as(packet_counter, n))
    m.sample_time_fine.extend(_none_as(sample_time_fine, n))
    return m.SerializeToString()


def encode_imu_samples(samples: Sequence[ImuSample]) -> bytes:
    return encode_imu_arrays(
        np.array([s.host_ns for s in samples], dtype=np.int64),
        np.array([s.quaternion for s in samples], dtype=np.float64),
        [s.packet_counter for s in samples],
        [s.sample_time_fine for s in samples],
    )


def pose_layout(sample: PoseSample) -> tuple[tuple[int, ...], tuple[tuple[int, int], ...]]:
    """The segment IDs and joints of an MVN sample: samples of one block share them."""
    return tuple(sorted(int(k) for k in sample.segments)), tuple(sorted((int(a), int(b)) for a, b in sample.joints))


def encode_pose_arrays(
    host_ns: Any,
    sample_counter: Any,
    time_code_ms: Any,
    segment_ids: Sequence[int],
    positions: np.ndarray,
    quaternions: np.ndarray,
    joints: Sequence[tuple[int, int]],
    angles: np.ndarray,
    order: int | None = None,
) -> bytes:
    """A /xsens/mvn/pose block: (n,) times and counters; positions (n, S, 3),
    quaternions (n, S, 4), angles (n, J, 3); order as for /rft."""
    m = _CLASSES[SCHEMA_POSE]()
    n = len(host_ns)
    _times_of(m, host_ns)
    m.sample_counter.extend(np.asarray(sample_counter, dtype=np.int64).reshape(n).tolist())
    m.time_code_ms.extend(np.asarray(time_code_ms, dtype=np.int64).reshape(n).tolist())
    m.segment_ids.extend([int(i) for i in segment_ids])
    m.joint_parent.extend([int(a) for a, _ in joints])
    m.joint_child.extend([int(b) for _, b in joints])
    for field, values, decimals, count in (
        ("position", positions, DECIMALS_POSITION, len(segment_ids)),
        ("quaternion", quaternions, DECIMALS_MVN_QUAT, len(segment_ids)),
        ("angles", angles, DECIMALS_DEG, len(joints)),
    ):
        if count:
            deltas, missing, second = _deltas(values, n, decimals, order)
            getattr(m, f"{field}_e{decimals}").extend(deltas)
            getattr(m, f"{field}_missing").extend(missing)
            setattr(m, f"{field}_second_order", second)
    return m.SerializeToString()


def encode_pose_samples(samples: Sequence[PoseSample]) -> bytes:
    """A /xsens/mvn/pose block of samples with the same segments and joints (`pose_layout`)."""
    ids, joints = pose_layout(samples[0])
    n = len(samples)
    return encode_pose_arrays(
        [s.host_ns for s in samples],
        [s.sample_counter for s in samples],
        [s.time_code_ms for s in samples],
        ids,
        np.array([[s.segments[i][0] for i in ids] for s in samples], dtype=np.float64).reshape(n, len(ids), 3),
        np.array([[s.segments[i][1] for i in ids] for s in samples], dtype=np.float64).reshape(n, len(ids), 4),
        joints,
        np.array([[s.joints[j] for j in joints] for s in samples], dtype=np.float64).reshape(n, len(joints), 3),
    )


# --------------------------------------------------------------------------- decoders (all blocks of one topic)
# One protobuf parse per block, the repeated fields gathered into flat lists, then one numpy pass per
# field over every block of the topic (a cumulative sum restarted at each block's first sample).


class _Blocks:
    """The packed fields of every block of one topic, gathered and decoded in one numpy pass each.

    fields: {name: width} (values per sample); the schema says each field's number and signedness."""

    def __init__(
        self, cls: Any, payloads: Sequence[bytes], fields: Mapping[str, int], layout: Sequence[str] = ()
    ) -> None:
        by_name = cls.DESCRIPTOR.fields_by_name
        layout_numbers = [by_name[f].number for f in layout]
        self.layouts: list[tuple[bytes, ...]] = []  # per block: the raw bytes of the `layout` fields
        self.widths = dict(fields)
        wanted = {"dt_ns": 1, **fields}
        numbers = {f: by_name[f].number for f in wanted}
        missing_of = {
            f: "bus_time_missing" if f == "bus_time_us" else f"{f.rsplit('_e', 1)[0]}_missing" for f in fields
        }
        missing_numbers = {f: by_name[m].number for f, m in missing_of.items() if m in by_name}
        # format 3: a flag per field and block, second differences (absent in format 2: first differences)
        order_numbers = {
            f: by_name[m.replace("_missing", "_second_order")].number
            for f, m in missing_of.items()
            if m.replace("_missing", "_second_order") in by_name
        }
        second: dict[str, list[bool]] = {f: [] for f in order_numbers}
        self.signed = {f: by_name[f].type in (_F.TYPE_SINT32, _F.TYPE_SINT64) for f in wanted}
        self.mono: list[int] = []
        chunks: dict[str, list[bytes]] = {f: [] for f in wanted}
        sizes: dict[str, list[int]] = {f: [] for f in wanted}
        gone: dict[str, list[tuple[int, bytes]]] = {f: [] for f in missing_numbers}
        mono_number = by_name["mono_ns"].number
        for k, payload in enumerate(payloads):
            message = walk(payload)
            self.mono.append(message.get(mono_number, 0))
            if layout_numbers:
                self.layouts.append(tuple(b"".join(message.get(number, ())) for number in layout_numbers))
            for f, number in numbers.items():
                parts = message.get(number, ())
                data = parts[0] if len(parts) == 1 else b"".join(parts)
                chunks[f].append(data)
                sizes[f].append(len(data))
            for f, number in missing_numbers.items():
                if number in message:
                    gone[f].append((k, b"".join(message[number])))
            for f, number in order_numbers.items():
                flag = message.get(number, 0)
                if not isinstance(flag, int):
                    raise ValueError(f"{f}: the second-order flag is not a varint")
                second[f].append(flag != 0)
        self.second = {f: np.array(flags, dtype=bool).reshape(-1) for f, flags in second.items()}
        self.values: dict[str, np.ndarray] = {}
        self.counts: dict[str, np.ndarray] = {}
        for f in wanted:
            values, ends = decode_varints(b"".join(chunks[f]), self.signed[f])
            byte_ends = np.cumsum(sizes[f], dtype=np.int64)
            done = np.concatenate(([0], np.cumsum(ends, dtype=np.int64)))
            self.counts[f] = done[byte_ends] - done[np.concatenate(([0], byte_ends[:-1]))]
            self.values[f] = values
        self.n = self.counts["dt_ns"]
        self.missing: dict[str, np.ndarray] = {}
        for f, items in gone.items():
            first = np.concatenate(([0], np.cumsum(self.counts[f])))  # flat index of each block's first value
            flat = [decode_varints(data, False)[0] + first[k] for k, data in items if self.counts[f][k]]
            self.missing[f] = np.concatenate(flat) if flat else np.zeros(0, dtype=np.int64)

    def times(self) -> np.ndarray:
        dt = self.values["dt_ns"]
        return _segmented_cumsum(dt.reshape(-1, 1), self.n).reshape(-1) + np.repeat(
            np.array(self.mono, dtype=np.int64), self.n
        )

    def present(self, field: str) -> np.ndarray:
        """Which blocks carry `field` (a field left out of a block is none or all missing)."""
        return self.counts[field] > 0

    def column(self, field: str, decimals: int | None, delta: bool = True) -> np.ndarray:
        """(M, width) of one field over the blocks that carry it, delta-decoded and scaled (NaN where missing)."""
        width = self.widths[field]
        keep = self.present(field)
        n = self.n[keep]
        q = self.values[field]
        if q.size != int(n.sum()) * width or not np.array_equal(self.counts[field][keep], n * width):
            raise ValueError(f"{field}: {q.size} values for {int(n.sum())} samples of {width}")
        q = q.reshape(-1, width)
        if delta:
            flags = self.second.get(field)
            if flags is not None:
                q = _first_differences(q, n, flags[keep])
            with np.errstate(over="ignore"):
                q = _segmented_cumsum(q, n)
        if decimals is None:
            return q
        out = q / 10.0**decimals
        missing = self.missing.get(field)
        if missing is not None and missing.size:
            out.reshape(-1)[missing] = np.nan
        return out


def _segmented_cumsum(x: np.ndarray, lengths: Sequence[int] | np.ndarray) -> np.ndarray:
    """Cumulative sums along axis 0 restarting at each segment of `lengths` rows."""
    if x.shape[0] == 0:
        return x
    c = np.cumsum(x, axis=0)
    ends = np.cumsum(lengths, dtype=np.int64)
    before = np.zeros((len(lengths), x.shape[1]), dtype=x.dtype)
    before[1:] = c[ends[:-1] - 1]
    return c - np.repeat(before, lengths, axis=0)


def _by_time(t: np.ndarray, **columns: np.ndarray) -> dict[str, np.ndarray]:
    order = np.argsort(t, kind="stable")
    return {"t_ns": t[order], **{k: v[order] for k, v in columns.items()}}


def decode_wrench_blocks(cls: Any, payloads: Sequence[bytes], scale: np.ndarray | None, topic: str) -> dict[str, Any]:
    """The /rft blocks of one sensor -> the arrays of `daq.recording.decode.decode_wrench_blocks`, by time."""
    from daq.errors import RecordingError

    b = _Blocks(cls, payloads, {"raw": 6, "wrench_e4": 6, "overload": 1, "bus_time_us": 1})
    total = int(b.n.sum())
    rows = np.repeat(np.arange(b.n.size), b.n)
    raw = np.full((total, 6), np.nan)
    wrench = np.full((total, 6), np.nan)
    bus = np.full(total, np.nan)
    has_raw, has_wrench, has_bus = b.present("raw"), b.present("wrench_e4"), b.present("bus_time_us")
    if has_raw.any():
        raw[has_raw[rows]] = b.column("raw", None)
    if has_wrench.any():
        wrench[has_wrench[rows]] = b.column("wrench_e4", DECIMALS_WRENCH)
    need = ~has_wrench & (b.n > 0)
    if need.any():
        if scale is None or not has_raw[need].all():
            raise RecordingError(f"{topic}: a block has neither wrench values nor counts with dividers")
        sel = need[rows]
        wrench[sel] = raw[sel] / scale
    if has_bus.any():
        bus[has_bus[rows]] = b.column("bus_time_us", 6).reshape(-1)
    overload = b.column("overload", None, delta=False).reshape(-1)
    if overload.size != total:
        raise ValueError(f"overload: {overload.size} values for {total} samples")
    return _by_time(b.times(), wrench=wrench, raw=raw, overload=overload, bus_time_s=bus)


def decode_imu_blocks(cls: Any, payloads: Sequence[bytes]) -> dict[str, np.ndarray]:
    """The /xsens/imu blocks of one tracker -> {"t_ns", "quaternion" (M, 4), counters (M,) (nan: none)}, by time."""
    b = _Blocks(cls, payloads, {"quaternion_e7": 4, "packet_counter": 1, "sample_time_fine": 1})
    counters = []
    for key in ("packet_counter", "sample_time_fine"):
        c = b.column(key, None, delta=False).reshape(-1).astype(np.float64)
        c[c < 0] = np.nan
        counters.append(c)
    return _by_time(
        b.times(),
        quaternion=b.column("quaternion_e7", DECIMALS_QUAT),
        packet_counter=counters[0],
        sample_time_fine=counters[1],
    )


def decode_pose_blocks(cls: Any, payloads: Sequence[bytes]) -> dict[str, Any]:
    """The /xsens/mvn/pose blocks -> the arrays of `daq.recording.decode.decode_pose`, by time."""
    values = {"sample_counter": 1, "time_code_ms": 1, "position_e3": 0, "quaternion_e5": 0, "angles_e3": 0}
    b = _Blocks(cls, payloads, values, layout=("segment_ids", "joint_parent", "joint_child"))
    if len(set(b.layouts)) <= 1:  # every block with the same segments and joints: one pass per field
        ids_bytes, parent_bytes, child_bytes = b.layouts[0] if b.layouts else (b"", b"", b"")
        ids = decode_varints(ids_bytes, False)[0].tolist()
        joints = list(
            zip(
                decode_varints(parent_bytes, False)[0].tolist(),
                decode_varints(child_bytes, False)[0].tolist(),
                strict=True,
            )
        )
        b.widths.update(position_e3=3 * len(ids), quaternion_e5=4 * len(ids), angles_e3=3 * len(joints))
        m_total = int(b.n.sum())
        empty = np.zeros((m_total, 0))
        out: dict[str, Any] = _by_time(
            b.times(),
            sample_counter=b.column("sample_counter", None, delta=False).reshape(-1),
            time_code_ms=b.column("time_code_ms", None, delta=False).reshape(-1),
            positions=(b.column("position_e3", DECIMALS_POSITION) if ids else empty).reshape(m_total, len(ids), 3),
            quaternions=(b.column("quaternion_e5", DECIMALS_MVN_QUAT) if ids else empty).reshape(m_total, len(ids), 4),
            joint_angles_deg=(b.column("angles_e3", DECIMALS_DEG) if joints else empty).reshape(
                m_total, len(joints), 3
            ),
        )
        out.update(segment_ids=np.array(ids, dtype=np.int64), joints=sorted(joints))
        if joints != sorted(joints) or ids != sorted(ids):  # the writer sorts them; another writer may not
            return _decode_pose_blocks_one_by_one(cls, payloads)
        return out
    return _decode_pose_blocks_one_by_one(cls, payloads)


def _decode_pose_blocks_one_by_one(cls: Any, payloads: Sequence[bytes]) -> dict[str, Any]:
    """decode_pose_blocks for blocks whose segments or joints differ (MVN's configuration changed)."""
    blocks = []
    for payload in payloads:
        m = cls.FromString(payload)
        n = len(m.dt_ns)
        ids = [int(i) for i in m.segment_ids]
        joints = list(zip((int(a) for a in m.joint_parent), (int(b) for b in m.joint_child), strict=True))
        empty = np.zeros((n, 0))
        pos, quat, ang = (  # a format 2 file's own schema has no second-order flags
            _undelta(getattr(m, f"{f}_e{d}"), n, d, getattr(m, f"{f}_missing"), getattr(m, f"{f}_second_order", False))
            if width
            else empty
            for f, d, width in (
                ("position", DECIMALS_POSITION, len(ids)),
                ("quaternion", DECIMALS_MVN_QUAT, len(ids)),
                ("angles", DECIMALS_DEG, len(joints)),
            )
        )
        times = m.mono_ns + np.cumsum(np.array(m.dt_ns, dtype=np.int64))
        blocks.append(
            (
                times,
                np.array(m.sample_counter, dtype=np.int64),
                np.array(m.time_code_ms, dtype=np.int64),
                ids,
                joints,
                pos.reshape(n, len(ids), 3),
                quat.reshape(n, len(ids), 4),
                ang.reshape(n, len(joints), 3),
            )
        )
    segment_ids = sorted({i for b in blocks for i in b[3]})
    joints = sorted({j for b in blocks for j in b[4]})
    seg_index = {sid: k for k, sid in enumerate(segment_ids)}
    joint_index = {j: k for k, j in enumerate(joints)}
    m_total = sum(b[0].size for b in blocks)
    positions = np.full((m_total, len(segment_ids), 3), np.nan)
    quaternions = np.full((m_total, len(segment_ids), 4), np.nan)
    angles = np.full((m_total, len(joints), 3), np.nan)
    row = 0
    for times, _, _, ids, block_joints, pos, quat, ang in blocks:
        rows = slice(row, row + times.size)
        cols = [seg_index[i] for i in ids]
        positions[rows, cols] = pos
        quaternions[rows, cols] = quat
        angles[rows, [joint_index[j] for j in block_joints]] = ang
        row += times.size
    empty_i = np.zeros(0, dtype=np.int64)
    out: dict[str, Any] = _by_time(
        np.concatenate([empty_i] + [b[0] for b in blocks]),
        sample_counter=np.concatenate([empty_i] + [b[1] for b in blocks]),
        time_code_ms=np.concatenate([empty_i] + [b[2] for b in blocks]),
        positions=positions,
        quaternions=quaternions,
        joint_angles_deg=angles,
    )
    out.update(segment_ids=np.array(segment_ids, dtype=np.int64), joints=joints)
    return out
