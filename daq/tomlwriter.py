"""A small TOML writer: the exact text the lab configuration and the calibration file are written as.

`dumps(mapping)` emits plain tables, arrays of tables, strings, booleans,
integers (`HexInt` as ``0xF0``), floats (shortest round-trip repr), offset
datetimes and (nested) arrays of those; None values are left out. It raises
`TypeError` for anything else, which is a programming error, not bad input.
The output is stable byte for byte for the same values (calibration files are
compared and recorded as they are written).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from datetime import datetime
from pathlib import Path
from typing import Any

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+\Z")


def key_part(name: str) -> str:
    """A key as written in a dotted path: bare if it can be, else quoted."""
    name = str(name)
    if _BARE_KEY.match(name):
        return name
    return _basic_string(name)


def join_key(path: str, name: str) -> str:
    """`name` inside the table at dotted `path` (``""``: the document), as TOML and error messages write it."""
    part = key_part(name)
    return f"{path}.{part}" if path else part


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
