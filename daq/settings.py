"""The processing chain's settings: the one type `daq.processing` runs with and the lab configuration reads.

Kept apart from `daq.processing` so that reading a configuration does not
import scipy. That each cut-off lies below half of ``rate_hz`` (Nyquist) is
a check across fields, made by `daq.config` after the table is read (and by
`daq.processing.butter_sos` when a filter is built).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal, get_args

from msgspec import Meta

from daq.config_fields import number
from daq.errors import DaqError

QdotMethod = Literal["butterworth", "kalman"]
QDOT_METHODS: tuple[str, ...] = get_args(QdotMethod)
CUTOFF_WHAT = "a cut-off in Hz (below half of processing.rate_hz)"
CUTOFF_FIELDS: tuple[str, ...] = ("wrench_cutoff_hz", "q_cutoff_hz", "qdot_cutoff_hz")


@dataclass(frozen=True)
class ProcessingSettings:
    """On-line and off-line processing: grid rate, Butterworth cut-offs (Hz) and order, q̇ method, sync wait.

    The defaults are the study's: 100 Hz grid, 4th-order 10 Hz low-pass on q
    and the wrenches, 1.5 Hz on q̇. sync_max_wait_ms: how long a tick waits for
    late samples before it is processed without them.
    """

    rate_hz: Annotated[float, number("a rate in Hz", ge=1.0, le=1000.0)] = 100.0
    wrench_cutoff_hz: Annotated[float, number(CUTOFF_WHAT, gt=0.0)] = 10.0
    q_cutoff_hz: Annotated[float, number(CUTOFF_WHAT, gt=0.0)] = 10.0
    qdot_cutoff_hz: Annotated[float, number(CUTOFF_WHAT, gt=0.0)] = 1.5
    filter_order: Annotated[int, Meta(ge=1, le=10)] = 4
    qdot_method: QdotMethod = "butterworth"
    sync_max_wait_ms: Annotated[float, number("a wait in ms", gt=0.0, le=10_000.0)] = 50.0

    @property
    def order(self) -> int:
        """`filter_order`, under the name session metadata and older callers use."""
        return self.filter_order

    def __post_init__(self) -> None:
        if self.qdot_method not in QDOT_METHODS:
            raise DaqError(f"processing.qdot_method: expected 'butterworth' or 'kalman', got {self.qdot_method!r}")
