"""A simulated lab for the calibration tests, built from hw_sim's device simulators and wrench model.

Three SimulatedRft80 on a python-can virtual bus (the default lab IDs), one SimulatedXbusTracker per
cuff on a pty, and a wearer whose cuff orientations the test sets: each cuff reads its own weight
(hw_sim.wrenches.cuff_gravity with known masses and centres of mass) plus a constant offset or a
drifting variation bias plus the wrench model's default sensor noise.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import threading
from collections.abc import Callable

import can
import numpy as np

from daq.config import LabConfig, load_config
from daq.rotations import matrix_to_quat
from hw_sim.clock import SimClock
from hw_sim.rft80 import LAB_IDS, SimulatedRft80Bus
from hw_sim.wrenches import DEFAULT_CUFFS, VariationBias, WrenchModel, draw_bias
from hw_sim.wrenches import GRAVITY as _G
from hw_sim.xbus_tracker import SimulatedXbusTracker

_channels = itertools.count()
GRAVITY = np.asarray(_G)
SENSORS = ("clavicle", "upper_arm", "forearm")


class Wearer:
    """The cuffs' orientations (world←sensor) over simulated time: a held pose, optionally a movement."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._rotations = [np.eye(3) for _ in SENSORS]
        self.movement: Callable[[float], np.ndarray] | None = None  # t -> (3, 3) extra rotation, world side

    def hold(self, rotations: list[np.ndarray]) -> None:
        with self._lock:
            self._rotations = [np.asarray(r, dtype=float) for r in rotations]

    def rotation(self, i: int, t: float) -> np.ndarray:
        with self._lock:
            r = self._rotations[i]
        if self.movement is not None:
            r = self.movement(t) @ r
        return r


class SimLab:
    """Start with `with SimLab(...) as lab:`; `lab.config` reaches the simulators."""

    def __init__(
        self,
        seed: int = 0,
        speed: float = 1.0,
        model: WrenchModel | None = None,
        bias: VariationBias | None = None,
        offsets: np.ndarray | None = None,
        sensors_present: tuple[str, ...] = SENSORS,
    ) -> None:
        self.model = model = model if model is not None else WrenchModel()
        self.clock = SimClock(speed=speed)
        self.wearer = Wearer()
        rng = np.random.default_rng(seed)
        # The sensors' zero offsets (what a gravity identification sees as f0, t0) and, for bias
        # captures, a variation bias that drifts as the wrench model's.
        self.offsets = offsets if offsets is not None else draw_bias(model, rng, 0.0).offset
        self.bias = bias
        self._noise = [np.random.default_rng([seed, i]) for i in range(len(SENSORS))]
        self.channel = f"calib-{os.getpid()}-{next(_channels)}"
        self.dev_bus = can.Bus(interface="virtual", channel=self.channel)
        present = [i for i, s in enumerate(SENSORS) if s in sensors_present]
        self.rft = SimulatedRft80Bus.lab(
            self.dev_bus,
            [self._wrench_source(i) for i in present],
            clock=self.clock,
            ids=[LAB_IDS[i] for i in present],
        )
        self.trackers = [
            SimulatedXbusTracker(orientation_source=self._orientation_source(i), clock=self.clock)
            for i in range(len(SENSORS))
        ]
        base = load_config(None)
        trackers = tuple(dataclasses.replace(t, port=self.trackers[i].port) for i, t in enumerate(base.xsens.trackers))
        self.config: LabConfig = dataclasses.replace(
            base,
            can=dataclasses.replace(base.can, channel=self.channel),
            xsens=dataclasses.replace(base.xsens, trackers=trackers),
        )

    def true_bias(self, t: float) -> np.ndarray:
        """(3, 6) what a perfect capture at sim time t returns: the offsets plus the variation bias."""
        b = self.offsets.copy()
        if self.bias is not None:
            b = b + self.bias.at(np.array([t]))[0]
        return b

    def _wrench_source(self, i: int) -> Callable[[float], np.ndarray]:
        noise_sd = self.model.noise_sd
        rng = self._noise[i]

        cuff = self.model.cuffs[i]
        com = np.asarray(cuff.com_m)

        def source(t: float) -> np.ndarray:
            # hw_sim.wrenches.cuff_gravity for one cuff, inlined: it runs for every simulated sample
            force = cuff.mass_kg * (self.wearer.rotation(i, t).T @ GRAVITY)
            weight = np.concatenate([force, np.cross(com, force)])
            return weight + self.true_bias(t)[i] + rng.normal(size=6) * noise_sd

        return source

    def _orientation_source(self, i: int) -> Callable[[float], np.ndarray]:
        return lambda t: matrix_to_quat(self.wearer.rotation(i, t))

    def start(self) -> SimLab:
        self.rft.start()
        for t in self.trackers:
            t.start()
        return self

    def stop(self) -> None:
        self.rft.stop()
        for t in self.trackers:
            t.close()
        self.dev_bus.shutdown()

    def __enter__(self) -> SimLab:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


TRUE_CUFFS = DEFAULT_CUFFS


class PoseProvider:
    """A `rhhi.simulators` provider (duck-typed like hw_sim.lab.SimulatedLab) with a static-pose mode:
    `hold_pose({sensor: R world←sensor})` makes every cuff rest in that orientation. The pty test of the
    guided gravity flow registers it under an entry point of its own."""

    def __init__(self, config: LabConfig, *, speed: float = 1.0, seed: int = 0, **_ignored: object) -> None:
        self.lab = SimLab(seed=seed, speed=speed)
        self.clock = self.lab.clock
        self._given = config

    def start(self) -> LabConfig:
        self.lab.start()
        reached = self.lab.config
        return dataclasses.replace(self._given, can=reached.can, xsens=reached.xsens, sensors=reached.sensors)

    def stop(self) -> None:
        self.lab.stop()

    def hold_pose(self, rotations: dict[str, np.ndarray]) -> None:
        self.lab.wearer.hold([rotations[name] for name in SENSORS])

    def cuff_gravity(self) -> dict[str, tuple[float, np.ndarray]]:
        return {name: (c.mass_kg, np.array(c.com_m)) for name, c in zip(SENSORS, self.lab.model.cuffs, strict=True)}
