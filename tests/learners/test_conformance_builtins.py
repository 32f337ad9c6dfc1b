"""The built-in learners (plugins/tpgmm, plugins/lut), created through the registry, pass the conformance suite."""

from __future__ import annotations

import functools

import pytest

from learners import registry
from learners.testing import parametrize_with_checks

# Small BIC ranges keep the suite quick; the numerics have their own tests.
BUILTIN_FACTORIES = [
    functools.partial(registry.create_learner, "tpgmm", k_range=[1, 3], max_iter=100),
    functools.partial(registry.create_learner, "tpgmm", n_components=2, init="time"),
    functools.partial(registry.create_learner, "lut"),
]


@pytest.fixture(autouse=True)
def _fresh_registry(clean_registry) -> None:
    """Built-ins only matter here; the caller's RHHI_LOAD_PLUGINS is cleared by clean_registry."""


def test_builtins_are_registered() -> None:
    infos = registry.learner_infos()
    assert {"tpgmm", "lut"} <= set(infos), registry.failed_plugins()
    for name, module in (("tpgmm", "plugins.tpgmm"), ("lut", "plugins.lut")):
        assert infos[name].plugin.name == module
        assert infos[name].plugin.builtin and infos[name].plugin.package == "rhhi"
        assert infos[name].summary


@parametrize_with_checks(BUILTIN_FACTORIES)
def test_builtin_conformance(learner_factory, check) -> None:
    check(learner_factory)
