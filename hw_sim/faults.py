"""Fault-injection knobs of the device simulators, deterministic under a seed."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hw_sim.errors import SimError

Interval = tuple[float, float]
"""(start_s, duration_s) in simulated seconds."""


def _check_probability(owner: str, name: str, value: float) -> None:
    if not (0.0 <= float(value) <= 1.0):
        raise SimError(f"{owner}: {name}: expected a probability in [0, 1], got {value!r}")


def _check_intervals(owner: str, name: str, intervals: Sequence[Interval]) -> tuple[Interval, ...]:
    checked = []
    for item in intervals:
        try:
            start, duration = (float(v) for v in item)
        except (TypeError, ValueError):
            raise SimError(f"{owner}: {name}: expected (start_s, duration_s) pairs, got {item!r}") from None
        if not (np.isfinite(start) and np.isfinite(duration) and duration >= 0.0):
            raise SimError(f"{owner}: {name}: expected a finite start and a duration >= 0, got {item!r}")
        checked.append((start, duration))
    return tuple(checked)


def interval_index(t: float, intervals: Sequence[Interval]) -> int | None:
    """Index of the interval that contains simulated time `t` (s), or None."""
    for i, (start, duration) in enumerate(intervals):
        if start <= t < start + duration:
            return i
    return None


@dataclass(frozen=True)
class Rft80FrameFaults:
    """What happens to one F/T frame pair (decided once per sample)."""

    drop_tx1: bool = False
    drop_tx2: bool = False
    swap: bool = False
    orphan_tx2: bool = False
    wrong_dlc_frame: int | None = None  # 1 = TX1, 2 = TX2
    wrong_dlc: int = 8


@dataclass(frozen=True)
class Rft80Faults:
    """Faults of one simulated RFT80.

    Per-sample probabilities apply to F/T data frames (0x0A and the 0x0B stream):
    drop_probability: each of TX1 and TX2 is lost independently.
    swap_probability: TX2 is sent before TX1.
    wrong_dlc_probability: TX1 or TX2 (even odds) is sent with 0-7 data bytes.
    orphan_tx2_probability: TX1 is lost but its TX2 is sent (a TX2 without its TX1).
    silences: the sensor sends nothing and answers nothing during each (start_s, duration_s);
      with reboot_after_silence it then comes back power-cycled (streaming stopped,
      bias cleared, pending IDs applied), as after a real power loss.
    overloads: during each interval the axes in overload_axes (OVL bit order, bit5 Fx ... bit0 Tz)
      read 150 % of the rated load, so their OVL bits and overload counts rise.
    eeprom_failure: every set command (0x04, 0x08, 0x0F) fails with error code 3.
    The decisions of sample k are a pure function of (seed, k).
    """

    seed: int = 0
    drop_probability: float = 0.0
    swap_probability: float = 0.0
    wrong_dlc_probability: float = 0.0
    orphan_tx2_probability: float = 0.0
    silences: tuple[Interval, ...] = ()
    reboot_after_silence: bool = False
    overloads: tuple[Interval, ...] = ()
    overload_axes: int = 0x3F
    eeprom_failure: bool = False

    def __post_init__(self) -> None:
        for name in (
            "drop_probability",
            "swap_probability",
            "wrong_dlc_probability",
            "orphan_tx2_probability",
        ):
            _check_probability("Rft80Faults", name, getattr(self, name))
        object.__setattr__(self, "silences", _check_intervals("Rft80Faults", "silences", self.silences))
        object.__setattr__(self, "overloads", _check_intervals("Rft80Faults", "overloads", self.overloads))
        if not 0 <= int(self.overload_axes) <= 0x3F:
            raise SimError(f"Rft80Faults: overload_axes: expected a 6-bit mask, got {self.overload_axes!r}")

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)

    def decide(self, rng: np.random.Generator) -> Rft80FrameFaults:
        """Faults of the next sample; always draws the same count of numbers so the
        pattern over sample indices depends on the seed alone."""
        u = rng.random(7)
        wrong = u[4] < self.wrong_dlc_probability
        return Rft80FrameFaults(
            drop_tx1=bool(u[0] < self.drop_probability),
            drop_tx2=bool(u[1] < self.drop_probability),
            swap=bool(u[2] < self.swap_probability),
            orphan_tx2=bool(u[3] < self.orphan_tx2_probability),
            wrong_dlc_frame=(1 if u[5] < 0.5 else 2) if wrong else None,
            wrong_dlc=int(u[6] * 8) if wrong else 8,
        )


@dataclass(frozen=True)
class XbusMessageFaults:
    """What happens to one outgoing Xbus message."""

    garbage: bytes = b""
    bad_checksum: bool = False
    drop: bool = False


@dataclass(frozen=True)
class XbusFaults:
    """Faults of one simulated Xsens tracker on its serial line.

    garbage_probability: random bytes (1..garbage_max_bytes, often including 0xFA preambles)
      are written before a message.
    bad_checksum_probability: a message goes out with a wrong checksum byte.
    drop_probability: an MTData2 message is lost (its PacketCounter still advances, so the
      receiver sees a gap).
    vanishes: during each (start_s, duration_s) the serial port disappears (the pty is closed,
      readers get an I/O error, the path is gone), then comes back at the same path as a
      freshly powered device (it sends WakeUp again).
    The decisions of message k are a pure function of (seed, k).
    """

    seed: int = 0
    garbage_probability: float = 0.0
    garbage_max_bytes: int = 16
    bad_checksum_probability: float = 0.0
    drop_probability: float = 0.0
    vanishes: tuple[Interval, ...] = ()

    def __post_init__(self) -> None:
        for name in ("garbage_probability", "bad_checksum_probability", "drop_probability"):
            _check_probability("XbusFaults", name, getattr(self, name))
        if not 1 <= int(self.garbage_max_bytes) <= 255:
            raise SimError(f"XbusFaults: garbage_max_bytes: expected 1..255, got {self.garbage_max_bytes!r}")
        object.__setattr__(self, "vanishes", _check_intervals("XbusFaults", "vanishes", self.vanishes))

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)

    def decide(self, rng: np.random.Generator, droppable: bool) -> XbusMessageFaults:
        u = rng.random(4)
        n = 1 + int(rng.integers(0, int(self.garbage_max_bytes)))
        garbage_bytes = rng.integers(0, 256, size=int(self.garbage_max_bytes), dtype=np.uint8)
        # A burst that starts with a preamble tests the parser's resynchronisation.
        if u[3] < 0.5:
            garbage_bytes[0] = 0xFA
        garbage = bytes(garbage_bytes[:n]) if u[0] < self.garbage_probability else b""
        return XbusMessageFaults(
            garbage=garbage,
            bad_checksum=bool(u[1] < self.bad_checksum_probability),
            drop=bool(droppable and u[2] < self.drop_probability),
        )


@dataclass(frozen=True)
class MvnDatagramFaults:
    """What happens to one outgoing MVN datagram."""

    drop: bool = False
    truncate_to: int | None = None
    late: bool = False


@dataclass(frozen=True)
class MvnFaults:
    """Faults of the simulated MVN network stream.

    drop_probability: a datagram is lost.
    truncate_probability: a datagram is cut to a random length shorter than itself.
    late_probability: a datagram is held back and sent after the next one (reordering).
    split_into: every sample of each message type is spread over this many datagrams
      (datagram counter 0, 1, ... with bit 7 on the last), as MVN does for large samples.
    The decisions of datagram k are a pure function of (seed, k).
    """

    seed: int = 0
    drop_probability: float = 0.0
    truncate_probability: float = 0.0
    late_probability: float = 0.0
    split_into: int = 1

    def __post_init__(self) -> None:
        for name in ("drop_probability", "truncate_probability", "late_probability"):
            _check_probability("MvnFaults", name, getattr(self, name))
        if not 1 <= int(self.split_into) <= 23:
            raise SimError(f"MvnFaults: split_into: expected 1..23, got {self.split_into!r}")

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)

    def decide(self, rng: np.random.Generator, size: int) -> MvnDatagramFaults:
        u = rng.random(4)
        truncate_to = None
        if u[1] < self.truncate_probability and size > 0:
            truncate_to = int(u[3] * size)
        return MvnDatagramFaults(
            drop=bool(u[0] < self.drop_probability),
            truncate_to=truncate_to,
            late=bool(u[2] < self.late_probability),
        )
