"""Both built-in learners pass the learners.testing conformance suite."""

from __future__ import annotations

from learners.testing import parametrize_with_checks
from plugins.lut import Lut
from plugins.tpgmm import TpGmm


@parametrize_with_checks([lambda: TpGmm(k_range=(1, 4)), TpGmm, Lut])
def test_conformance(learner_factory, check):
    check(learner_factory)
