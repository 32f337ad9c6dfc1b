"""A simulated daemon session as Foxglove sees it: live over WebSocket while it runs, then the file.

The foxglove.* channels are checked against the official schemas (the foxglove-schemas-protobuf
package, not the project's own copy): the schema records are exactly the official FileDescriptorSets
and every sampled message parses with the official classes, no unknown fields.
"""

from __future__ import annotations

import json
import re
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pb2, unknown_fields
from mcap.reader import make_reader

from daq.recording import read_session
from daq.recording.native import BODY_CHAIN

pytest.importorskip("foxglove")
ws_client = pytest.importorskip("websockets.sync.client")

OFFICIAL = {"foxglove.FrameTransforms": FrameTransforms, "foxglove.SceneUpdate": SceneUpdate, "foxglove.Log": Log}


def _official_files(cls) -> dict[str, descriptor_pb2.FileDescriptorProto]:
    out: dict[str, descriptor_pb2.FileDescriptorProto] = {}

    def add(fd) -> None:
        for dep in fd.dependencies:
            add(dep)
        proto = descriptor_pb2.FileDescriptorProto()
        fd.CopyToProto(proto)
        out[fd.name] = proto

    add(cls.DESCRIPTOR.file)
    return out


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> dict:
    """`rhhi daq run --simulate --live 127.0.0.1:0`: what a WebSocket client got while it ran, and the file."""
    out = tmp_path_factory.mktemp("fox")
    cmd = [sys.executable, "-m", "rhhi", "daq", "run", "--simulate", "--duration", "20", "--sensor-rate", "100"]
    cmd += ["--no-progress", "--out", str(out), "--socket", str(out / "ctl.sock"), "--live", "127.0.0.1:0"]
    cmd += ["--in-process"]  # the lab on a virtual bus in this process: what is tested here is the live view
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    live: dict = {}
    try:
        port = None
        lines = []
        deadline = time.monotonic() + 120
        while port is None and time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            lines.append(line)
            m = re.search(r"live on ws://127\.0\.0\.1:(\d+)", line)
            port = int(m.group(1)) if m else None
        assert port is not None, "".join(lines)
        # keep reading stderr (gap warnings on a loaded machine): a full pipe would stall the daemon
        drain = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
        drain.start()
        with ws_client.connect(
            f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], open_timeout=10
        ) as ws:
            live["subprotocol"] = ws.subprotocol
            channels: dict[str, dict] = {}
            while "/interaction" not in channels:
                body = ws.recv(timeout=60)
                if isinstance(body, str) and json.loads(body).get("op") == "advertise":
                    channels.update({c["topic"]: c for c in json.loads(body)["channels"]})
            ws.send(
                json.dumps(
                    {"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channels["/interaction"]["id"]}]}
                )
            )
            arrivals, bodies = [], []
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                try:
                    message = ws.recv(timeout=max(end - time.monotonic(), 0.001))
                except TimeoutError:
                    break
                if isinstance(message, bytes) and message[0] == 0x01 and struct.unpack_from("<I", message, 1)[0] == 1:
                    arrivals.append(time.monotonic())
                    bodies.append(json.loads(message[13:]))
                elif isinstance(message, str) and json.loads(message).get("op") == "advertise":
                    channels.update({c["topic"]: c for c in json.loads(message)["channels"]})
            live.update(channels=channels, arrivals=arrivals, bodies=bodies)
        stdout = proc.stdout.read()
        proc.wait(timeout=600)
        drain.join(timeout=10)
        stderr = "".join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    files = list(out.glob("*.mcap"))
    assert len(files) == 1, stdout
    return {"live": live, "path": files[0]}


def test_live_client_sees_the_channels_and_every_interaction_tick_the_file_has(run):
    # the rate itself (>= 90 decoded /interaction messages a second) is held by test_live.py with a
    # feeder at the daemon's rates; here, on a loaded machine the simulated lab may run slow, so the
    # check is that the live view lost nothing: every tick of the file in the window, in order
    live = run["live"]
    assert live["subprotocol"] in ("foxglove.sdk.v1", "foxglove.websocket.v1")
    assert {"/interaction", "/rft/forearm/wrench", "/xsens/imu/forearm", "/xsens/mvn/pose"} <= set(live["channels"])
    t_live = np.array([b["mono_ns"] for b in live["bodies"]], dtype=np.int64)
    assert t_live.size >= 30, f"{t_live.size} /interaction messages in 3 s"
    t_file = read_session(run["path"], raw=False).interaction["t_ns"]
    t_live = t_live[t_live >= t_file[0]]  # the live view starts before session.start opens the file
    assert t_live.size >= 30
    window = t_file[(t_file >= t_live[0]) & (t_file <= t_live[-1])]
    np.testing.assert_array_equal(t_live, window)
    assert all(len(b["tau"]) == 10 for b in live["bodies"])


def test_foxglove_channels_use_the_official_schemas_and_every_sample_parses(run):
    seen: dict[str, int] = {}
    with open(run["path"], "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            if not schema.name.startswith("foxglove."):
                continue
            assert schema.encoding == "protobuf" and channel.message_encoding == "protobuf"
            cls = OFFICIAL[schema.name]
            files = {fd.name: fd for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file}
            assert files == _official_files(cls), schema.name
            decoded = cls.FromString(message.data)
            assert decoded.SerializeToString() == message.data  # nothing the official schema does not know
            assert len(unknown_fields.UnknownFieldSet(decoded)) == 0
            seen[schema.name] = seen.get(schema.name, 0) + 1
    assert set(seen) == set(OFFICIAL), seen


def test_tf_is_the_body_chain_and_the_cuff_frames_hang_on_their_segments(run):
    with open(run["path"], "rb") as f:
        first = next(m for _, c, m in make_reader(f).iter_messages(topics=["/tf"]))
    parents = {t.child_frame_id: t.parent_frame_id for t in FrameTransforms.FromString(first.data).transforms}
    chain = ["world", *BODY_CHAIN]
    assert all(parents[child] == parent for parent, child in zip(chain, chain[1:], strict=False))
    assert parents["clavicle"] == "shoulder_link" and parents["forearm"] == "forearm_link"
    assert parents["upper_arm"] == "upper_arm_link"


def test_events_are_in_the_log_panel_and_the_cuff_forces_are_arrows(run):
    s = read_session(run["path"])
    with open(run["path"], "rb") as f:
        logs = [Log.FromString(m.data).message for _, _, m in make_reader(f).iter_messages(topics=["/log"])]
    assert [line.split()[0] for line in logs] == [e.kind for e in s.events]
    assert any(line.startswith("trial.start variation=") for line in logs)
    with open(run["path"], "rb") as f:
        scenes = [SceneUpdate.FromString(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/scene/cuffs"])]
    assert 5 <= len(scenes) <= s.interaction["t_ns"].size // 20 + 1  # a low rate: 5 Hz
    frames = {e.frame_id for e in scenes[-1].entities}
    assert frames == {"clavicle", "upper_arm", "forearm"} and all(len(e.arrows) == 1 for e in scenes[-1].entities)


def test_the_body_urdf_is_attached_and_names_the_tf_frames(run):
    s = read_session(run["path"])
    urdf = s.attachments["body.urdf"].decode()
    assert urdf.startswith("<?xml") and "<robot" in urdf
    for frame in (*BODY_CHAIN, "clavicle", "upper_arm", "forearm"):
        assert f'<link name="{frame}"' in urdf
