"""SessionWriter's bulk writes: N samples of one topic from arrays at once (offline writers: the hw_sim cohort).

The same encodings as the per-sample writes (`daq.recording.writer`), built from
whole arrays: format 2's device blocks straight from array slices.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from daq.errors import RecordingError
from daq.recording import binary
from daq.recording.encode import (
    FMT_GROUND_TRUTH,
    FMT_IMU,
    FMT_PREDICTION,
    FMT_WRENCH_BLOCK,
    encode_interaction_values,
    finish_payload,
    vec_format,
)
from daq.recording.schema import (
    DECIMALS_DEG,
    DECIMALS_MVN_QUAT,
    DECIMALS_POSITION,
    DECIMALS_QUAT,
    DECIMALS_WRENCH,
    IMU_TOPIC,
    PREDICTION_TOPIC,
    TOPIC_GROUND_TRUTH,
    TOPIC_INTERACTION,
    TOPIC_POSE,
    WRENCH_TOPIC,
    divider_metadata,
)
from daq.samples import N_JOINTS, SENSOR_NAMES, PoseSample


class BulkWrites:
    """The write_*_batch methods of SessionWriter (a mixin: SessionWriter provides the state and _add)."""

    path: str
    encoding: str
    _lock: threading.RLock
    _dividers: dict[str, tuple[float, float]]
    _wrench_block: int
    _imu_block: int
    _pose_block: int

    def _add(
        self, topic: str, schema_name: str, mono_ns: int, payload: bytes, channel_meta: Mapping[str, str] | None = None
    ) -> None:
        raise NotImplementedError

    def _add_many(
        self,
        topic: str,
        schema_name: str,
        mono_ns: Sequence[int],
        payloads: Sequence[bytes],
        channel_meta: Mapping[str, str] | None = None,
    ) -> None:
        raise NotImplementedError

    def _emit_wrench_block(self, sensor: str) -> None:
        raise NotImplementedError

    def _emit_imu_block(self, tracker: str) -> None:
        raise NotImplementedError

    def _emit_pose_block(self) -> None:
        raise NotImplementedError

    def write_pose(self, sample: PoseSample) -> None:
        raise NotImplementedError

    def write_interaction_batch(
        self,
        t_ns: np.ndarray,
        q: np.ndarray,
        qdot: np.ndarray,
        tau: np.ndarray,
        wrenches: np.ndarray,
        missing: Sequence[Sequence[str]] | None = None,
    ) -> None:
        """N ticks at once. t_ns: (N,) monotonic ns; q, qdot, tau: (N, 10); wrenches: (N, 3, 6)."""
        t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        n = t.shape[0]
        try:
            values = np.concatenate(
                [
                    np.asarray(q, dtype=float).reshape(n, N_JOINTS),
                    np.asarray(qdot, dtype=float).reshape(n, N_JOINTS),
                    np.asarray(tau, dtype=float).reshape(n, N_JOINTS),
                    np.asarray(wrenches, dtype=float).reshape(n, len(SENSOR_NAMES) * 6),
                ],
                axis=1,
            ).tolist()
        except ValueError as exc:
            raise RecordingError(
                f"{self.path}: /interaction batch: expected N={n} rows of q, qdot, tau (N, 10), "
                f"wrenches (N, 3, 6): {exc}"
            ) from exc
        times = t.tolist()
        self._add_many(
            TOPIC_INTERACTION,
            "rhhi.Interaction",
            times,
            [
                encode_interaction_values(ti, values[i], missing[i] if missing is not None else ())
                for i, ti in enumerate(times)
            ],
        )

    def write_ground_truth_batch(self, t_ns: np.ndarray, tau: np.ndarray) -> None:
        """t_ns: (N,), tau: (N, 10) N·m."""
        t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        rows = _rows(self.path, TOPIC_GROUND_TRUTH, tau, t.shape[0], N_JOINTS)
        times = t.tolist()
        payloads = [finish_payload(FMT_GROUND_TRUTH % (ti, *row)) for ti, row in zip(times, rows, strict=True)]
        self._add_many(TOPIC_GROUND_TRUTH, "rhhi.GroundTruthTau", times, payloads)

    def write_prediction_batch(self, learner: str, t_ns: np.ndarray, tau_hat: np.ndarray) -> None:
        """t_ns: (N,), tau_hat: (N, 10) N·m."""
        t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
        topic = PREDICTION_TOPIC.format(learner)
        rows = _rows(self.path, topic, tau_hat, t.shape[0], N_JOINTS)
        times = t.tolist()
        payloads = [finish_payload(FMT_PREDICTION % (ti, *row, "[]")) for ti, row in zip(times, rows, strict=True)]
        self._add_many(topic, "rhhi.Prediction", times, payloads)

    def write_wrench_batch(
        self,
        sensor: str,
        host_ns: np.ndarray,
        wrench: np.ndarray,
        raw: np.ndarray | None = None,
        overload: np.ndarray | None = None,
    ) -> None:
        """host_ns: (N,), wrench: (N, 6) N/N·m, raw: (N, 6) int counts, overload: (N,) int bits."""
        t = np.asarray(host_ns, dtype=np.int64).reshape(-1)
        n = t.shape[0]
        topic = WRENCH_TOPIC.format(sensor)
        try:
            wrench_values = np.asarray(wrench, dtype=np.float64).reshape(n, 6)
        except ValueError as exc:
            raise RecordingError(f"{self.path}: {topic} batch: expected ({n}, 6) values: {exc}") from exc
        bits = np.zeros(n, dtype=np.int64) if overload is None else np.asarray(overload).astype(np.int64).reshape(n)
        decoded = self._dividers.get(sensor) is None or raw is None
        meta = divider_metadata(self._dividers.get(sensor))
        with self._lock:
            self._emit_wrench_block(sensor)  # samples given one by one before this batch go first
        if self.encoding == "protobuf":
            counts = None if raw is None else np.asarray(raw).astype(np.int64).reshape(n, 6)
            payloads = _wrench_blocks(t, counts, wrench_values if decoded else None, bits, self._wrench_block)
            self._add_many(topic, binary.SCHEMA_WRENCH, t[:: self._wrench_block].tolist(), payloads, meta)
            return
        rows = wrench_values.tolist()
        raws = []
        if raw is not None:
            raws = [",".join(map(str, r)) for r in np.asarray(raw).astype(np.int64).reshape(n, 6).tolist()]
        ovl = bits.tolist()
        times = t.tolist()
        for lo in range(0, n, self._wrench_block):
            hi = min(n, lo + self._wrench_block)
            wrench_text = ""
            if decoded:
                values = [v for row in rows[lo:hi] for v in row]
                wrench_text = vec_format(len(values), DECIMALS_WRENCH) % tuple(values)
            payload = finish_payload(
                FMT_WRENCH_BLOCK
                % (
                    ",".join(map(str, times[lo:hi])),
                    ",".join(["null"] * (hi - lo)),
                    ",".join(raws[lo:hi]),
                    wrench_text,
                    ",".join(map(str, ovl[lo:hi])),
                )
            )
            self._add(topic, "rhhi.RftWrench", times[lo], payload, meta)

    def write_imu_batch(
        self,
        tracker: str,
        host_ns: np.ndarray,
        quaternion: np.ndarray,
        packet_counter: np.ndarray | None = None,
        sample_time_fine: np.ndarray | None = None,
    ) -> None:
        """host_ns: (N,), quaternion: (N, 4) [w, x, y, z], counters: (N,) ints."""
        t = np.asarray(host_ns, dtype=np.int64).reshape(-1)
        n = t.shape[0]
        topic = IMU_TOPIC.format(tracker)
        rows = _rows(self.path, topic, quaternion, n, 4)
        if self.encoding == "protobuf":
            with self._lock:
                self._emit_imu_block(tracker)
            quats = np.asarray(rows, dtype=np.float64)
            pcs = None if packet_counter is None else np.asarray(packet_counter).astype(np.int64).reshape(n)
            stfs = None if sample_time_fine is None else np.asarray(sample_time_fine).astype(np.int64).reshape(n)
            size = self._imu_block
            payloads = _imu_blocks(t, quats, pcs, stfs, size)
            self._add_many(topic, binary.SCHEMA_IMU, t[::size].tolist(), payloads)
            return
        pc = (
            ["null"] * n
            if packet_counter is None
            else [str(v) for v in np.asarray(packet_counter).astype(np.int64).tolist()]
        )
        stf = (
            ["null"] * n
            if sample_time_fine is None
            else [str(v) for v in np.asarray(sample_time_fine).astype(np.int64).tolist()]
        )
        for i, ti in enumerate(t.tolist()):
            self._add(topic, "rhhi.XsensImu", ti, finish_payload(FMT_IMU % (ti, *rows[i], pc[i], stf[i])))

    def write_pose_batch(
        self,
        host_ns: np.ndarray,
        sample_counter: np.ndarray,
        time_code_ms: np.ndarray,
        segments: Mapping[int, tuple[np.ndarray, np.ndarray]],
        joints: Mapping[tuple[int, int], np.ndarray] | None = None,
    ) -> None:
        """N MVN samples: host_ns, sample_counter, time_code_ms (N,); segments {ID: (positions (N, 3) m,
        quaternions (N, 4) w-x-y-z)}; joints {(parent, child): angles (N, 3) degrees}."""
        t = np.asarray(host_ns, dtype=np.int64).reshape(-1)
        n = t.shape[0]
        counters = np.asarray(sample_counter, dtype=np.int64).reshape(n).tolist()
        codes = np.asarray(time_code_ms, dtype=np.int64).reshape(n).tolist()
        ids = sorted(int(k) for k in segments)
        joint_keys = sorted((int(a), int(b)) for a, b in (joints or {}))
        if self.encoding == "protobuf":
            by_id = {int(k): v for k, v in segments.items()}
            by_joint = {(int(a), int(b)): v for (a, b), v in (joints or {}).items()}
            try:
                positions = np.zeros((n, len(ids), 3))
                quaternions = np.zeros((n, len(ids), 4))
                angles = np.zeros((n, len(joint_keys), 3))
                for k, i in enumerate(ids):
                    positions[:, k] = np.asarray(by_id[i][0], dtype=float).reshape(n, 3)
                    quaternions[:, k] = np.asarray(by_id[i][1], dtype=float).reshape(n, 4)
                for k, j in enumerate(joint_keys):
                    angles[:, k] = np.asarray(by_joint[j], dtype=float).reshape(n, 3)
            except ValueError as exc:
                raise RecordingError(
                    f"{self.path}: {TOPIC_POSE} batch: expected N={n} rows per segment: {exc}"
                ) from exc
            with self._lock:
                self._emit_pose_block()  # samples given one by one before this batch go first
            size = self._pose_block
            payloads = _pose_blocks(t, counters, codes, ids, positions, quaternions, joint_keys, angles, size)
            self._add_many(TOPIC_POSE, binary.SCHEMA_POSE, t[::size].tolist(), payloads)
            return
        seg = {
            int(k): (_rows(self.path, TOPIC_POSE, p, n, 3), _rows(self.path, TOPIC_POSE, q, n, 4))
            for k, (p, q) in segments.items()
        }
        jts = {(int(a), int(b)): _rows(self.path, TOPIC_POSE, v, n, 3) for (a, b), v in (joints or {}).items()}
        for i, ti in enumerate(t.tolist()):
            self.write_pose(
                PoseSample(
                    ti,
                    counters[i],
                    codes[i],
                    {k: (np.asarray(p[i]), np.asarray(q[i])) for k, (p, q) in seg.items()},
                    {k: np.asarray(v[i]) for k, v in jts.items()},
                )
            )


def _rows(path: str, topic: str, values: np.ndarray, n: int, width: int) -> list[list[float]]:
    try:
        return np.asarray(values, dtype=float).reshape(n, width).tolist()
    except ValueError as exc:
        raise RecordingError(f"{path}: {topic} batch: expected ({n}, {width}) values: {exc}") from exc


# --------------------------------------------------------------------------- whole blocks at once
# binary.encode_*_arrays encode one block per call, ~20 numpy calls each on a few hundred values; the batch
# writes delta-code all the full blocks of a batch in one pass here (the same integers, the same choice of
# first or second differences per block and field) and only fill each block's protobuf message. The last,
# shorter block of a batch goes through binary's encoder itself. tests/daq/recording/test_bulk_blocks.py
# compares the bytes block by block.


def _block_deltas(
    values: np.ndarray, blocks: int, size: int, decimals: int | None
) -> tuple[list[list[int]], list[list[int]], list[bool]]:
    """binary._deltas of each of `blocks` consecutive blocks of `size` samples of values (blocks * size, w):
    per block (flat differences, flat indices of non-finite values, whether second differences)."""
    if decimals is None:
        q = np.asarray(values, dtype=np.int64).reshape(blocks, size, -1)
        gone = None
    else:
        flat, gone = _quantize(values, decimals)
        flat[gone] = 0
        q = flat.reshape(blocks, size, -1)
    w = q.shape[2]
    with np.errstate(over="ignore"):
        d = np.diff(q, axis=1, prepend=np.zeros((blocks, 1, w), dtype=np.int64))
        second = np.zeros(blocks, dtype=bool)
        if size > 2:
            d2 = d.copy()
            d2[:, 2:] = np.diff(d[:, 1:], axis=1)
            second = _bits(d2[:, 2:], blocks) < _bits(d[:, 2:], blocks)
            d = np.where(second[:, None, None], d2, d)
    rows = d.reshape(blocks, size * w).tolist()
    if gone is None or not gone.any():
        missing: list[list[int]] = [[] for _ in range(blocks)]
    else:
        by_block = gone.reshape(blocks, size * w)
        missing = [np.flatnonzero(row).tolist() for row in by_block]
    return rows, missing, second.tolist()


def _quantize(values: np.ndarray, decimals: int) -> tuple[np.ndarray, np.ndarray]:
    """binary.quantize as an int64 array, and where it is MISSING (never a quantised value: |n| < 2^62)."""
    out = binary._quantized(values, decimals)
    return out, out == binary.MISSING


def _bits(d: np.ndarray, blocks: int) -> np.ndarray:
    """binary._size of each block's differences d (blocks, rows, w): each block's sum as numpy sums it alone."""
    return np.log2(np.abs(d.astype(np.float64)) + 1.0).reshape(blocks, -1).sum(axis=1)


def _block_times(t: np.ndarray, blocks: int, size: int) -> tuple[list[int], list[list[int]]]:
    """Each full block's first time and its dt_ns (0, then each time minus the one before), as binary._times_of."""
    tb = t[: blocks * size].reshape(blocks, size)
    dt = np.diff(tb, axis=1, prepend=tb[:, :1])
    return tb[:, 0].tolist(), dt.tolist()


def _one_call_per_block(encode: Any, arrays: tuple[Any, ...], size: int) -> list[bytes]:
    """encode() of each block of `size` rows of `arrays` (None stays None): what the block encoders below do in
    whole-batch passes, and their reference (tests, bench/cohort_ab.py)."""
    n = arrays[0].shape[0]
    return [encode(*(None if a is None else a[lo : lo + size] for a in arrays)) for lo in range(0, n, size)]


def imu_blocks_one_by_one(t: Any, quats: Any, pcs: Any, stfs: Any, size: int) -> list[bytes]:
    """The reference of _imu_blocks: binary.encode_imu_arrays once per block."""
    return _one_call_per_block(binary.encode_imu_arrays, (t, quats, pcs, stfs), size)


def wrench_blocks_one_by_one(t: Any, counts: Any, wrench: Any, bits: Any, size: int) -> list[bytes]:
    """The reference of _wrench_blocks: binary.encode_wrench_arrays(..., bus_time_s=None) once per block."""
    return _one_call_per_block(
        lambda tb, cb, wb, ob: binary.encode_wrench_arrays(tb, cb, wb, ob, None), (t, counts, wrench, bits), size
    )


def pose_blocks_one_by_one(
    t: Any, counters: Any, codes: Any, ids: Any, positions: Any, quaternions: Any, joints: Any, angles: Any, size: int
) -> list[bytes]:
    """The reference of _pose_blocks: binary.encode_pose_arrays once per block (ids and joints shared)."""
    return _one_call_per_block(
        lambda tb, cb, kb, pb, qb, ab: binary.encode_pose_arrays(tb, cb, kb, ids, pb, qb, joints, ab),
        (t, counters, codes, positions, quaternions, angles),
        size,
    )


def _imu_blocks(
    t: np.ndarray, quats: np.ndarray, pcs: np.ndarray | None, stfs: np.ndarray | None, size: int
) -> list[bytes]:
    """binary.encode_imu_arrays of each block of `size` samples (the last one shorter)."""
    n = t.shape[0]
    blocks = n // size
    payloads: list[bytes] = []
    if blocks:
        cls = binary._CLASSES[binary.SCHEMA_IMU]
        m_ns = blocks * size
        first, dts = _block_times(t, blocks, size)
        rows, missing, second = _block_deltas(quats[:m_ns], blocks, size, DECIMALS_QUAT)
        pc = [-1] * m_ns if pcs is None else pcs[:m_ns].tolist()
        st = [-1] * m_ns if stfs is None else stfs[:m_ns].tolist()
        for k in range(blocks):
            m = cls()
            m.mono_ns = first[k]
            m.dt_ns.extend(dts[k])
            m.quaternion_e7.extend(rows[k])
            m.quaternion_missing.extend(missing[k])
            m.quaternion_second_order = second[k]
            m.packet_counter.extend(pc[k * size : (k + 1) * size])
            m.sample_time_fine.extend(st[k * size : (k + 1) * size])
            payloads.append(m.SerializeToString())
    lo = blocks * size
    if lo < n:
        payloads.append(
            binary.encode_imu_arrays(
                t[lo:], quats[lo:], None if pcs is None else pcs[lo:], None if stfs is None else stfs[lo:]
            )
        )
    return payloads


def _wrench_blocks(
    t: np.ndarray, counts: np.ndarray | None, wrench: np.ndarray | None, bits: np.ndarray, size: int
) -> list[bytes]:
    """binary.encode_wrench_arrays(..., bus_time_s=None) of each block of `size` samples (the last one shorter)."""
    n = t.shape[0]
    blocks = n // size
    payloads: list[bytes] = []
    if blocks:
        cls = binary._CLASSES[binary.SCHEMA_WRENCH]
        m_ns = blocks * size
        first, dts = _block_times(t, blocks, size)
        raw = None if counts is None else _block_deltas(counts[:m_ns], blocks, size, None)
        dec = None if wrench is None else _block_deltas(wrench[:m_ns], blocks, size, DECIMALS_WRENCH)
        ovl = bits[:m_ns].tolist()
        everyone = list(range(size))
        for k in range(blocks):
            m = cls()
            m.mono_ns = first[k]
            m.dt_ns.extend(dts[k])
            if raw is not None:
                m.raw.extend(raw[0][k])
                m.raw_second_order = raw[2][k]
            if dec is not None:
                m.wrench_e4.extend(dec[0][k])
                m.wrench_missing.extend(dec[1][k])
                m.wrench_second_order = dec[2][k]
            m.overload.extend(ovl[k * size : (k + 1) * size])
            m.bus_time_missing.extend(everyone)
            payloads.append(m.SerializeToString())
    lo = blocks * size
    if lo < n:
        payloads.append(
            binary.encode_wrench_arrays(
                t[lo:],
                None if counts is None else counts[lo:],
                None if wrench is None else wrench[lo:],
                bits[lo:],
                None,
            )
        )
    return payloads


def _pose_blocks(
    t: np.ndarray,
    counters: list[int],
    codes: list[int],
    ids: list[int],
    positions: np.ndarray,
    quaternions: np.ndarray,
    joint_keys: list[tuple[int, int]],
    angles: np.ndarray,
    size: int,
) -> list[bytes]:
    """binary.encode_pose_arrays of each block of `size` samples (the last one shorter)."""
    n = t.shape[0]
    blocks = n // size
    payloads: list[bytes] = []
    if blocks:
        cls = binary._CLASSES[binary.SCHEMA_POSE]
        m_ns = blocks * size
        first, dts = _block_times(t, blocks, size)
        fields = [
            (name, _block_deltas(values[:m_ns], blocks, size, decimals), decimals)
            for name, values, decimals, count in (
                ("position", positions, DECIMALS_POSITION, len(ids)),
                ("quaternion", quaternions, DECIMALS_MVN_QUAT, len(ids)),
                ("angles", angles, DECIMALS_DEG, len(joint_keys)),
            )
            if count
        ]
        parents = [a for a, _ in joint_keys]
        children = [b for _, b in joint_keys]
        for k in range(blocks):
            m = cls()
            m.mono_ns = first[k]
            m.dt_ns.extend(dts[k])
            m.sample_counter.extend(counters[k * size : (k + 1) * size])
            m.time_code_ms.extend(codes[k * size : (k + 1) * size])
            m.segment_ids.extend(ids)
            m.joint_parent.extend(parents)
            m.joint_child.extend(children)
            for name, (rows, missing, second), decimals in fields:
                getattr(m, f"{name}_e{decimals}").extend(rows[k])
                getattr(m, f"{name}_missing").extend(missing[k])
                setattr(m, f"{name}_second_order", second[k])
            payloads.append(m.SerializeToString())
    lo = blocks * size
    if lo < n:
        payloads.append(
            binary.encode_pose_arrays(
                t[lo:], counters[lo:], codes[lo:], ids, positions[lo:], quaternions[lo:], joint_keys, angles[lo:]
            )
        )
    return payloads
