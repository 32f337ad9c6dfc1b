"""Command-line parameter parsing shared by `rhhi train`, `rhhi evaluate` and `rhhi learners check`.

`key=value` items become typed learner parameters (a JSON literal when the value parses as one, else
the string); lists of learner names and variation labels are checked here, so every command refuses
the same bad input with the same one-line error. Also the natural sort key the reports order labels by.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from typing import Any

from learners.errors import DatasetError, PluginError


def natural_key(text: Any) -> tuple:
    """Sort key treating digit runs as numbers ("2" < "10")."""
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", str(text)))


def parse_param(text: str) -> tuple[str, Any]:
    """`key=value` -> (key, value); value is a JSON literal when it parses as one, else the string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key.isidentifier():
        raise PluginError(f"--param {text!r}: expected key=value with a parameter name as key")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw  # bare words such as kmeans++ stay strings
    return key, value


def parse_params(items: Sequence[str] | None) -> dict[str, Any]:
    params: dict[str, Any] = {}
    for item in items or ():
        key, value = parse_param(item)
        if key in params:
            raise PluginError(f"--param {key}: given twice")
        params[key] = value
    return params


def parse_variations(text: str) -> list[str]:
    variations = [v.strip() for v in text.split(",") if v.strip()]
    if not variations:
        raise DatasetError(f"--variations {text!r}: expected a comma-separated list of variation labels")
    return variations


def parse_learner_names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names or len(set(names)) != len(names):
        raise PluginError(f"--learners {text!r}: expected a comma-separated list of distinct learner names")
    return names


def parse_learner_params(items: Sequence[str] | None, learners: Sequence[str]) -> dict[str, dict[str, Any]]:
    """`learner.key=value` items -> {learner: {key: value}}; PluginError for another learner or a bad item."""
    out: dict[str, dict[str, Any]] = {name: {} for name in learners}
    for item in items or ():
        name, dot, rest = item.partition(".")
        if not dot or not name:
            raise PluginError(f"--param {item!r}: expected learner.key=value (e.g. tpgmm.n_components=3)")
        if name not in out:
            raise PluginError(f"--param {item!r}: learner {name!r} is not evaluated (--learners {','.join(learners)})")
        key, value = parse_param(rest)
        if key in out[name]:
            raise PluginError(f"--param {name}.{key}: given twice")
        out[name][key] = value
    return out
