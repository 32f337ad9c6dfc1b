"""The recorder consumer: every sample, tick, event and diagnostics into the session's MCAP file, off the tick path.

The daemon's threads only put items on a queue; one writer thread owns the
`SessionWriter`, so disk I/O never delays a grid tick. A write that fails
(a full disk: OSError ENOSPC / EFBIG, surfaced by SessionWriter as a
RecordingError) stops recording with one clear error, keeps what was written
(`rhhi recover` finishes the file) and leaves acquisition running.
"""

from __future__ import annotations

import queue
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from daq.consumers import Consumer
from daq.errors import RecordingError
from daq.samples import ImuSample, InteractionSample, PoseSample, WrenchSample

WriterFactory = Callable[..., Any]  # (path, metadata, **options) -> a daq.recording.SessionWriter


def _default_factory(path: Any, metadata: Mapping[str, Any], **options: Any) -> Any:
    from daq.recording import SessionWriter

    return SessionWriter(path, metadata, **options)


class Recorder(Consumer):
    """Writes the daemon's stream to one MCAP file per session, from its own thread.

    max_queue: items waiting beyond this are dropped and counted (the disk cannot
    keep up: better a counted gap than unbounded memory). writer_factory builds
    the SessionWriter (tests may wrap it).
    """

    name = "recorder"

    def __init__(
        self, writer_factory: WriterFactory | None = None, max_queue: int = 200_000, mirror: Any = None
    ) -> None:
        self.writer_factory = writer_factory or _default_factory
        # a SessionWriter-like object that gets every write too, with or without a session file
        # (daq.recording.live.LiveServer: the session served to the Foxglove app); its failures are counted
        self.mirror = mirror
        self.mirror_errors = 0
        self.max_queue = max_queue
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._writer: Any = None
        self.path: Path | None = None
        self.error: str | None = None
        self.queue_drops = 0
        self.dropped_after_error = 0
        self.written = 0
        self.handed: dict[str, int] = {}  # raw samples handed to this session's file, by topic
        self._active = False  # a session file is open (or being opened) and healthy
        self._thread = threading.Thread(target=self._run, name="rhhi-recorder", daemon=True)
        self._stopped = threading.Event()
        self._thread.start()

    # -- session control (called from the control thread; wait for the writer thread) -------------
    def open(
        self,
        path: str | Path,
        metadata: Mapping[str, Any],
        *,
        calibration_toml: str | None = None,
        extra_metadata: Mapping[str, Mapping[str, str]] | None = None,
        urdf: str | None = None,
        **options: Any,
    ) -> None:
        """Open the session file; raises RecordingError if it cannot be created (urdf: the body's URDF to attach)."""
        self.error = None
        self.queue_drops = self.dropped_after_error = 0
        self.handed = {}
        done: dict[str, Any] = {}
        extra = dict(extra_metadata or {})
        self._call(("open", Path(path), dict(metadata), calibration_toml, extra, urdf, options, done))
        if "error" in done:
            raise RecordingError(done["error"])
        self._active = True

    def close_session(self) -> dict[str, Any]:
        """Finish the open file (summary, footer); returns {path, messages, error}."""
        self._active = False
        done: dict[str, Any] = {}
        self._call(("close", done))
        return done

    def _call(self, item: tuple, timeout_s: float = 60.0) -> None:
        event = threading.Event()
        self._queue.put(("call", item, event))
        if not event.wait(timeout_s):
            raise RecordingError(f"{self.path}: the recorder did not answer within {timeout_s} s")

    @property
    def recording(self) -> bool:
        return self._active and self.error is None

    def _submit(self, method: str, *args: Any, **kwargs: Any) -> None:
        """Queue one SessionWriter call for the writer thread (nothing while no session file is open nor a mirror)."""
        if not self._active:
            if self.mirror is None:
                return
        elif self.error is not None and self.mirror is None:
            self.dropped_after_error += 1
            return
        if self._queue.qsize() >= self.max_queue:
            self.queue_drops += 1
            return
        self._queue.put((method, args, kwargs))

    # -- RecordingSink (daq.consumers): what the daemon and its consumers add to the recording ------
    def write_prediction(self, learner: str, t_ns: int, tau_hat: np.ndarray, flags: Sequence[str] = ()) -> None:
        self._submit("write_prediction", learner, t_ns, np.array(tau_hat, dtype=np.float64), list(flags))

    def write_event(self, kind: str, host_ns: int, /, **fields: Any) -> None:
        self._submit("write_event", kind, host_ns, **fields)

    def write_diagnostics(self, host_ns: int, diagnostics: Mapping[str, Any]) -> None:
        self._submit("write_diagnostics", host_ns, diagnostics)

    def write_ground_truth(self, t_ns: int, tau: np.ndarray) -> None:
        """The simulator's true τ (simulation only) on /ground_truth/tau."""
        self._submit("write_ground_truth", t_ns, tau)

    def write_tf(self, host_ns: int, transforms: Any) -> None:
        """The body model's frames on /tf (daq.recording.native.body_transforms)."""
        self._submit("write_tf", host_ns, transforms)

    def write_scene(self, host_ns: int, wrenches: np.ndarray) -> None:
        """The cuffs' forces as arrows on /scene/cuffs (wrenches (3, 6), sensor frames)."""
        self._submit("write_scene", host_ns, np.array(wrenches, dtype=np.float64))

    # -- Consumer ----------------------------------------------------------------------------------
    def on_raw(self, sample: Any) -> None:
        if isinstance(sample, WrenchSample):
            self._count(f"/rft/{sample.sensor}/wrench")
            self._submit("write_wrench", sample)
        elif isinstance(sample, ImuSample):
            self._count(f"/xsens/imu/{sample.tracker}")
            self._submit("write_imu", sample)
        elif isinstance(sample, PoseSample):
            self._count("/xsens/mvn/pose")
            self._submit("write_pose", sample)

    def _count(self, topic: str) -> None:
        if self._active:
            self.handed[topic] = self.handed.get(topic, 0) + 1

    def on_interaction(self, sample: InteractionSample) -> None:
        self._submit("write_interaction", sample)

    def on_event(self, kind: str, host_ns: int, fields: dict[str, Any]) -> None:
        self.write_event(kind, host_ns, **fields)

    def on_diagnostics(self, host_ns: int, diagnostics: dict[str, Any]) -> None:
        self.write_diagnostics(host_ns, diagnostics)

    def close(self) -> None:
        if self._writer is not None:
            self.close_session()
        self._queue.put(("stop", ()))
        self._thread.join(timeout=30)
        if self.mirror is not None:
            self.mirror.close()

    def counters(self) -> dict[str, Any]:
        return {
            "path": None if self.path is None else str(self.path),
            "recording": self.recording,
            "error": self.error,
            "queued": self._queue.qsize(),
            "written": self.written,
            "handed": dict(self.handed),
            "queue_drops": self.queue_drops,
            "dropped_after_error": self.dropped_after_error,
            **({"live": {"url": self.mirror.path, "errors": self.mirror_errors}} if self.mirror is not None else {}),
        }

    # -- the writer thread -------------------------------------------------------------------------
    def _run(self) -> None:
        get = self._queue.get
        last_flush_check = time.monotonic()
        while True:
            try:
                item = get(timeout=0.2)
            except queue.Empty:
                item = None
            if item is not None:
                kind = item[0]
                if kind == "stop":
                    return
                if kind == "call":
                    self._control(item[1])
                    item[2].set()
                else:
                    self._write(kind, item[1], item[2])
            now = time.monotonic()
            if now - last_flush_check > 0.1:
                last_flush_check = now
                if self._writer is not None:
                    self._guard(self._writer.flush_if_due)
                if self.mirror is not None:
                    self._mirror_call("flush_if_due", (), {})

    def _write(self, method: str, args: tuple, kwargs: dict[str, Any]) -> None:
        if self._writer is not None:
            self._guard(getattr(self._writer, method), *args, **kwargs)
            self.written += 1
        if self.mirror is not None:
            self._mirror_call(method, args, kwargs)

    def _mirror_call(self, method: str, args: tuple, kwargs: dict[str, Any]) -> None:
        try:
            getattr(self.mirror, method)(*args, **kwargs)
        except Exception as exc:  # a live view must never stop the recording
            self.mirror_errors += 1
            if self.mirror_errors == 1:
                print(f"rhhi daq: live view: {type(exc).__name__}: {exc} (counted, recording goes on)", file=sys.stderr)

    def _guard(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        try:
            fn(*args, **kwargs)
        except RecordingError as exc:
            self._failed(str(exc))
        except OSError as exc:  # a writer that lets an OSError through: the same full-disk path
            self._failed(f"{self.path}: writing failed ({exc.strerror or exc}); recording stopped")

    def _failed(self, message: str) -> None:
        if self.error is None:
            self.error = message
            print(f"rhhi daq: recording stopped: {message}; acquisition continues", file=sys.stderr, flush=True)
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.close()
            except (RecordingError, OSError):
                pass  # what reached the disk stays there; recover can finish it

    def _control(self, item: tuple) -> None:
        if item[0] == "open":
            _, path, metadata, calibration_toml, extra, urdf, options, done = item
            if self._writer is not None:
                self._finish({})
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                writer = self.writer_factory(path, metadata, **options)
                for name, record in extra.items():
                    writer.write_metadata(name, record)
                if calibration_toml is not None:
                    writer.attach_calibration(calibration_toml)
                if urdf is not None:
                    writer.attach_urdf(urdf)
            except (RecordingError, OSError) as exc:
                done["error"] = str(exc)
                return
            self._writer = writer
            self.path = path
            self.written = 0
        elif item[0] == "close":
            self._finish(item[1])

    def _finish(self, done: dict[str, Any]) -> None:
        writer, self._writer = self._writer, None
        done["path"] = None if self.path is None else str(self.path)
        if writer is not None:
            try:
                writer.close()
                done["messages"] = dict(writer.message_counts)
            except RecordingError as exc:
                self._failed(str(exc))
        done["error"] = self.error
