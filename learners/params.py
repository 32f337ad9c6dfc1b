"""Command-line parameter parsing shared by `rhhi train`, `rhhi evaluate` and `rhhi learners check`.

`key=value` items become typed learner parameters (a JSON literal when the value parses as one, else
the string); lists of learner names and variation labels are checked here, so every command refuses
the same bad input with the same one-line error. Also the natural sort key the reports order labels by.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from typing import Any

from learners.errors import DatasetError, LearnerError, PluginError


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


class Bound:
    """What one learner parameter may be: a number in [low, high] (int only, or any real), a choice, or a list.

    A learner class lists its parameters' bounds in ``param_bounds`` ({name: Bound}); the registry checks
    every given value against them before constructing the learner, from the command line and from a
    model file alike, so that a crafted file cannot ask for a filter of order 10**6 (or any cost without
    bound) and hang whoever loads it.
    """

    def __init__(
        self,
        low: float | None = None,
        high: float | None = None,
        *,
        integer: bool = False,
        optional: bool = False,
        choices: Sequence[str] | None = None,
        length: int | None = None,
        low_open: bool = False,
    ) -> None:
        self.low, self.high, self.integer, self.optional = low, high, integer, optional
        self.choices = None if choices is None else tuple(choices)
        self.length, self.low_open = length, low_open

    def describe(self) -> str:
        if self.choices is not None:
            text = "one of " + ", ".join(repr(c) for c in self.choices)
        else:
            kind = "an integer" if self.integer else "a number"
            lo = "" if self.low is None else f"{self.low:g} {'<' if self.low_open else '<='} "
            hi = "" if self.high is None else f" <= {self.high:g}"
            text = f"{kind} {lo}x{hi}" if lo or hi else kind
            if self.length is not None:
                text = f"a list of {self.length} items, each {text}"
        return text + (" or null" if self.optional else "")

    def _number_ok(self, value: Any) -> bool:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if self.integer and not isinstance(value, int):
            return False
        if isinstance(value, float) and value != value:  # NaN
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or value <= self.high

    def accepts(self, value: Any) -> bool:
        if value is None:
            return self.optional
        if self.choices is not None:
            return isinstance(value, str) and value in self.choices
        if self.length is not None:
            return (
                isinstance(value, list | tuple) and len(value) == self.length and all(self._number_ok(v) for v in value)
            )
        return self._number_ok(value)


def check_param_bounds(
    params: Mapping[str, Any], bounds: Mapping[str, Bound], where: str, error: type[LearnerError] = PluginError
) -> None:
    """Every bounded parameter in `params` within its Bound; `error` naming the first one that is not."""
    for key, value in params.items():
        bound = bounds.get(key)
        if bound is not None and not bound.accepts(value):
            shown = repr(value)
            shown = shown if len(shown) <= 60 else shown[:57] + "..."
            raise error(f"{where}: {key}: expected {bound.describe()}, got {shown}")
