"""daq.consumers: a consumer that raises does not stop the others; a persistent failure disables it."""

from __future__ import annotations

import numpy as np

from daq.consumers import Consumer, ConsumerSet
from daq.samples import InteractionSample


class Collect(Consumer):
    name = "collect"

    def __init__(self):
        self.ticks = []

    def on_interaction(self, sample):
        self.ticks.append(sample.t_ns)


class Broken(Consumer):
    name = "broken"

    def __init__(self, fail_every=1):
        self.calls = 0
        self.fail_every = fail_every

    def on_interaction(self, sample):
        self.calls += 1
        if self.calls % self.fail_every == 0:
            raise ValueError("boom")


def tick(t):
    z = np.zeros(10)
    return InteractionSample(t_ns=t, q=z, qdot=z, tau=z, wrenches=np.zeros((3, 6)))


def test_a_raising_consumer_does_not_stop_the_others():
    good, bad = Collect(), Broken(fail_every=2)
    fan = ConsumerSet([bad, good], max_failures=5)
    for t in range(10):
        fan.interaction(tick(t))
    assert good.ticks == list(range(10))
    assert fan.failures == {"broken": 5}
    assert "broken" not in fan.disabled  # failures were not consecutive
    assert "ValueError: boom" in fan.counters()["last_error"]["broken"]


def test_consecutive_failures_disable_the_consumer():
    good, bad = Collect(), Broken(fail_every=1)
    fan = ConsumerSet([bad, good], max_failures=3)
    for t in range(10):
        fan.interaction(tick(t))
    assert bad.calls == 3
    assert "broken" in fan.disabled
    assert good.ticks == list(range(10))
