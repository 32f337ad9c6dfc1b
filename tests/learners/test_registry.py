"""The learner registry: built-ins, entry points, allow-list, failing plugins, duplicates, create_learner."""

from __future__ import annotations

import warnings

import pytest

from learners import registry
from learners.errors import PluginError

# A plugin module as a third party would write it, parametrised by learner name.
PLUGIN_SOURCE = '''
from learners.base import Learner
from learners.hookspecs import hookimpl


class {cls}(Learner):
    """{summary}"""

    name = "{name}"
    version = "1"

    def __init__(self, depth: int = 2, *, label: str = "x") -> None:
        super().__init__(depth=depth, label=label)

    def fit(self, demos):
        return self

    def reproduce(self, frames):
        raise NotImplementedError

    def get_state(self):
        return {{}}

    def set_state(self, arrays):
        pass


@hookimpl
def rhhi_learners():
    return [{cls}]
'''


def plugin_source(cls: str, name: str, summary: str = "A test learner.") -> str:
    return PLUGIN_SOURCE.format(cls=cls, name=name, summary=summary)


def failed_names() -> list[str]:
    return [f.name for f in registry.failed_plugins()]


def test_entry_point_plugin_is_discovered_with_its_package(make_plugin) -> None:
    make_plugin(
        "acme-learners",
        {"acme_plugin": plugin_source("Acme", "acme", "Acme's learner.\n\nMore.")},
        {"acme": "acme_plugin"},
        version="2.3.1",
    )
    infos = registry.learner_infos()
    assert registry.available_learners()["acme"].__name__ == "Acme"
    assert infos["acme"].plugin.package == "acme-learners"
    assert infos["acme"].plugin.version == "2.3.1"
    assert infos["acme"].plugin.builtin is False
    assert infos["acme"].summary == "Acme's learner."
    assert registry.get_plugin_manager() is registry.get_plugin_manager()  # cached
    assert registry.get_plugin_manager().has_plugin("acme")


def test_entry_point_can_name_an_object_in_a_module(make_plugin) -> None:
    source = plugin_source("Obj", "obj") + "\nclass Holder:\n    rhhi_learners = staticmethod(rhhi_learners)\n"
    make_plugin("obj-dist", {"obj_plugin": source}, {"obj": "obj_plugin:Holder"})
    assert "obj" in registry.available_learners()


def test_builtins_are_registered_as_plugins(clean_registry) -> None:
    infos = registry.plugin_infos()
    assert registry.failed_plugins() == []
    for module in registry.BUILTIN_PLUGINS:
        assert infos[module].builtin and infos[module].package == "rhhi"


def test_allow_list_filters_entry_points(make_plugin, monkeypatch) -> None:
    make_plugin("one", {"one_plugin": plugin_source("One", "one")}, {"one": "one_plugin"})
    make_plugin("two", {"two_plugin": plugin_source("Two", "two")}, {"two": "two_plugin"})
    assert {"one", "two"} <= set(registry.available_learners())

    monkeypatch.setenv(registry.ALLOW_LIST_ENV, " two ,")
    registry.clear_cache()
    names = set(registry.available_learners())
    assert "two" in names and "one" not in names

    monkeypatch.setenv(registry.ALLOW_LIST_ENV, "")
    registry.clear_cache()
    names = set(registry.available_learners())
    assert not names & {"one", "two"}
    # The allow-list never removes the built-ins.
    assert {"tpgmm", "lut"} <= names


def test_allow_list_warns_about_names_not_installed(make_plugin, monkeypatch) -> None:
    make_plugin("one", {"one_plugin": plugin_source("One", "one")}, {"one": "one_plugin"})
    monkeypatch.setenv(registry.ALLOW_LIST_ENV, "one,nonesuch")
    registry.clear_cache()
    with pytest.warns(RuntimeWarning, match="nonesuch"):
        registry.get_plugin_manager()
    assert "one" in registry.available_learners()


@pytest.mark.parametrize(
    ("source", "reason"),
    [
        ("raise ImportError('needs libfoo')\n", "needs libfoo"),
        ("def broken(:\n", "SyntaxError"),
        # a hookimpl for a hook that does not exist: caught by check_pending
        ("from learners.hookspecs import hookimpl\n@hookimpl\ndef rhhi_learnerz():\n    return []\n", "rhhi_learnerz"),
        # a hookimpl with an argument the spec does not have: caught by register
        ("from learners.hookspecs import hookimpl\n@hookimpl\ndef rhhi_learners(config):\n    return []\n", "config"),
        (
            "from learners.hookspecs import hookimpl\n"
            "@hookimpl\ndef rhhi_learners():\n    raise RuntimeError('boom')\n",
            "boom",
        ),
        (
            "from learners.hookspecs import hookimpl\n@hookimpl\ndef rhhi_learners():\n    return [int]\n",
            "not a Learner subclass",
        ),
    ],
    ids=["import-error", "syntax-error", "unknown-hook", "bad-signature", "hook-raises", "not-a-learner"],
)
def test_failing_plugin_is_reported_by_name_and_skipped(make_plugin, source, reason) -> None:
    make_plugin("good", {"good_plugin": plugin_source("Good", "good")}, {"good": "good_plugin"})
    make_plugin("broken-dist", {"broken_plugin": source}, {"broken": "broken_plugin"})
    with pytest.warns(RuntimeWarning, match="'broken'"):
        learners = registry.available_learners()
    assert "good" in learners
    failed = {f.name: f for f in registry.failed_plugins()}
    assert reason in failed["broken"].reason
    assert "broken-dist" in failed["broken"].source
    assert "\n" not in failed["broken"].reason
    assert "broken" not in registry.plugin_infos()


def test_missing_entry_point_target_is_reported(make_plugin) -> None:
    make_plugin("ghost", {}, {"ghost": "no_such_module_anywhere"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        registry.available_learners()
    assert "ghost" in failed_names()


def test_duplicate_learner_names_name_both_providers(make_plugin) -> None:
    make_plugin("first-dist", {"first_plugin": plugin_source("First", "same")}, {"first": "first_plugin"})
    make_plugin("second-dist", {"second_plugin": plugin_source("Second", "same")}, {"second": "second_plugin"})
    with pytest.raises(PluginError) as info:
        registry.available_learners()
    message = str(info.value)
    assert "'same'" in message
    assert "first_plugin.First" in message and "first-dist" in message
    assert "second_plugin.Second" in message and "second-dist" in message


def test_create_learner(make_plugin) -> None:
    make_plugin("acme", {"acme_plugin": plugin_source("Acme", "acme")}, {"acme": "acme_plugin"})
    learner = registry.create_learner("acme", depth=5)
    assert learner.get_params() == {"depth": 5, "label": "x"}
    assert not learner.is_fitted
    assert registry.learner_parameters("acme") == ["depth", "label"]


def test_create_learner_unknown_name_lists_available(make_plugin) -> None:
    make_plugin("acme", {"acme_plugin": plugin_source("Acme", "acme")}, {"acme": "acme_plugin"})
    with pytest.raises(PluginError, match=r"unknown learner 'nope' \(available: .*acme"):
        registry.create_learner("nope")


def test_create_learner_unknown_param_lists_accepted(make_plugin) -> None:
    make_plugin("acme", {"acme_plugin": plugin_source("Acme", "acme")}, {"acme": "acme_plugin"})
    with pytest.raises(PluginError, match=r"unknown parameter\(s\) colour, size \(accepted: depth, label\)"):
        registry.create_learner("acme", size=3, colour="red")


def test_same_module_under_two_entry_point_names_is_reported(make_plugin) -> None:
    make_plugin(
        "twice",
        {"twice_plugin": plugin_source("Twice", "twice")},
        {"twice_a": "twice_plugin", "twice_b": "twice_plugin"},
    )
    with pytest.warns(RuntimeWarning, match="twice_b"):
        learners = registry.available_learners()
    assert "twice" in learners
    assert "twice_b" in failed_names()


def test_hook_results_from_every_plugin(ridge_plugin: str) -> None:
    results = registry.get_plugin_manager().hook.rhhi_learners()
    names = {cls.name for classes in results for cls in classes}
    assert {"ridge", "tpgmm", "lut"} <= names


def test_concurrent_first_use_loads_once(make_plugin) -> None:
    import sys
    import threading

    source = (
        plugin_source("Counted", "counted").replace("@hookimpl\ndef rhhi_learners():", "def _classes():")
        + "\nCALLS = []\n\n\n@hookimpl\ndef rhhi_learners():\n    CALLS.append(1)\n    return _classes()\n"
    )
    make_plugin("counted", {"counted_plugin": source}, {"counted": "counted_plugin"})
    results: list[dict] = []
    threads = [threading.Thread(target=lambda: results.append(registry.available_learners())) for _ in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(results) == 8 and all(r == results[0] for r in results)
    assert "counted" in results[0]
    assert sys.modules["counted_plugin"].CALLS == [1]  # one load, one hook call
