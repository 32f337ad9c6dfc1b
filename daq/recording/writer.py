"""SessionWriter: one session to one MCAP file (channels, chunk timing, metadata, attachments), thread-safe.

Log time is the host wall clock (UTC ns) computed as ``monotonic ns +
offset`` with the offset ``wall - monotonic`` fixed when the writer starts,
so log times never jump when NTP steps the wall clock; every payload also
carries ``mono_ns`` (and the device's own counter where it has one).

A chunk is closed (``mcap.writer.Writer.flush``: chunk written, stream
flushed to the OS) before it would span ``chunk_interval_s`` of log time,
and at least once per ``chunk_interval_s`` of real time while messages
arrive, so a daemon killed with SIGKILL loses at most the open chunk: the
last second (`daq.recording.recover` saves the rest).
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import mcap.writer
import numpy as np
import zstandard
from mcap.writer import CompressionType, IndexType, Writer

from daq.errors import RecordingError
from daq.recording import binary
from daq.recording.bulk import BulkWrites
from daq.recording.encode import (
    FMT_GROUND_TRUTH,
    FMT_PREDICTION,
    Transform,
    compact_json,
    encode_imu,
    encode_interaction,
    encode_pose,
    encode_tf,
    encode_wrench_block,
    finish_payload,
)
from daq.recording.native import (
    NATIVE_SCHEMA_DATA,
    TOPIC_LOG,
    TOPIC_SCENE,
    encode_cuff_arrows,
    encode_frame_transforms,
    encode_log,
    event_text,
)
from daq.recording.schema import (
    IMU_TOPIC,
    PREDICTION_TOPIC,
    PROFILE,
    SCHEMAS,
    TOPIC_DIAGNOSTICS,
    TOPIC_EVENTS,
    TOPIC_GROUND_TRUTH,
    TOPIC_INTERACTION,
    TOPIC_POSE,
    TOPIC_TF,
    WRENCH_TOPIC,
    divider_metadata,
)
from daq.samples import N_JOINTS, ImuSample, InteractionSample, PoseSample, WrenchSample

# format 3 (binary device topics, first or second differences; format 2 had first only) and format 1
# (JSON throughout)
ENCODINGS = ("protobuf", "json")
ZSTD_LEVELS = range(1, 23)


def schema_record(schema_name: str, encoding: str = "protobuf") -> tuple[str, str, bytes]:
    """(message encoding, schema encoding, schema data) of a schema name in a file of `encoding`.

    Format 2 writes the device blocks and Foxglove's own types (/tf, /scene/cuffs, /log) as protobuf
    with their schemas as FileDescriptorSets; everything else is JSON with a JSON Schema."""
    if schema_name in binary.SCHEMA_NAMES.values():
        return "protobuf", "protobuf", binary.SCHEMA_DATA
    if encoding == "protobuf" and schema_name in NATIVE_SCHEMA_DATA:
        return "protobuf", "protobuf", NATIVE_SCHEMA_DATA[schema_name]
    return "json", "jsonschema", json.dumps(SCHEMAS[schema_name]).encode()


class _LevelledZstd:
    """Stands in for the zstandard module inside mcap.writer, whose chunks always use zstd's default level 3.

    mcap.writer calls `zstandard.compress(data)` when it closes a chunk, which
    happens only inside the writer calls a SessionWriter makes under its lock;
    each SessionWriter sets its level for its thread before those calls.
    """

    def __init__(self) -> None:
        self._local = threading.local()

    def set_level(self, level: int) -> None:
        self._local.level = level

    def compress(self, data: bytes, level: int | None = None) -> bytes:
        chosen = getattr(self._local, "level", 3) if level is None else level
        compressors = getattr(self._local, "compressors", None)
        if compressors is None:
            compressors = self._local.compressors = {}
        compressor = compressors.get(chosen)
        if compressor is None:
            compressor = compressors[chosen] = zstandard.ZstdCompressor(level=chosen)
        return compressor.compress(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(zstandard, name)


_ZSTD = _LevelledZstd()
mcap.writer.zstandard = _ZSTD  # type: ignore[assignment]


def _same_keys(a: PoseSample, b: PoseSample) -> bool:
    """The same segment and joint keys: the same `binary.pose_layout` without sorting them (MVN sends the same
    set every sample)."""
    return a.segments.keys() == b.segments.keys() and a.joints.keys() == b.joints.keys()


class SessionWriter(BulkWrites):
    """Write one session to an MCAP file; thread-safe; a context manager.

    path: the .mcap file (created/overwritten). metadata: the session metadata
    (pair, persona, task, subject {height_m, mass_kg, ...}, sensors, ...), any
    JSON-able values; written as MCAP metadata records "session" (flattened,
    readable in Foxglove) and "rhhi.session" (the exact JSON the reader uses).
    wall_minus_monotonic_ns: the fixed offset log time = monotonic + offset;
    default: measured now. Offline writers (hw_sim) pass their own so files are
    reproducible. chunk_interval_s: the longest span of a chunk, in log time
    and in real time (≤ 1 s keeps the loss of a killed writer under a second).
    tf_max_rate_hz: /tf is derived from q (recorded in full on /interaction) and
    only drives Foxglove's 3D panel, so write_tf drops calls closer together than
    this (None: keep every one).
    wrench_dividers: {sensor: (force_divider, torque_divider)} of sensors whose
    WrenchSample.wrench is exactly raw / divider (the RFT80 decoding): their
    samples with raw counts are written as counts only, the dividers go in the
    channel metadata and the reader divides. Saves ~180 MB/hour at full rate;
    without it both counts and N/N·m are written.
    wrench_block: RFT80 samples per /rft message (default 100 in format 3, 10 in
    format 1: one message per 100 or 10 ms at 1000 Hz). Per-message overhead
    (record header, message index: 47 bytes) dominated the file at one message per
    sample; 1 gives one sample per message. Buffered samples are written on
    flush/close, and flush_if_due flushes once a second, so a kill loses no more.
    encoding: "protobuf" (format 3: the device topics /rft, /xsens/imu and
    /xsens/mvn/pose as protobuf blocks, `daq.recording.binary`; the rest JSON) or
    "json" (format 1, JSON throughout, as files before format 2). imu_block,
    pose_block: tracker and MVN samples per message in format 3 (50: 0.5 s at 100 Hz).
    real_time_chunks: also close a chunk after chunk_interval_s of real time (a live recorder's loss
    bound); False for an off-line writer (hw_sim's cohort), whose file bytes then depend on its
    content alone, not on how busy the machine was.
    zstd_level: the chunks' zstd level, 1-22 (bench/README.md: size and CPU per level; 14 by default, where
    zstd's optimal parser starts on chunks this size: ~10 % smaller than 3 for ~2.4 % of a core at full rate).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        metadata: Mapping[str, Any] | None = None,
        *,
        wall_minus_monotonic_ns: int | None = None,
        chunk_interval_s: float = 1.0,
        chunk_size_bytes: int = 8 << 20,
        tf_max_rate_hz: float | None = 30.0,
        wrench_dividers: Mapping[str, tuple[float, float]] | None = None,
        wrench_block: int | None = None,
        encoding: str = "protobuf",
        zstd_level: int = 14,
        imu_block: int = 50,
        pose_block: int = 50,
        real_time_chunks: bool = True,
    ) -> None:
        self.path = os.fspath(path)
        if encoding not in ENCODINGS:
            raise RecordingError(f"{self.path}: encoding: expected one of {', '.join(ENCODINGS)}, got {encoding!r}")
        if not isinstance(zstd_level, int) or zstd_level not in ZSTD_LEVELS:
            raise RecordingError(f"{self.path}: zstd_level: expected an integer 1-22, got {zstd_level!r}")
        self.encoding = encoding
        self.format_version = "3" if encoding == "protobuf" else "1"
        self._zstd_level = zstd_level
        for name, value in (("imu_block", imu_block), ("pose_block", pose_block)):
            if int(value) < 1:
                raise RecordingError(f"{self.path}: {name}: expected ≥ 1 samples, got {value!r}")
        self._imu_block = int(imu_block)
        self._pose_block = int(pose_block)
        self._imu_buffers: dict[str, list[ImuSample]] = {}
        self._pose_buffer: list[PoseSample] = []
        if not chunk_interval_s > 0:
            raise RecordingError(f"{self.path}: chunk_interval_s: expected > 0, got {chunk_interval_s!r}")
        if wall_minus_monotonic_ns is None:
            wall_minus_monotonic_ns = time.time_ns() - time.monotonic_ns()
        self.wall_minus_monotonic_ns = int(wall_minus_monotonic_ns)
        self._interval_ns = int(chunk_interval_s * 1e9)
        self._real_time_chunks = bool(real_time_chunks)
        self._tf_min_step_ns = 0 if not tf_max_rate_hz else int(1e9 / tf_max_rate_hz)
        self._tf_due_ns: int | None = None
        self._dividers = {str(k): (float(v[0]), float(v[1])) for k, v in (wrench_dividers or {}).items()}
        if wrench_block is None:
            wrench_block = 100 if encoding == "protobuf" else 10
        if int(wrench_block) < 1:
            raise RecordingError(f"{self.path}: wrench_block: expected ≥ 1 samples, got {wrench_block!r}")
        self._wrench_block = int(wrench_block)
        self._wrench_buffers: dict[str, list[WrenchSample]] = {}
        self._lock = threading.RLock()
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self.message_counts: dict[str, int] = {}
        self._chunk_min_ns: int | None = None
        self._chunk_max_ns = 0
        self._chunk_opened_real_ns = 0
        self._closed = False
        self._open_output(chunk_size_bytes)
        meta = dict(metadata or {})
        start_wall_ns = time.monotonic_ns() + self.wall_minus_monotonic_ns
        self.write_metadata(
            "rhhi.time",
            {
                "wall_minus_monotonic_ns": str(self.wall_minus_monotonic_ns),
                "start_wall_ns": str(start_wall_ns),
                "start_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(start_wall_ns / 1e9)),
                "format_version": self.format_version,
                "software_version": _software_version(),
            },
        )
        self.write_metadata("session", _flatten(meta))
        self.write_metadata("rhhi.session", {"json": compact_json(meta)})

    # -- lifecycle

    def _open_output(self, chunk_size_bytes: int) -> None:
        """Create the file and start the MCAP writer (a live mirror publishes instead: daq.recording.live)."""
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
            # All indexes: Foxglove's indexed reader refuses chunks without message indexes.
            self._writer = Writer(
                self._file, chunk_size=chunk_size_bytes, compression=CompressionType.ZSTD, index_types=IndexType.ALL
            )
            _ZSTD.set_level(self._zstd_level)
            self._writer.start(profile=PROFILE, library=f"rhhi-daq.recording/{self.format_version}")
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot create the session file: {exc.strerror or exc}") from exc

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; close the file. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._emit_blocks()
            self._closed = True
            try:
                _ZSTD.set_level(self._zstd_level)
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
            except OSError as exc:
                raise RecordingError(f"{self.path}: cannot finish the session file: {exc.strerror or exc}") from exc
            finally:
                self._file.close()

    def flush(self) -> None:
        """Close the open chunk now and hand it to the OS (survives SIGKILL of this process)."""
        with self._lock:
            self._check_open()
            self._emit_blocks()
            try:
                _ZSTD.set_level(self._zstd_level)
                self._writer.flush()
            except OSError as exc:
                self._fail(exc)
            self._chunk_min_ns = None

    def flush_if_due(self, now_monotonic_ns: int | None = None) -> bool:
        """Flush if the open chunk is older than chunk_interval_s of real time (call from a timer)."""
        now = time.monotonic_ns() if now_monotonic_ns is None else now_monotonic_ns
        with self._lock:
            if self._chunk_min_ns is not None and now - self._chunk_opened_real_ns >= self._interval_ns:
                self.flush()
                return True
        return False

    def _check_open(self) -> None:
        if self._closed:
            raise RecordingError(f"{self.path}: the session file is closed")

    def _fail(self, exc: OSError) -> None:
        # A full disk: stop, keep what is on disk (recover can finish it), say so in one line.
        self._closed = True
        try:
            self._file.close()
        except OSError:
            pass
        raise RecordingError(
            f"{self.path}: writing failed ({exc.strerror or exc}); recording stopped, "
            f"what was written can be saved with `rhhi recover {self.path} OUT`"
        ) from exc

    # -- channels

    def _channel(self, topic: str, schema_name: str, metadata: Mapping[str, str] | None = None) -> int:
        channel_id = self._channels.get(topic)
        if channel_id is None:
            schema_id = self._schemas.get(schema_name)
            encoding, schema_encoding, data = schema_record(schema_name, self.encoding)
            if schema_id is None:
                schema_id = self._writer.register_schema(name=schema_name, encoding=schema_encoding, data=data)
                self._schemas[schema_name] = schema_id
            channel_id = self._writer.register_channel(
                topic=topic, message_encoding=encoding, schema_id=schema_id, metadata=dict(metadata or {})
            )
            self._channels[topic] = channel_id
            self._sequence[channel_id] = 0
            self.message_counts[topic] = 0
        return channel_id

    def _add(
        self, topic: str, schema_name: str, mono_ns: int, payload: bytes, channel_meta: Mapping[str, str] | None = None
    ) -> None:
        self._add_many(topic, schema_name, (mono_ns,), (payload,), channel_meta)

    def _add_many(
        self,
        topic: str,
        schema_name: str,
        mono_ns: Sequence[int],
        payloads: Sequence[bytes],
        channel_meta: Mapping[str, str] | None = None,
    ) -> None:
        """Messages of one topic in order (the batch writes hand a second of them at once): the lock, the
        channel and the zstd level are taken once; chunks close between them as for single messages."""
        offset = self.wall_minus_monotonic_ns
        with self._lock:
            self._check_open()
            _ZSTD.set_level(self._zstd_level)
            try:
                channel_id = self._channel(topic, schema_name, channel_meta)
                sequence = self._sequence[channel_id]
                add_message = self._writer.add_message
                for mono, payload in zip(mono_ns, payloads, strict=True):
                    log_ns = int(mono) + offset
                    if log_ns < 0:
                        raise RecordingError(f"{self.path}: {topic}: expected a monotonic time ≥ -offset, got {mono}")
                    lo = self._chunk_min_ns
                    if lo is None:
                        self._chunk_min_ns = self._chunk_max_ns = log_ns
                        self._chunk_opened_real_ns = time.monotonic_ns()
                    else:
                        hi = self._chunk_max_ns
                        if max(hi, log_ns) - min(lo, log_ns) >= self._interval_ns or (
                            self._real_time_chunks
                            and time.monotonic_ns() - self._chunk_opened_real_ns >= self._interval_ns
                        ):
                            self._writer.flush()
                            self._chunk_min_ns = self._chunk_max_ns = log_ns
                            self._chunk_opened_real_ns = time.monotonic_ns()
                        elif log_ns < lo:
                            self._chunk_min_ns = log_ns
                        elif log_ns > hi:
                            self._chunk_max_ns = log_ns
                    sequence += 1
                    self._sequence[channel_id] = sequence
                    add_message(
                        channel_id=channel_id, log_time=log_ns, data=payload, publish_time=log_ns, sequence=sequence
                    )
                    self.message_counts[topic] += 1
            except OSError as exc:
                self._fail(exc)

    # -- per-sample writes (the daemon's consumers)

    def write_wrench(self, sample: WrenchSample) -> None:
        """One RFT80 sample on /rft/<sensor>/wrench (buffered into blocks of wrench_block samples)."""
        with self._lock:
            self._check_open()
            buffer = self._wrench_buffers.setdefault(sample.sensor, [])
            if buffer and (buffer[0].raw is None) != (sample.raw is None):
                self._emit_wrench_block(sample.sensor)  # a block is all counts or all decoded
                buffer = self._wrench_buffers[sample.sensor]
            buffer.append(sample)
            if len(buffer) >= self._wrench_block:
                self._emit_wrench_block(sample.sensor)

    def _emit_wrench_block(self, sensor: str) -> None:
        samples = self._wrench_buffers.get(sensor)
        if not samples:
            return
        self._wrench_buffers[sensor] = []
        dividers = self._dividers.get(sensor)
        if self.encoding == "protobuf":
            schema, payload = binary.SCHEMA_WRENCH, binary.encode_wrench_samples(samples, decoded=dividers is None)
        else:
            schema, payload = "rhhi.RftWrench", encode_wrench_block(samples, decoded=dividers is None)
        self._add(WRENCH_TOPIC.format(sensor), schema, samples[0].host_ns, payload, divider_metadata(dividers))

    def _emit_blocks(self) -> None:
        for sensor in list(self._wrench_buffers):
            self._emit_wrench_block(sensor)
        for tracker in list(self._imu_buffers):
            self._emit_imu_block(tracker)
        self._emit_pose_block()

    def write_imu(self, sample: ImuSample) -> None:
        """One tracker orientation on /xsens/imu/<tracker> (format 2: buffered into blocks of imu_block)."""
        if self.encoding == "json":
            self._add(IMU_TOPIC.format(sample.tracker), "rhhi.XsensImu", sample.host_ns, encode_imu(sample))
            return
        with self._lock:
            self._check_open()
            buffer = self._imu_buffers.setdefault(sample.tracker, [])
            buffer.append(sample)
            if len(buffer) >= self._imu_block:
                self._emit_imu_block(sample.tracker)

    def _emit_imu_block(self, tracker: str) -> None:
        samples = self._imu_buffers.get(tracker)
        if samples:
            self._imu_buffers[tracker] = []
            self._add(
                IMU_TOPIC.format(tracker), binary.SCHEMA_IMU, samples[0].host_ns, binary.encode_imu_samples(samples)
            )

    def write_pose(self, sample: PoseSample) -> None:
        """One MVN sample on /xsens/mvn/pose (format 2: buffered into blocks of pose_block with the same segments)."""
        if self.encoding == "json":
            self._add(TOPIC_POSE, "rhhi.MvnPose", sample.host_ns, encode_pose(sample))
            return
        with self._lock:
            self._check_open()
            buffer = self._pose_buffer
            if (
                buffer
                and not _same_keys(buffer[0], sample)
                and binary.pose_layout(buffer[0]) != binary.pose_layout(sample)
            ):
                self._emit_pose_block()
            self._pose_buffer.append(sample)
            if len(self._pose_buffer) >= self._pose_block:
                self._emit_pose_block()

    def _emit_pose_block(self) -> None:
        samples = self._pose_buffer
        if samples:
            self._pose_buffer = []
            self._add(TOPIC_POSE, binary.SCHEMA_POSE, samples[0].host_ns, binary.encode_pose_samples(samples))

    def write_interaction(self, sample: InteractionSample) -> None:
        """One 100 Hz tick on /interaction (log time = the grid time)."""
        self._add(TOPIC_INTERACTION, "rhhi.Interaction", sample.t_ns, encode_interaction(sample))

    def write_prediction(self, learner: str, t_ns: int, tau_hat: np.ndarray, flags: Sequence[str] = ()) -> None:
        """τ̂ (10,) N·m of `learner` for grid time t_ns on /prediction/<learner>."""
        values = np.asarray(tau_hat, dtype=float).reshape(N_JOINTS).tolist()
        payload = finish_payload(FMT_PREDICTION % (t_ns, *values, compact_json(list(flags))))
        self._add(PREDICTION_TOPIC.format(learner), "rhhi.Prediction", t_ns, payload)

    def write_ground_truth(self, t_ns: int, tau: np.ndarray) -> None:
        """The simulator's true therapist torques (10,) N·m at t_ns on /ground_truth/tau."""
        values = np.asarray(tau, dtype=float).reshape(N_JOINTS).tolist()
        self._add(TOPIC_GROUND_TRUTH, "rhhi.GroundTruthTau", t_ns, finish_payload(FMT_GROUND_TRUTH % (t_ns, *values)))

    def write_event(self, kind: str, host_ns: int, /, **fields: Any) -> None:
        """An event on /events: kind (EVENT_* constants) at host monotonic ns, with JSON-able fields.

        trial.start takes variation=, repetition=; mark takes index= (the task point).
        """
        if "kind" in fields or "mono_ns" in fields:
            raise RecordingError(f"{self.path}: /events: 'kind' and 'mono_ns' are reserved field names")
        body = {"kind": str(kind), "mono_ns": int(host_ns), **fields}
        self._add(TOPIC_EVENTS, "rhhi.Event", host_ns, compact_json(body).encode())
        if self.encoding == "protobuf":  # the same event as a line in Foxglove's Log panel
            wall_ns = int(host_ns) + self.wall_minus_monotonic_ns
            self._add(TOPIC_LOG, "foxglove.Log", host_ns, encode_log(wall_ns, event_text(str(kind), fields)))

    def write_diagnostics(self, host_ns: int, diagnostics: Mapping[str, Any]) -> None:
        """A free-form diagnostics dict (rates, drops, parse errors, overloads, latency) on /diagnostics."""
        body = {**diagnostics, "mono_ns": int(host_ns)}
        self._add(TOPIC_DIAGNOSTICS, "rhhi.Diagnostics", host_ns, compact_json(body).encode())

    def write_tf(self, host_ns: int, transforms: Iterable[Transform | tuple]) -> None:
        """Frame transforms (see `tf_from_poses`) as foxglove.FrameTransforms on /tf (rate-limited)."""
        host_ns = int(host_ns)
        with self._lock:
            step, due = self._tf_min_step_ns, self._tf_due_ns
            if step:
                if due is not None and due - step <= host_ns < due:
                    return
                # keep the average rate at tf_max_rate_hz: the next slot follows the last, not the last call
                due = host_ns + step if due is None or host_ns >= due + step or host_ns < due - step else due + step
                self._tf_due_ns = due
        wall_ns = int(host_ns) + self.wall_minus_monotonic_ns
        payload = (
            encode_frame_transforms(wall_ns, transforms)
            if self.encoding == "protobuf"
            else encode_tf(wall_ns, transforms)
        )
        self._add(TOPIC_TF, "foxglove.FrameTransforms", host_ns, payload)

    def write_scene(self, host_ns: int, wrenches: np.ndarray) -> None:
        """The cuffs' forces (compensated wrenches (3, 6), sensor frames) as arrows on /scene/cuffs
        (foxglove.SceneUpdate; call at a low rate, e.g. with /tf)."""
        wall_ns = int(host_ns) + self.wall_minus_monotonic_ns
        self._add(TOPIC_SCENE, "foxglove.SceneUpdate", host_ns, encode_cuff_arrows(wall_ns, wrenches))

    def attach_urdf(self, urdf_text: str, name: str = "body.urdf") -> None:
        """Attach the session's body model as URDF (`rhhi model --urdf`), for viewers such as Foxglove."""
        self._attach(name, "application/xml", urdf_text.encode())

    def write_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """An MCAP metadata record (string values), e.g. sensor identities found at start-up."""
        with self._lock:
            self._check_open()
            try:
                self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
            except OSError as exc:
                self._fail(exc)

    def attach_calibration(
        self, toml_text: str | bytes, name: str = "calibration.toml", wall_ns: int | None = None
    ) -> None:
        """Attach the calibration file (TOML text) as it was when the session ran.

        wall_ns: the attachment's create/log time, UTC ns (default now; offline writers pass their own
        so that their files are reproducible)."""
        data = toml_text.encode() if isinstance(toml_text, str) else bytes(toml_text)
        self._attach(name, "application/toml", data, wall_ns)

    def _attach(self, name: str, media_type: str, data: bytes, wall_ns: int | None = None) -> None:
        now = time.time_ns() if wall_ns is None else int(wall_ns)
        with self._lock:
            self._check_open()
            try:
                self._writer.add_attachment(create_time=now, log_time=now, name=name, media_type=media_type, data=data)
            except OSError as exc:
                self._fail(exc)


def _software_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"rhhi {version('rhhi')}, mcap {version('mcap')}"
    except PackageNotFoundError:
        return "rhhi (not installed)"


def _flatten(meta: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    for key, value in meta.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, name + "."))
        elif isinstance(value, str):
            out[name] = value
        else:
            out[name] = compact_json(value)
    return out
