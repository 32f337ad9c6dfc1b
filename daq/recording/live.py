"""The session, live: the daemon's stream served over the Foxglove WebSocket protocol (`rhhi daq run --live`).

`LiveServer` is a SessionWriter whose output is a foxglove-sdk WebSocket
server instead of a file: every write the recorder makes (device blocks,
/interaction, predictions, /events and /log, /diagnostics, /tf, the cuff
arrows) is encoded by the same code, so the Foxglove app sees the same
channels and schemas as the MCAP, whether or not a session file is open.
The recorder's thread calls it (`Recorder(mirror=...)`), never a tick.

foxglove-sdk is the `live` extra (`pip install 'rhhi[live]'`); the daemon
needs it only with --live.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

from daq.errors import DaqError, RecordingError
from daq.recording.writer import SessionWriter, schema_record

DEFAULT_HOST = "127.0.0.1"


def parse_address(text: str) -> tuple[str, int]:
    """`[HOST:]PORT` -> (host, port); HOST defaults to 127.0.0.1 (this machine only). Raises DaqError."""
    host, sep, port_text = str(text).rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        raise DaqError(f"--live: expected [HOST:]PORT (e.g. 8765 or 0.0.0.0:8765), got {text!r}") from None
    if not 0 <= port <= 65535:
        raise DaqError(f"--live: expected a port 0-65535 (0: any free port), got {port}")
    return host, port


class LiveServer(SessionWriter):
    """A Foxglove WebSocket server publishing what a SessionWriter would write (thread-safe; close() stops it).

    host, port: where to listen (port 0: a free port, see `.port`). Other keywords as SessionWriter's
    (wrench_dividers, tf_max_rate_hz, ...); the wall-clock offset is measured now.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = 8765, **options: Any) -> None:
        try:
            import foxglove
        except ImportError:
            raise DaqError("--live needs the foxglove-sdk package: pip install 'rhhi[live]' (or ./run setup)") from None
        self._foxglove = foxglove
        self._context = foxglove.Context()
        self._live: dict[str, Any] = {}
        try:
            self._server = foxglove.start_server(name="rhhi", host=host, port=port, context=self._context)
        except Exception as exc:  # the SDK raises its own error types (address in use, bad host)
            raise DaqError(f"--live {host}:{port}: cannot serve there ({exc})") from None
        self.host = host
        super().__init__(f"live://{host}:{self._server.port}", {}, **options)

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return int(self._server.port)

    # -- the output: foxglove channels instead of a file

    def _open_output(self, chunk_size_bytes: int) -> None:
        pass

    def _add(
        self, topic: str, schema_name: str, mono_ns: int, payload: bytes, channel_meta: Mapping[str, str] | None = None
    ) -> None:
        log_ns = int(mono_ns) + self.wall_minus_monotonic_ns
        with self._lock:
            self._check_open()
            channel = self._live.get(topic)
            if channel is None:
                encoding, schema_encoding, data = schema_record(schema_name, self.encoding)
                schema = self._foxglove.Schema(name=schema_name, encoding=schema_encoding, data=data)
                channel = self._foxglove.Channel(
                    topic,
                    message_encoding=encoding,
                    schema=schema,
                    metadata=dict(channel_meta or {}),
                    context=self._context,
                )
                self._live[topic] = channel
                self.message_counts[topic] = 0
            channel.log(payload, log_time=max(log_ns, 0))
            self.message_counts[topic] += 1

    def _add_many(
        self,
        topic: str,
        schema_name: str,
        mono_ns: Sequence[int],
        payloads: Sequence[bytes],
        channel_meta: Mapping[str, str] | None = None,
    ) -> None:
        for mono, payload in zip(mono_ns, payloads, strict=True):
            self._add(topic, schema_name, mono, payload, channel_meta)

    def write_metadata(self, name: str, data: Mapping[str, str]) -> None:
        pass  # a live view has no metadata records; the session file keeps them

    def _attach(self, name: str, media_type: str, data: bytes, wall_ns: int | None = None) -> None:
        pass

    def flush(self) -> None:
        with self._lock:
            self._check_open()
            self._emit_blocks()

    def flush_if_due(self, now_monotonic_ns: int | None = None) -> bool:
        with self._lock:
            if self._closed:
                return False
            self._emit_blocks()  # blocks of the device streams: at most one block (10 ms) behind
        return True

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            try:
                self._emit_blocks()
            except RecordingError:
                pass
            self._closed = True
            for channel in self._live.values():
                channel.close()
        self._server.stop()
        time.sleep(0)  # let the server's threads see the stop


def serve(daemon: Any, host: str, port: int) -> LiveServer:
    """Serve a daq.daemon.Daemon's stream: its recorder mirrors every write to a new LiveServer (returned)."""
    from daq import clock

    server = LiveServer(
        host,
        port,
        wall_minus_monotonic_ns=time.time_ns() - clock.monotonic_ns(),
        wrench_dividers={s.name: (s.force_divider, s.torque_divider) for s in daemon.config.sensors},
    )
    daemon.recorder.mirror = server
    return server
