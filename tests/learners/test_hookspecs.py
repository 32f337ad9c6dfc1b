"""Every hookspec is documented (a docstring and a section in docs/writing-a-plugin.md) and called by a test."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest

from learners import hookspecs

ROOT = Path(__file__).resolve().parents[2]
GUIDE = ROOT / "docs" / "writing-a-plugin.md"


def hookspec_names() -> list[str]:
    marker = f"{hookspecs.PROJECT_NAME}_spec"  # set by pluggy.HookspecMarker on each hookspec
    return sorted(name for name, obj in vars(hookspecs).items() if callable(obj) and hasattr(obj, marker))


def test_there_is_a_hook_returning_learner_classes() -> None:
    assert "rhhi_learners" in hookspec_names()


@pytest.mark.parametrize("name", hookspec_names())
def test_hookspec_has_a_docstring(name: str) -> None:
    doc = inspect.getdoc(getattr(hookspecs, name))
    assert doc and len(doc.split()) >= 5, f"hookspec {name} needs a docstring saying what it returns"


@pytest.mark.parametrize("name", hookspec_names())
def test_hookspec_is_in_the_plugin_guide(name: str) -> None:
    assert re.search(rf"^#+ .*`{name}`", GUIDE.read_text(), re.MULTILINE), (
        f"{GUIDE.relative_to(ROOT)} has no heading for the hook `{name}`"
    )


@pytest.mark.parametrize("name", hookspec_names())
def test_hookspec_is_called_by_a_test(name: str) -> None:
    this = Path(__file__).resolve()
    callers = [
        path
        for path in (ROOT / "tests").rglob("test_*.py")
        if path.resolve() != this and f"hook.{name}(" in path.read_text()
    ]
    assert callers, f"no test calls pm.hook.{name}(...)"
