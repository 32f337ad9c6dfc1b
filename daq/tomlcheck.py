"""Reading TOML into its declared dataclasses (`daq.config_fields`), every failure one line.

The line is ``FILE: key: expected …, got …``.

The lab configuration (`daq.config`) and the calibration file
(`daq.calibration_file`) each pass an ``error(source, key, expected, got)``
factory, so the same reading raises `daq.errors.ConfigError` in one place and
`daq.errors.CalibrationFileError` in the other::

    data, checker = read_toml("lab.toml", ConfigError)
    cfg = decode(data, LabConfig, checker)

`decode` refuses undeclared keys, lets msgspec check every value, and turns
msgspec's `ValidationError` into the one-line error: the dotted key from the
error's path, the bad value found at that path in the document, and the
expected text from the declaration there (its ``description`` and bounds).
Checks across fields stay with their tables' readers, which raise through the
same `Checker`.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path, PurePath
from typing import Any, NoReturn, TypeVar

import msgspec

from daq.config_fields import LARGEST_FLOAT, Spec, is_table, spec, table_fields
from daq.tomlwriter import join_key

ErrorFactory = Callable[[str, str, str, object], Exception]
T = TypeVar("T")

_MAX_SHOWN = 60  # characters of a bad value quoted back; a message stays one readable line
DATETIME_WHAT = "a date-time with a UTC offset, e.g. 2026-12-13T19:40:00Z"


class _Missing:
    def __repr__(self) -> str:
        return "<missing>"


MISSING: Any = _Missing()
"""Sentinel: no value to quote (a required key that is absent)."""


class Shown:
    """A bad value as quoted in an error message: its repr, shortened to one short line."""

    def __init__(self, value: object) -> None:
        self.value = value
        text = repr(value)
        if len(text) > _MAX_SHOWN:
            text = text[: _MAX_SHOWN - 3] + "..."
        self._text = text

    def __repr__(self) -> str:
        return self._text

    def __str__(self) -> str:
        return self._text


@dataclass(frozen=True)
class Checker:
    """Where the data came from and how to complain about it."""

    source: str
    error: ErrorFactory

    def fail(self, key: str, expected: str, got: object = MISSING) -> NoReturn:
        """Raise the error; `got` is passed as is when its repr is short, else as a `Shown`."""
        shown: object
        if got is MISSING:
            shown = None
        else:
            shown = Shown(got)
            if shown.value is not None and repr(shown) == repr(got):
                shown = got
        raise self.error(self.source, key or "<document>", expected, shown)


class Refused(ValueError):
    """Raised by a declared dataclass's ``__post_init__``: its field `name` does not hold `expected`."""

    def __init__(self, name: str, expected: str) -> None:
        super().__init__(f"{name}: expected {expected}")
        self.name = name
        self.expected = expected


def read_toml(path: str | Path, error: ErrorFactory) -> tuple[dict[str, Any], Checker]:
    """Read and parse a TOML file; every failure (missing, unreadable, not UTF-8, bad TOML) is `error`."""
    checker = Checker(str(path), error)
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        checker.fail("<file>", "an existing file")
    except OSError as exc:
        checker.fail("<file>", "a readable file", exc.strerror or type(exc).__name__)
    return parse_toml(raw, checker), checker


def parse_toml(raw: bytes, checker: Checker) -> dict[str, Any]:
    """Parse TOML bytes; malformed bytes are `checker`'s error on the pseudo-key ``<file>``."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        checker.fail("<file>", "UTF-8 text", f"byte 0x{raw[exc.start]:02X} at offset {exc.start}")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message ends with "(at line L, column C)"; keep it on one line.
        checker.fail("<file>", "valid TOML", " ".join(str(exc).split()))
    except RecursionError:  # tomllib recurses per nested array or inline table
        checker.fail("<file>", f"TOML nested at most {MAX_NESTING} levels deep", "deeper")
    if _nesting(data) > MAX_NESTING:  # what the checks after parsing (recursive too) would choke on
        checker.fail("<file>", f"TOML nested at most {MAX_NESTING} levels deep", "deeper")
    return data


MAX_NESTING = 32  # tables and arrays inside each other; the deepest legitimate file needs 5


def _nesting(data: object) -> int:
    """How deeply tables and arrays nest in `data` (without recursion)."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        item, depth = stack.pop()
        children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else None
        if children is None:
            continue
        deepest = max(deepest, depth)
        if depth > MAX_NESTING:
            break
        stack.extend((child, depth + 1) for child in children)
    return deepest


# ---------------------------------------------------------------- decoding


def decode(data: object, cls: type[T], checker: Checker) -> T:
    """The parsed TOML document `data` as the declared dataclass `cls`; anything wrong is `checker`'s error."""
    prepared = _prepare(data, cls, "", checker)
    try:
        return msgspec.convert(prepared, cls, dec_hook=_from_file)
    except msgspec.ValidationError as exc:
        _fail_from(exc, prepared, cls, checker)


def _from_file(tp: type, obj: Any) -> Any:
    """msgspec's hook for the types TOML has no value of: a `Path` is a non-empty string without NUL."""
    if isinstance(tp, type) and issubclass(tp, PurePath):
        if isinstance(obj, str) and obj and "\0" not in obj:
            return tp(obj)
        raise ValueError("a path")
    raise NotImplementedError(tp)


def _prepare(value: Any, tp: Any, key: str, checker: Checker, default: Any = None) -> Any:
    """`value` as msgspec is to read it: undeclared keys refused, the file's conventions undone."""
    s = spec(tp)
    if "none" in s.extra and isinstance(value, str) and value == s.extra["none"]:
        return None
    if "keys" in s.extra and isinstance(value, Mapping):
        names = s.extra["keys"]
        _refuse_unknown(value, names, key, checker)
        defaults = default if isinstance(default, tuple | list) else (MISSING,) * len(names)
        items = [value.get(n, d) for n, d in zip(names, defaults, strict=True)]
        item_types = s.item_types(len(names))
        return [_prepare(v, t, join_key(key, n), checker) for v, t, n in zip(items, item_types, names, strict=True)]
    if is_table(s.tp) and isinstance(value, Mapping):
        fields = {f.name: f for f in table_fields(s.tp)}
        _refuse_unknown(value, fields, key, checker)
        return {
            name: _prepare(v, fields[name].tp, join_key(key, name), checker, fields[name].default())
            for name, v in value.items()
        }
    if s.origin in (tuple, list) and isinstance(value, list):
        item_types = s.item_types(len(value))
        return [_prepare(v, t, f"{key}[{i}]", checker) for i, (v, t) in enumerate(zip(value, item_types, strict=True))]
    if s.origin in (dict, Mapping) and isinstance(value, Mapping):
        return {k: _prepare(v, s.value_type, join_key(key, k), checker) for k, v in value.items()}
    if _is_integer(s) and isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    if s.tp is datetime and isinstance(value, str):
        try:
            return datetime.fromisoformat(value)  # ISO 8601 as Python reads it, not only RFC 3339
        except ValueError:
            return value
    return value


def _refuse_unknown(table: Mapping[Any, Any], known: Any, key: str, checker: Checker) -> None:
    for name in table:
        if name not in known:
            expected = ("one of the keys " + ", ".join(sorted(known))) if known else "no keys here"
            checker.fail(join_key(key, name), expected, name)


def _is_integer(s: Spec) -> bool:
    if s.literals is not None:
        return all(isinstance(v, int) and not isinstance(v, bool) for v in s.literals)
    return s.tp is int


# ---------------------------------------------------------------- msgspec's error → one line

_LOCATED = re.compile(r"(?P<message>.*?)(?: - at `(?P<in_key>key` in `)?\$(?P<path>[^`]*)`)?", re.S)
_STEP = re.compile(r"\.(?P<name>[A-Za-z_][A-Za-z0-9_]*)|\[(?P<index>\d+)\]|\[\.\.\.\]")
_REQUIRED = re.compile(r"Object missing required field `(?P<name>.*)`", re.S)


@dataclass(frozen=True)
class _At:
    """A point of the document msgspec's path leads to: its dotted key, value there and declared type."""

    key: str
    value: Any
    tp: Any

    def step(self, match: re.Match[str]) -> _At:
        s = spec(self.tp)
        if match["name"] is not None:
            name = match["name"]
            fields = {f.name: f for f in table_fields(s.tp)} if is_table(s.tp) else {}
            value = self.value.get(name, MISSING) if isinstance(self.value, Mapping) else MISSING
            return _At(join_key(self.key, name), value, fields[name].tp if name in fields else Any)
        if match["index"] is not None:
            i = int(match["index"])
            value = self.value[i] if isinstance(self.value, list) and i < len(self.value) else MISSING
            names = s.extra.get("keys")
            key = join_key(self.key, names[i]) if names and i < len(names) else f"{self.key}[{i}]"
            return _At(key, value, s.item_types(i + 1)[i])
        # "[...]": msgspec does not say which entry of a mapping; it stopped at the first that fails.
        for name, value in self.value.items() if isinstance(self.value, Mapping) else ():
            if not _converts(name, s.key_type) or not _converts(value, s.value_type):
                return _At(join_key(self.key, name), value, s.value_type)
        raise LookupError(self.key)

    def bad_key(self) -> tuple[str, Any]:
        """The first key of this mapping that its declared key type refuses, and that type."""
        s = spec(self.tp)
        for name in self.value if isinstance(self.value, Mapping) else ():
            if not _converts(name, s.key_type):
                return name, s.key_type
        raise LookupError(self.key)


def _first_missing(at: _At, name: str) -> str:
    """Of the required keys absent at `at`, the first in the order the file lists them (msgspec named `name`)."""
    tp = spec(at.tp).tp
    if is_table(tp) and isinstance(at.value, Mapping):
        for f in table_fields(tp):
            if f.default() is dataclasses.MISSING and f.name not in at.value:
                return f.name
    return name


def _converts(value: Any, tp: Any) -> bool:
    try:
        msgspec.convert(value, tp, dec_hook=_from_file)
    except msgspec.ValidationError:
        return False
    return True


def _fail_from(exc: msgspec.ValidationError, document: Any, cls: type, checker: Checker) -> NoReturn:
    located = _LOCATED.fullmatch(str(exc))
    assert located is not None  # the pattern matches any text
    message = located["message"]
    at = _At("", document, cls)
    try:
        for match in _STEP.finditer(located["path"] or ""):
            at = at.step(match)
        if isinstance(exc.__cause__, Refused):
            name = exc.__cause__.name
            value = at.value.get(name, MISSING) if isinstance(at.value, Mapping) else MISSING
            checker.fail(join_key(at.key, name), exc.__cause__.expected, value)
        if located["in_key"]:
            name, key_type = at.bad_key()
            checker.fail(join_key(at.key, name), expected_text(key_type, name)[0], name)
    except LookupError:
        checker.fail(at.key, message)  # not a path this module knows how to follow: msgspec's own words
    required = _REQUIRED.fullmatch(message)
    if required:
        checker.fail(join_key(at.key, _first_missing(at, required["name"])), "this key (it is required)")
    expected, got = expected_text(at.tp, at.value, at.key)
    checker.fail(at.key, expected, got)


# ---------------------------------------------------------------- what a declaration expects, in words


def expected_text(tp: Any, got: Any = MISSING, key: str = "") -> tuple[str, Any]:
    """What `tp` declares, as an error message says it, and the value to quote back (`got`, or its count)."""
    s = spec(tp)
    expected, got = _expected_bare(s, got, key)
    if "none" in s.extra:
        expected = f'"{s.extra["none"]}" or {expected}'
    return expected, got


def _expected_bare(s: Spec, got: Any, key: str) -> tuple[str, Any]:
    b = s.bounds
    if "keys" in s.extra or is_table(s.tp) or s.origin in (dict, Mapping):
        return "a table", got
    if s.literals is not None:
        if all(isinstance(v, str) for v in s.literals):
            return "one of " + ", ".join(repr(v) for v in s.literals), got
        return f"{s.what or 'an integer'}, one of " + ", ".join(str(v) for v in s.literals), got
    if s.tp is bool:
        return "true or false", got
    if s.tp is int:
        return int_expected(s.what or "an integer", b.get("ge"), b.get("le")), got
    if s.tp is float:
        finite = s.what is None and isinstance(got, int | float) and not isinstance(got, bool)
        return number_expected("a finite number" if finite else (s.what or "a number"), **b), got
    if s.tp is str:
        return s.what or "a non-empty string", got
    if s.tp is datetime:
        return DATETIME_WHAT, got
    if isinstance(s.tp, type) and issubclass(s.tp, PurePath):
        nul = isinstance(got, str) and "\0" in got
        return (s.what or "a path") + (" without NUL characters" if nul else ""), got
    if s.origin in (tuple, list):
        return _array_expected(s, got, key)
    return s.what or "a value", got


def _array_expected(s: Spec, got: Any, key: str) -> tuple[str, Any]:
    item = spec(s.item_types(1)[0])
    if is_table(item.tp):
        n = s.bounds.get("min_length")
        if n is not None and n == s.bounds.get("max_length") and isinstance(got, list):
            return f"exactly {n} [[{key}]] tables", len(got)
        return "an array of tables", got
    if s.origin is tuple and s.args and s.args[-1] is not Ellipsis:
        n = len(s.args)
        if spec(s.args[0]).origin is tuple:
            return f"an array of {n} rows of {len(spec(s.args[0]).args)} numbers", got
        return f"an array of {n} numbers", got
    return s.what or "an array", got


def int_expected(what: str, lo: int | None = None, hi: int | None = None) -> str:
    """``what lo-hi`` / ``what >= lo`` / ``what <= hi``."""
    if lo is not None and hi is not None:
        return f"{what} {lo}-{hi}"
    if lo is not None:
        return f"{what} >= {lo}"
    if hi is not None:
        return f"{what} <= {hi}"
    return what


def number_expected(what: str, **bounds: Any) -> str:
    """``what > 0 and < 50``: the bounds of `number` in words (those at the largest float go unsaid)."""
    parts = [what]
    for name, sign in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        bound = bounds.get(name)
        if bound is not None and abs(bound) != LARGEST_FLOAT:
            parts.append(f"{sign} {bound:g}")
    return " ".join(parts[:2]) + "".join(f" and {p}" for p in parts[2:])
