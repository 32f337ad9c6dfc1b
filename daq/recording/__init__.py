"""Record a session to one MCAP file, read it back as numpy arrays split by trial, and recover killed files.

Layout (docs/recording.md has the full field list): one channel per topic,
JSON messages with a JSON Schema each, zstd chunks. Log time is the host
wall clock (UTC ns) computed as ``monotonic ns + offset`` with the offset
``wall - monotonic`` fixed when the writer starts, so log times never jump
when NTP steps the wall clock; every payload also carries ``mono_ns`` (and
the device's own counter where it has one).

A chunk is closed (``mcap.writer.Writer.flush``: chunk written, stream
flushed to the OS) before it would span ``chunk_interval_s`` of log time,
and at least once per ``chunk_interval_s`` of real time while messages
arrive, so a daemon killed with SIGKILL loses at most the open chunk: the
last second. ``recover`` rewrites such a file (no summary, no footer, maybe
a torn last chunk) into a valid one with every complete chunk.

The modules, one job each (import from here; the modules are the layout):

- ``schema``: the file's vocabulary: profile, topic names (event kinds: daq.events),
  decimals written, the JSON Schemas, the /rft channel metadata.
- ``encode``: samples -> payload bytes (pure); ``Transform``, ``tf_from_poses``.
- ``writer``: ``SessionWriter``: channels, chunk timing, metadata, attachments.
- ``scan``: one checked pass over a file's records, tolerant of damage or not;
  ``iter_chunk_spans``.
- ``decode``: payload bodies -> numpy arrays (pure), the inverse of ``encode``.
- ``trials``: ``Event``, ``Trial``, ``split_trials``.
- ``reader``: ``read_session`` -> ``Session``.
- ``recover``: ``recover`` a killed writer's file.
- ``recorder``: ``Recorder``, the daemon's consumer that writes a session from its own thread
  (imported from ``daq.recording.recorder``; it is the daemon's, not the file format's).
"""

from daq.recording.encode import (
    Transform,
    encode_imu,
    encode_interaction,
    encode_pose,
    encode_tf,
    encode_wrench,
    encode_wrench_block,
    tf_from_poses,
)
from daq.recording.reader import Session, read_session
from daq.recording.recover import recover
from daq.recording.scan import MAX_CHUNK_UNCOMPRESSED, iter_chunk_spans
from daq.recording.schema import (
    DECIMALS_ANGLE,
    DECIMALS_DEG,
    DECIMALS_MVN_QUAT,
    DECIMALS_POSITION,
    DECIMALS_QUAT,
    DECIMALS_RATE,
    DECIMALS_TORQUE,
    DECIMALS_WRENCH,
    DECIMALS_WRENCH_COMPENSATED,
    IMU_TOPIC,
    PREDICTION_TOPIC,
    PROFILE,
    SCHEMAS,
    SESSION_FORMAT_VERSION,
    TOPIC_DIAGNOSTICS,
    TOPIC_EVENTS,
    TOPIC_GROUND_TRUTH,
    TOPIC_INTERACTION,
    TOPIC_POSE,
    TOPIC_TF,
    WRENCH_TOPIC,
)
from daq.recording.trials import Event, Trial, split_trials
from daq.recording.writer import SessionWriter

__all__ = [
    # schema
    "DECIMALS_ANGLE",
    "DECIMALS_DEG",
    "DECIMALS_MVN_QUAT",
    "DECIMALS_POSITION",
    "DECIMALS_QUAT",
    "DECIMALS_RATE",
    "DECIMALS_TORQUE",
    "DECIMALS_WRENCH",
    "DECIMALS_WRENCH_COMPENSATED",
    "IMU_TOPIC",
    "PREDICTION_TOPIC",
    "PROFILE",
    "SCHEMAS",
    "SESSION_FORMAT_VERSION",
    "TOPIC_DIAGNOSTICS",
    "TOPIC_EVENTS",
    "TOPIC_GROUND_TRUTH",
    "TOPIC_INTERACTION",
    "TOPIC_POSE",
    "TOPIC_TF",
    "WRENCH_TOPIC",
    # encode
    "Transform",
    "encode_imu",
    "encode_interaction",
    "encode_pose",
    "encode_tf",
    "encode_wrench",
    "encode_wrench_block",
    "tf_from_poses",
    # writer
    "SessionWriter",
    # scan
    "MAX_CHUNK_UNCOMPRESSED",
    "iter_chunk_spans",
    # trials
    "Event",
    "Trial",
    "split_trials",
    # reader
    "Session",
    "read_session",
    # recover
    "recover",
]
