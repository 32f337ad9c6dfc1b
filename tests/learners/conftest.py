"""Fixtures that make plugin packages visible to importlib.metadata without pip.

A directory on sys.path holding `<dist>.dist-info/` (METADATA + entry_points.txt)
is an installed distribution as far as importlib.metadata is concerned, so the
registry discovers its entry points exactly as for a pip-installed package —
without building a wheel or touching the network.
"""

from __future__ import annotations

import importlib
import sys
import tomllib
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import pytest

from learners import registry

PLUGIN_EXAMPLE = Path(__file__).resolve().parents[1] / "plugin_example"


def write_dist_info(site: Path, name: str, version: str, entry_points: Mapping[str, str]) -> Path:
    """Write `<name>-<version>.dist-info` into `site` declaring `entry_points` in group rhhi.learners."""
    dist = site / f"{name.replace('-', '_')}-{version}.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    lines = ["[rhhi.learners]"] + [f"{k} = {v}" for k, v in entry_points.items()]
    (dist / "entry_points.txt").write_text("\n".join(lines) + "\n")
    return dist


@pytest.fixture
def clean_registry(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """A registry that re-reads entry points, with no allow-list from the caller's environment."""
    monkeypatch.delenv(registry.ALLOW_LIST_ENV, raising=False)
    registry.clear_cache()
    yield
    registry.clear_cache()


@pytest.fixture
def make_plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, clean_registry: None) -> Iterator[Callable[..., Path]]:
    """make_plugin(dist_name, {module: source}, {entry point: value}, version="1.0") -> site dir."""
    added_modules: list[str] = []

    def make(
        dist_name: str,
        modules: Mapping[str, str],
        entry_points: Mapping[str, str],
        version: str = "1.0",
    ) -> Path:
        site = tmp_path / f"site-{dist_name}"
        site.mkdir()
        for module, source in modules.items():
            (site / f"{module}.py").write_text(source)
            added_modules.append(module)
        write_dist_info(site, dist_name, version, entry_points)
        monkeypatch.syspath_prepend(str(site))
        registry.clear_cache()
        return site

    yield make
    for module in added_modules:
        sys.modules.pop(module, None)
    importlib.invalidate_caches()


@pytest.fixture
def ridge_plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, clean_registry: None) -> Iterator[str]:
    """tests/plugin_example made visible through its own pyproject's entry points; yields its name."""
    project = tomllib.loads((PLUGIN_EXAMPLE / "pyproject.toml").read_text())["project"]
    site = tmp_path / "site-ridge"
    write_dist_info(site, project["name"], project["version"], project["entry-points"]["rhhi.learners"])
    monkeypatch.syspath_prepend(str(PLUGIN_EXAMPLE))
    monkeypatch.syspath_prepend(str(site))
    registry.clear_cache()
    yield "ridge"
    sys.modules.pop("rhhi_ridge", None)
