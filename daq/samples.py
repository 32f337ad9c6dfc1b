"""The sample value types every layer shares (as `can.Message` is for python-can)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np

N_JOINTS = 10
SensorFrame = Literal["clavicle", "upper_arm", "forearm"]  # a sensor frame's name, as a type
SENSOR_NAMES: tuple[SensorFrame, ...] = get_args(SensorFrame)


@dataclass(frozen=True, slots=True)
class WrenchSample:
    """One RFT80 F/T sample (a TX1/TX2 frame pair).

    wrench: (6,) float64 [Fx, Fy, Fz, Tx, Ty, Tz] in N and N·m, in the sensor frame.
    raw: (6,) int16 counts as sent. overload: OVL bits (bit5 Fx ... bit0 Tz).
    host_ns: host monotonic time of reception of the TX2 frame.
    bus_time_s: the CAN interface's timestamp of the TX2 frame (seconds), if any.
    """

    sensor: str
    host_ns: int
    wrench: np.ndarray
    overload: int = 0
    raw: np.ndarray | None = None
    bus_time_s: float | None = None


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One Xsens tracker orientation sample (Xbus MTData2).

    quaternion: (4,) float64 [w, x, y, z], world←sensor (ENU unless configured otherwise).
    packet_counter: uint16 PacketCounter (wraps), sample_time_fine: 10 kHz ticks (uint32).
    """

    tracker: str
    host_ns: int
    quaternion: np.ndarray
    packet_counter: int | None = None
    sample_time_fine: int | None = None


@dataclass(frozen=True, slots=True)
class PoseSample:
    """One complete MVN sample (all datagrams of one sample counter and message type).

    segments: {segment ID (1-based): (position (3,) m, quaternion (4,) w-x-y-z)}.
    joints: {(parent point ID, child point ID): angles (3,) degrees}.
    """

    host_ns: int
    sample_counter: int
    time_code_ms: int
    segments: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    joints: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class InteractionSample:
    """One 100 Hz tick of the interaction profile.

    t_ns: the grid time (host monotonic ns). q, qdot, tau: (10,) rad, rad/s, N·m.
    wrenches: (3, 6) compensated wrenches (bias and cuff gravity removed), sensor frames.
    missing: names of the streams that had no data past this tick when it was emitted.
    """

    t_ns: int
    q: np.ndarray
    qdot: np.ndarray
    tau: np.ndarray
    wrenches: np.ndarray
    missing: tuple[str, ...] = ()
