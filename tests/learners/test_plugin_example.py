"""The third-party example plugin (tests/plugin_example) is found through its entry point and conforms."""

from __future__ import annotations

import pytest

from learners import registry
from learners.testing import CHECKS, check_learner


def test_found_through_its_entry_point(ridge_plugin: str) -> None:
    info = registry.learner_infos()[ridge_plugin]
    assert info.cls.__module__ == "rhhi_ridge"
    assert info.plugin.name == "ridge"
    assert (info.plugin.package, info.plugin.version) == ("rhhi-ridge-example", "0.1.0")
    assert info.summary.startswith("Ridge regression")
    learner = registry.create_learner(ridge_plugin, alpha=0.5)
    assert learner.get_params() == {"alpha": 0.5}


@pytest.mark.parametrize("check", CHECKS, ids=[c.__name__ for c in CHECKS])
def test_conformance(ridge_plugin: str, check) -> None:
    check(lambda: registry.create_learner(ridge_plugin, alpha=1e-2))


def test_check_learner_runs_every_check(ridge_plugin: str) -> None:
    cls = registry.available_learners()[ridge_plugin]
    check_learner(cls)  # a class is a factory too
    check_learner(cls(alpha=0.1))  # and an unfitted instance is cloned
