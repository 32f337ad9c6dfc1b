"""`rhhi demo`'s settings and results, shared by its stages (rhhi.demo, rhhi.demo_replay)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rhhi.simulated_daemon import SIM_SPEED, SIM_SPEED_OWN_PROCESS

PLOT_DOFS = (5, 6, 8)  # shoulder flexion, shoulder abduction, elbow flexion
OVERRUN_TOLERANCE = 3


@dataclass(frozen=True)
class DemoSettings:
    """How big the demo is. quick: CI's shortened mode (fixed K, coarser subsampling, fewer samplings)."""

    quick: bool
    speed: float
    subsample: int
    k_range: tuple[int, int]
    n_samplings: int
    replay_speed: float
    own_process: bool = False  # the simulated lab in its own process (rhhi.simulated_daemon)

    @classmethod
    def make(cls, quick: bool, speed: float | None = None, own_process: bool = False) -> DemoSettings:
        default = SIM_SPEED_OWN_PROCESS if own_process else SIM_SPEED
        if quick:
            return cls(
                quick=True,
                speed=speed or default,
                subsample=8,
                k_range=(3, 3),
                n_samplings=2,
                replay_speed=default,
                own_process=own_process,
            )
        return cls(
            quick=False,
            speed=speed or default,
            subsample=4,
            k_range=(2, 8),
            n_samplings=4,
            replay_speed=default,
            own_process=own_process,
        )


@dataclass
class DemoResult:
    """Where everything went and the figures the demo reports."""

    out: Path
    session: Path | None = None
    session_source: str = ""
    models: dict[str, Path] = field(default_factory=dict)
    table: list[dict[str, Any]] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    replay: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)


def say(text: str) -> None:
    print(text, flush=True)
