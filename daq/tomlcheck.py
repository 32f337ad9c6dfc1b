"""Typed reading of TOML tables into values with one-line, dotted-key errors, and a small TOML writer.

Used by the lab configuration (`daq.config`) and the calibration file
(`daq.calibration_file`), each with its own exception class: the caller passes an
``error(source, key, expected, got)`` factory, so the same checks raise
`daq.errors.ConfigError` in one place and `daq.errors.CalibrationFileError`
in the other.

Reading::

    root = Table.root(data, Checker("lab.toml", ConfigError))
    can = root.table("can")
    bitrate = can.integer("bitrate", 1_000_000, min=1)
    can.finish()          # any key not taken is a typo: error naming it

Writing: `dumps(mapping)` emits plain tables, arrays of tables, strings,
booleans, integers (`HexInt` as ``0xF0``), floats (shortest round-trip repr),
offset datetimes and (nested) arrays of those. It raises `TypeError` for
anything else, which is a programming error, not bad input.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NoReturn

ErrorFactory = Callable[[str, str, str, object], Exception]

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+\Z")
_MAX_SHOWN = 60  # characters of a bad value quoted back; a message stays one readable line


class _Missing:
    def __repr__(self) -> str:
        return "<missing>"


MISSING: Any = _Missing()
"""Sentinel default: the key is required."""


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


def _type_name(value: object) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a float"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    return type(value).__name__


def key_part(name: str) -> str:
    """A key as written in a dotted path: bare if it can be, else quoted."""
    name = str(name)
    if _BARE_KEY.match(name):
        return name
    return _basic_string(name)


def join_key(path: str, name: str) -> str:
    part = key_part(name)
    return f"{path}.{part}" if path else part


@dataclass(frozen=True)
class Checker:
    """Where the data came from and how to complain about it."""

    source: str
    error: ErrorFactory

    def fail(self, key: str, expected: str, got: object = MISSING) -> NoReturn:
        """Raise the error; `got` is passed as is when its repr is short, else as a `Shown`."""
        if got is MISSING:
            shown = None
        else:
            shown = Shown(got)
            if shown.value is not None and repr(shown) == repr(got):
                shown = got
        raise self.error(self.source, key or "<document>", expected, shown)


def read_toml(path: str | Path, error: ErrorFactory) -> tuple[dict[str, Any], Checker]:
    """Read and parse a TOML file; every failure (missing, unreadable, not UTF-8, bad TOML) is `error`."""
    source = str(path)
    checker = Checker(source, error)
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
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message ends with "(at line L, column C)"; keep it on one line.
        checker.fail("<file>", "valid TOML", " ".join(str(exc).split()))


# ---------------------------------------------------------------- value checks


def check_bool(chk: Checker, key: str, value: object) -> bool:
    if not isinstance(value, bool):
        chk.fail(key, "true or false", value)
    return value


def check_int(
    chk: Checker,
    key: str,
    value: object,
    *,
    min: int | None = None,  # noqa: A002 - reads as the schema does
    max: int | None = None,  # noqa: A002
    choices: Sequence[int] | None = None,
    what: str = "an integer",
) -> int:
    """An integer (a float with an integral value is accepted: ``50.0`` means 50)."""
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        value = int(value)
    expected = _int_expected(what, min, max, choices)
    if isinstance(value, bool) or not isinstance(value, int):
        chk.fail(key, expected, value)
    if choices is not None and value not in choices:
        chk.fail(key, expected, value)
    if (min is not None and value < min) or (max is not None and value > max):
        chk.fail(key, expected, value)
    return value


def _int_expected(what: str, lo: int | None, hi: int | None, choices: Sequence[int] | None) -> str:
    if choices is not None:
        return f"{what}, one of {', '.join(str(c) for c in choices)}"
    if lo is not None and hi is not None:
        return f"{what} {lo}-{hi}"
    if lo is not None:
        return f"{what} >= {lo}"
    if hi is not None:
        return f"{what} <= {hi}"
    return what


def check_float(
    chk: Checker,
    key: str,
    value: object,
    *,
    min: float | None = None,  # noqa: A002
    max: float | None = None,  # noqa: A002
    min_exclusive: bool = False,
    max_exclusive: bool = False,
    what: str = "a number",
) -> float:
    """A finite number (TOML integer or float) inside the given bounds."""
    parts = [what]
    if min is not None:
        parts.append(f"{'>' if min_exclusive else '>='} {min:g}")
    if max is not None:
        parts.append(f"{'<' if max_exclusive else '<='} {max:g}")
    expected = " ".join(parts[:2]) + ("".join(f" and {p}" for p in parts[2:]))
    if isinstance(value, bool) or not isinstance(value, int | float):
        chk.fail(key, expected, value)
    try:
        number = float(value)
    except OverflowError:
        chk.fail(key, expected, value)
    if not math.isfinite(number):
        chk.fail(key, expected, value)
    if min is not None and (number < min or (min_exclusive and number == min)):
        chk.fail(key, expected, value)
    if max is not None and (number > max or (max_exclusive and number == max)):
        chk.fail(key, expected, value)
    return number


def check_str(
    chk: Checker,
    key: str,
    value: object,
    *,
    choices: Sequence[str] | None = None,
    pattern: str | None = None,
    what: str = "a non-empty string",
    max_len: int | None = None,
) -> str:
    if choices is not None:
        expected = "one of " + ", ".join(repr(c) for c in choices)
    else:
        expected = what
    if not isinstance(value, str) or value == "":
        chk.fail(key, expected, value)
    if choices is not None and value not in choices:
        chk.fail(key, expected, value)
    if pattern is not None and not re.fullmatch(pattern, value):
        chk.fail(key, expected, value)
    if max_len is not None and len(value.encode("utf-8")) > max_len:
        chk.fail(key, f"{expected} of at most {max_len} bytes", value)
    return value


def check_vector(
    chk: Checker, key: str, value: object, n: int, *, what: str = "numbers"
) -> tuple[float, ...]:
    """An array of exactly `n` finite numbers."""
    expected = f"an array of {n} {what}"
    if not isinstance(value, list) or len(value) != n:
        chk.fail(key, expected, value)
    out = []
    for i, item in enumerate(value):
        if isinstance(item, bool) or not isinstance(item, int | float):
            chk.fail(f"{key}[{i}]", "a number", item)
        try:
            number = float(item)
        except OverflowError:
            chk.fail(f"{key}[{i}]", "a finite number", item)
        if not math.isfinite(number):
            chk.fail(f"{key}[{i}]", "a finite number", item)
        out.append(number)
    return tuple(out)


def check_matrix(
    chk: Checker, key: str, value: object, rows: int, cols: int
) -> tuple[tuple[float, ...], ...]:
    """An array of `rows` arrays of `cols` finite numbers."""
    if not isinstance(value, list) or len(value) != rows:
        chk.fail(key, f"an array of {rows} rows of {cols} numbers", value)
    return tuple(check_vector(chk, f"{key}[{i}]", row, cols) for i, row in enumerate(value))


def check_datetime_utc(chk: Checker, key: str, value: object) -> datetime:
    """An offset date-time (TOML native, or an ISO 8601 string with offset); returned in UTC."""
    expected = "a date-time with a UTC offset, e.g. 2026-12-13T19:40:00Z"
    if isinstance(value, str):
        try:
            value = datetime.fromisoformat(value)
        except ValueError:
            chk.fail(key, expected, value)
    if not isinstance(value, datetime) or value.tzinfo is None or value.utcoffset() is None:
        chk.fail(key, expected, value)
    try:
        return value.astimezone(UTC)
    except (OverflowError, ValueError):
        chk.fail(key, expected + " inside years 1-9999", value)


# ---------------------------------------------------------------- tables


class Table:
    """A TOML table being read key by key; `finish()` rejects the keys nobody took (typos)."""

    def __init__(self, data: object, path: str, checker: Checker) -> None:
        if not isinstance(data, Mapping):
            checker.fail(path, "a table", data)
        self.data: dict[str, Any] = dict(data)
        self.path = path
        self.checker = checker
        self._taken: set[str] = set()

    @classmethod
    def root(cls, data: object, checker: Checker) -> Table:
        return cls(data, "", checker)

    def key(self, name: str) -> str:
        """The dotted path of `name` in this table, as error messages write it."""
        return join_key(self.path, name)

    def fail(self, name: str, expected: str, got: object = MISSING) -> NoReturn:
        self.checker.fail(self.key(name), expected, got)

    def has(self, name: str) -> bool:
        return name in self.data

    def take(self, name: str, default: object = MISSING) -> Any:
        """The raw value of `name` (marking it read); `default` if absent, error if required."""
        self._taken.add(name)
        if name in self.data:
            return self.data[name]
        if default is MISSING:
            self.fail(name, "this key (it is required)")
        return default

    def _typed(self, name: str, default: object, check: Callable[[object], Any]) -> Any:
        self._taken.add(name)
        if name not in self.data:
            if default is MISSING:
                self.fail(name, "this key (it is required)")
            return default
        return check(self.data[name])

    def boolean(self, name: str, default: object = MISSING) -> bool:
        return self._typed(name, default, lambda v: check_bool(self.checker, self.key(name), v))

    def integer(self, name: str, default: object = MISSING, **kw: Any) -> int:
        return self._typed(name, default, lambda v: check_int(self.checker, self.key(name), v, **kw))

    def number(self, name: str, default: object = MISSING, **kw: Any) -> float:
        return self._typed(
            name, default, lambda v: check_float(self.checker, self.key(name), v, **kw)
        )

    def string(self, name: str, default: object = MISSING, **kw: Any) -> str:
        return self._typed(name, default, lambda v: check_str(self.checker, self.key(name), v, **kw))

    def vector(self, name: str, n: int, default: object = MISSING, **kw: Any) -> tuple[float, ...]:
        return self._typed(
            name, default, lambda v: check_vector(self.checker, self.key(name), v, n, **kw)
        )

    def matrix(
        self, name: str, rows: int, cols: int, default: object = MISSING
    ) -> tuple[tuple[float, ...], ...]:
        return self._typed(
            name, default, lambda v: check_matrix(self.checker, self.key(name), v, rows, cols)
        )

    def datetime_utc(self, name: str, default: object = MISSING) -> datetime:
        return self._typed(
            name, default, lambda v: check_datetime_utc(self.checker, self.key(name), v)
        )

    def table(self, name: str, *, required: bool = False) -> Table:
        """The sub-table `name` (an empty one when absent and not required)."""
        value = self.take(name, MISSING if required else {})
        return Table(value, self.key(name), self.checker)

    def tables(self, name: str, *, required: bool = False) -> list[Table] | None:
        """The array of tables `name` (``[[name]]``); None when absent and not required."""
        value = self.take(name, MISSING if required else None)
        if value is None:
            return None
        key = self.key(name)
        if not isinstance(value, list):
            self.checker.fail(key, "an array of tables", value)
        return [Table(item, f"{key}[{i}]", self.checker) for i, item in enumerate(value)]

    def subtables(self) -> list[tuple[str, Table]]:
        """Every remaining key as (name, sub-table), for tables keyed by free names."""
        out = []
        for name in self.data:
            if name not in self._taken:
                out.append((name, self.table(name)))
        return out

    def finish(self) -> None:
        """Reject any key that was not read: a typo must not pass silently."""
        unknown = [k for k in self.data if k not in self._taken]
        if unknown:
            known = sorted(self._taken)
            expected = ("one of the keys " + ", ".join(known)) if known else "no keys here"
            self.checker.fail(self.key(unknown[0]), expected, unknown[0])


# ---------------------------------------------------------------- writing


class HexInt(int):
    """An integer that `dumps` writes in hexadecimal (CAN identifiers)."""


def _basic_string(text: str) -> str:
    out = ['"']
    for ch in text:
        code = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ch == "\r":
            out.append("\\r")
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def format_value(value: object) -> str:
    """One TOML value (not a table)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, HexInt):
        return f"0x{int(value):02X}" if value >= 0 else str(int(value))
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        return text
    if isinstance(value, str):
        return _basic_string(value)
    if isinstance(value, datetime):
        if value.tzinfo is None:
            raise TypeError("dumps writes only offset date-times")
        return value.isoformat()
    if isinstance(value, Path):
        return _basic_string(str(value))
    if isinstance(value, list | tuple):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    raise TypeError(f"dumps cannot write {type(value).__name__}")


def _is_table(value: object) -> bool:
    return isinstance(value, Mapping)


def _is_table_array(value: object) -> bool:
    return isinstance(value, list | tuple) and len(value) > 0 and all(map(_is_table, value))


def dumps(doc: Mapping[str, Any], *, header: Iterable[str] = ()) -> str:
    """Write `doc` as TOML; `header` lines are written first as comments."""
    lines = [f"# {line}" if line else "#" for line in header]
    _emit(doc, "", lines)
    return "\n".join(lines).lstrip("\n") + "\n"


def _emit(table: Mapping[str, Any], path: str, lines: list[str]) -> None:
    for name, value in table.items():
        if value is None or _is_table(value) or _is_table_array(value):
            continue
        lines.append(f"{key_part(name)} = {format_value(value)}")
    for name, value in table.items():
        if _is_table(value):
            sub = join_key(path, name)
            # A table holding only sub-tables needs no header of its own.
            simple = [v for v in value.values() if not (_is_table(v) or _is_table_array(v))]
            if simple or not value:
                lines.append("")
                lines.append(f"[{sub}]")
            _emit(value, sub, lines)
        elif _is_table_array(value):
            sub = join_key(path, name)
            for item in value:
                lines.append("")
                lines.append(f"[[{sub}]]")
                _emit(item, sub, lines)
