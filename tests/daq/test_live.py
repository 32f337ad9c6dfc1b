"""daq.recording.live: the session over the Foxglove WebSocket protocol, read by a WebSocket client (127.0.0.1)."""

from __future__ import annotations

import base64
import json
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from daq.errors import DaqError
from daq.recording.live import parse_address
from daq.recording.recorder import Recorder
from daq.recording.writer import schema_record
from daq.samples import ImuSample, InteractionSample, WrenchSample

pytest.importorskip("foxglove")
ws_client = pytest.importorskip("websockets.sync.client")

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
OP_MESSAGE_DATA = 0x01


def _advertised(ws, want: set[str], timeout_s: float = 10.0) -> dict[str, dict]:
    """Read the server's text messages until every topic in `want` is advertised; topic -> channel."""
    channels: dict[str, dict] = {}
    deadline = time.monotonic() + timeout_s
    while not want <= set(channels):
        left = deadline - time.monotonic()
        assert left > 0, f"advertised {sorted(channels)}, not {sorted(want - set(channels))}"
        message = ws.recv(timeout=left)
        if isinstance(message, str):
            body = json.loads(message)
            if body.get("op") == "advertise":
                channels.update({c["topic"]: c for c in body["channels"]})
    return channels


def _count_messages(ws, subscription: int, seconds: float) -> list[tuple[int, bytes]]:
    """(log time, payload) of every MessageData of `subscription` in `seconds` after the first one."""
    got: list[tuple[int, bytes]] = []
    end = None
    while end is None or time.monotonic() < end:
        try:
            message = ws.recv(timeout=10.0 if end is None else max(end - time.monotonic(), 0.001))
        except TimeoutError:
            break
        if isinstance(message, bytes) and message[0] == OP_MESSAGE_DATA:
            sub, log_time = struct.unpack_from("<IQ", message, 1)
            if sub == subscription:
                got.append((log_time, message[13:]))
                if end is None:
                    end = time.monotonic() + seconds
    return got


class _Feeder(threading.Thread):
    """What the daemon hands its recorder, at the daemon's rates (100 Hz ticks, 1 kHz wrench, 100 Hz trackers),
    scheduled on the wall clock so a loaded machine catches up instead of falling behind."""

    def __init__(self, recorder: Recorder) -> None:
        super().__init__(daemon=True)
        self.recorder = recorder
        self.stop = threading.Event()

    def run(self) -> None:
        start = time.monotonic_ns()
        tick = 0
        while not self.stop.is_set():
            due = (time.monotonic_ns() - start) // 10_000_000
            while tick <= due:
                t = start + tick * 10_000_000
                q = np.full(10, 0.01 * tick)
                self.recorder.on_interaction(InteractionSample(t, q, q, q, np.ones((3, 6))))
                for k in range(10):
                    raw = np.array([tick, k, 3, 4, 5, 6])
                    self.recorder.on_raw(WrenchSample("forearm", t + k * 1_000_000, raw / 50.0, 0, raw, None))
                self.recorder.on_raw(ImuSample("forearm", t, np.array([1.0, 0, 0, 0]), tick % 65536, tick))
                if tick % 10 == 0:
                    self.recorder.write_event("mark", t, index=tick)
                tick += 1
            time.sleep(0.002)


def test_parse_address_defaults_to_this_machine_only():
    assert parse_address("8765") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    for bad in ("eight", "host:", "70000"):
        with pytest.raises(DaqError, match="--live"):
            parse_address(bad)


def test_a_websocket_client_sees_the_recordings_channels_and_100_interaction_messages_a_second():
    from daq.recording.live import LiveServer

    server = LiveServer("127.0.0.1", 0, wrench_dividers={"forearm": (50.0, 1000.0)})
    recorder = Recorder(mirror=server)  # no session file open: the live view alone
    feeder = _Feeder(recorder)
    feeder.start()
    try:
        with ws_client.connect(f"ws://127.0.0.1:{server.port}", subprotocols=SUBPROTOCOLS, open_timeout=10) as ws:
            assert ws.subprotocol in SUBPROTOCOLS
            want = {"/interaction", "/rft/forearm/wrench", "/xsens/imu/forearm", "/events", "/log"}
            channels = _advertised(ws, want)
            for topic, schema_name in (
                ("/interaction", "rhhi.Interaction"),
                ("/rft/forearm/wrench", "rhhi.RftWrenchBlock"),
                ("/log", "foxglove.Log"),
            ):
                c = channels[topic]
                encoding, schema_encoding, data = schema_record(schema_name)
                assert (c["schemaName"], c["encoding"], c["schemaEncoding"]) == (schema_name, encoding, schema_encoding)
                schema = base64.b64decode(c["schema"]) if schema_encoding == "protobuf" else c["schema"].encode()
                assert schema == data  # the very schema the session file holds
            assert channels["/rft/forearm/wrench"].get("metadata", {}).get("force_divider", "50.0") == "50.0"
            ws.send(
                json.dumps(
                    {"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channels["/interaction"]["id"]}]}
                )
            )
            got = _count_messages(ws, 7, 1.0)
    finally:
        feeder.stop.set()
        feeder.join()
        recorder.close()
    assert len(got) >= 90, f"{len(got)} /interaction messages in one second"
    bodies = [json.loads(payload) for _, payload in got]
    assert all(len(b["q"]) == 10 and set(b["wrenches"]) == {"clavicle", "upper_arm", "forearm"} for b in bodies)
    t = [b["mono_ns"] for b in bodies]
    assert t == sorted(t) and all(
        log == b["mono_ns"] + server.wall_minus_monotonic_ns for (log, _), b in zip(got, bodies, strict=True)
    )


def test_live_needs_a_free_port(tmp_path):
    from daq.recording.live import LiveServer

    first = LiveServer("127.0.0.1", 0)
    try:
        with pytest.raises(DaqError, match="cannot serve"):
            LiveServer("127.0.0.1", first.port)
    finally:
        first.close()


def test_rhhi_daq_run_live_rejects_a_bad_address():
    result = subprocess.run(
        [sys.executable, "-m", "rhhi", "daq", "run", "--simulate", "--live", "nowhere:port"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert "--live: expected [HOST:]PORT" in result.stderr and "Traceback" not in result.stderr
