"""Xsens MVN network-streaming codec (pure): the MXTP datagram header and the pose/joint-angle payloads.

No I/O here: the UDP receiver (daq.devices.mvn) feeds `parse_datagram` the datagrams it receives.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from daq.errors import MvnFormatError

DEFAULT_PORT = 9763
HEADER = struct.Struct(">6sIBBIBBBBHH")
HEADER_SIZE = HEADER.size  # 24
SEGMENT_ITEM = struct.Struct(">i7f")  # ID, position (3) m, quaternion w x y z
JOINT_ITEM = struct.Struct(">II3f")  # parent point, child point, angles (3) deg
TYPE_POSE_QUATERNION = "02"
TYPE_JOINT_ANGLES = "20"


@dataclass(slots=True)  # not frozen: frozen __init__ costs µs per message
class MvnDatagram:
    """One parsed datagram.

    Type 02: segment_ids (N,), positions (N, 3) m, quaternions (N, 4) w-x-y-z; `segments` gives them as
    {ID: (position (3,), quaternion (4,))}. Type 20: joint_points (N, 2) parent/child point IDs,
    angles_deg (N, 3); `joints` gives {(parent, child): angles (3,) deg}. Other types keep `payload`.
    """

    message_type: str
    sample_counter: int
    datagram_index: int
    is_last: bool
    item_count: int
    time_code_ms: int
    character_id: int
    n_segments: int
    n_props: int
    n_fingers: int
    payload_size: int
    segment_ids: tuple[int, ...] = ()
    positions: np.ndarray | None = None
    quaternions: np.ndarray | None = None
    joint_points: tuple[tuple[int, int], ...] = ()
    angles_deg: np.ndarray | None = None
    payload: bytes = b""

    @property
    def segments(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        if self.positions is None:
            return {}
        assert self.quaternions is not None  # parse_datagram sets positions and quaternions together
        return dict(zip(self.segment_ids, zip(list(self.positions), list(self.quaternions), strict=True), strict=True))

    @property
    def joints(self) -> dict[tuple[int, int], np.ndarray]:
        if self.angles_deg is None:
            return {}
        return dict(zip(self.joint_points, list(self.angles_deg), strict=True))


def parse_datagram(data: bytes) -> MvnDatagram:
    """Bytes of one UDP datagram -> MvnDatagram. Raises MvnFormatError for anything malformed."""
    n = len(data)
    if n < HEADER_SIZE:
        raise MvnFormatError(f"MVN datagram: {n} bytes, expected at least the {HEADER_SIZE}-byte header")
    magic, counter, dgram, items, tc, char, nseg, nprop, nfing, _res, size = HEADER.unpack_from(data)
    if magic[:4] != b"MXTP":
        raise MvnFormatError(f"MVN datagram: starts with {magic[:4]!r}, expected b'MXTP'")
    try:
        mtype = magic[4:].decode("ascii")
    except UnicodeDecodeError:
        raise MvnFormatError(f"MVN datagram: message type {magic[4:]!r} is not ASCII") from None
    if HEADER_SIZE + size > n:
        raise MvnFormatError(
            f"MVN datagram type {mtype} sample {counter}: payload size {size} but only {n - HEADER_SIZE} bytes follow"
        )
    payload = bytes(data[HEADER_SIZE : HEADER_SIZE + size])
    ids: tuple[int, ...] = ()
    pos = quat = angles = None
    points: tuple[tuple[int, int], ...] = ()
    if mtype == TYPE_POSE_QUATERNION:
        if size % SEGMENT_ITEM.size:
            raise MvnFormatError(f"MVN datagram type 02: payload {size} bytes is not a multiple of 32 (segment items)")
        values = np.frombuffer(payload, dtype=">f4").reshape(-1, 8).astype(np.float64)
        ids = tuple(np.frombuffer(payload, dtype=">i4")[::8].tolist())
        pos, quat = values[:, 1:4], values[:, 4:8]
    elif mtype == TYPE_JOINT_ANGLES:
        if size % JOINT_ITEM.size:
            raise MvnFormatError(f"MVN datagram type 20: payload {size} bytes is not a multiple of 20 (joint items)")
        words = np.frombuffer(payload, dtype=">u4").reshape(-1, 5)
        pts = words[:, :2].tolist()
        points = tuple((a, b) for a, b in pts)
        angles = words[:, 2:].copy().view(">f4").astype(np.float64)
    return MvnDatagram(
        mtype,
        counter,
        dgram & 0x7F,
        bool(dgram & 0x80),
        items,
        tc,
        char,
        nseg,
        nprop,
        nfing,
        size,
        ids,
        pos,
        quat,
        points,
        angles,
        payload if mtype not in (TYPE_POSE_QUATERNION, TYPE_JOINT_ANGLES) else b"",
    )


def build_header(
    message_type: str,
    sample_counter: int,
    datagram_index: int,
    is_last: bool,
    item_count: int,
    time_code_ms: int,
    character_id: int,
    payload_size: int,
    n_segments: int = 23,
    n_props: int = 0,
    n_fingers: int = 0,
) -> bytes:
    """The 24-byte header (for tests and tools; the simulator has its own encoder)."""
    return HEADER.pack(
        b"MXTP" + message_type.encode("ascii"),
        sample_counter,
        (datagram_index & 0x7F) | (0x80 if is_last else 0),
        item_count,
        time_code_ms,
        character_id,
        n_segments,
        n_props,
        n_fingers,
        0,
        payload_size,
    )
