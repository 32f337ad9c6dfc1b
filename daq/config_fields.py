"""A TOML table declared once, as a frozen dataclass whose fields carry msgspec constraints; and written back.

A field's type says what the file may hold, its default what an absent key
means, and ``Annotated[..., Meta(...)]`` its bounds and, as ``description``,
what it is in the words an error message uses::

    @dataclass(frozen=True)
    class CanConfig:
        bitrate: Annotated[int, Meta(ge=10_000, le=1_000_000, description="a bitrate (bit/s)")] = 1_000_000

`daq.tomlcheck.decode` reads a parsed TOML document into such a dataclass;
`to_document` turns one back into the plain mapping `daq.tomlwriter.dumps`
writes. Both follow the same declaration, including the file's conventions
that ``Meta(extra=...)`` states:

- ``{"hex": True}``: an integer written in hexadecimal (CAN identifiers);
- ``{"none": "off"}``: the word the file uses for None;
- ``{"keys": NAMES}``: a tuple written as a table keyed by NAMES in order (an absent key keeps the
  default's value);
- ``{"in_file": False}``: a field that is no key of the file (where the document was read from).

Rules that hold for every table: a key not declared is refused; where an
integer is declared, a float with an integral value is that integer (``50.0``
means 50); a date-time may be written as an ISO 8601 string; a `pathlib.Path`
is a non-empty string without NUL characters; a string is non-empty (`text`);
every float is finite (`number` bounds an open side by the largest float, so
inf and nan are refused).
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import PurePath
from typing import Annotated, Any, Literal, Union

from msgspec import Meta

from daq.tomlwriter import HexInt

LARGEST_FLOAT = sys.float_info.max


def number(
    what: str = "a number",
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> Meta:
    """The constraints of a finite number (bounds as msgspec's); `what` is how errors name it."""
    if gt is None and ge is None:
        ge = -LARGEST_FLOAT
    if lt is None and le is None:
        le = LARGEST_FLOAT
    # msgspec's overloads refuse gt with ge (lt with le) even as None; at run time None means unset
    return Meta(gt=gt, ge=ge, lt=lt, le=le, description=what)  # type: ignore[call-overload]


def text(what: str = "a non-empty string", *, pattern: str | None = None) -> Meta:
    """The constraints of a non-empty string (`pattern` must match all of it: anchor it with \\A and \\Z)."""
    return Meta(min_length=1, pattern=pattern, description=what)


FiniteFloat = Annotated[float, number()]
"""An item of an array of numbers (``com_m``, ``bias``, a rotation row)."""


@dataclass(frozen=True)
class Spec:
    """One declared type with Annotated and ``| None`` taken off: the bare type, its constraints, conventions."""

    tp: Any
    what: str | None = None
    bounds: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    extra: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    optional: bool = False

    @property
    def origin(self) -> Any:
        return typing.get_origin(self.tp) or self.tp

    @property
    def args(self) -> tuple[Any, ...]:
        return typing.get_args(self.tp)

    def item_types(self, n: int) -> list[Any]:
        """The declared types of the `n` items of a tuple or list (Any where undeclared)."""
        args = self.args
        if self.origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return [args[0]] * n
        if self.origin is tuple and args:
            return list(args[:n]) + [Any] * max(0, n - len(args))
        return [args[0] if args else Any] * n

    @property
    def value_type(self) -> Any:
        """The declared type of a mapping's values."""
        return self.args[1] if len(self.args) == 2 else Any

    @property
    def key_type(self) -> Any:
        return self.args[0] if len(self.args) == 2 else Any

    @property
    def literals(self) -> tuple[Any, ...] | None:
        return self.args if self.origin is Literal else None


_BOUNDS = ("gt", "ge", "lt", "le", "min_length", "max_length", "pattern", "tz")


def spec(tp: Any) -> Spec:
    """`tp` unwrapped: ``Annotated[X | None, Meta(...)]`` → Spec(X, description, bounds, extra, optional=True)."""
    metas: list[Meta] = []
    optional = False
    while True:
        origin = typing.get_origin(tp)
        if origin is Annotated:
            tp, *more = typing.get_args(tp)
            metas.extend(m for m in more if isinstance(m, Meta))
        elif origin in (Union, types.UnionType) and type(None) in typing.get_args(tp):
            rest = tuple(a for a in typing.get_args(tp) if a is not type(None))
            optional = True
            tp = rest[0] if len(rest) == 1 else Union[rest]  # noqa: UP007 - built from a tuple
        else:
            break
    what = None
    bounds: dict[str, Any] = {}
    extra: dict[str, Any] = {}
    for meta in metas:
        what = meta.description or what
        bounds.update({b: getattr(meta, b) for b in _BOUNDS if getattr(meta, b) is not None})
        extra.update(meta.extra or {})
    return Spec(tp, what, bounds, extra, optional)


@dataclass(frozen=True)
class TableField:
    """A key of a declared table: its name, declared type (as written), unwrapped spec and default."""

    name: str
    tp: Any
    spec: Spec
    field: dataclasses.Field

    def default(self) -> Any:
        if self.field.default is not dataclasses.MISSING:
            return self.field.default
        if self.field.default_factory is not dataclasses.MISSING:
            return self.field.default_factory()
        return dataclasses.MISSING


@functools.cache
def table_fields(cls: type) -> tuple[TableField, ...]:
    """The keys of the table `cls` declares, in constructor order (positional fields, then keyword-only)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    out = []
    for f in sorted(dataclasses.fields(cls), key=lambda f: bool(f.kw_only)):
        s = spec(hints[f.name])
        if s.extra.get("in_file", True):
            out.append(TableField(f.name, hints[f.name], s, f))
    return tuple(out)


def is_table(tp: Any) -> bool:
    """Whether `tp` is a declared table (a dataclass type)."""
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


# ---------------------------------------------------------------- writing back


def to_document(value: Any) -> dict[str, Any]:
    """The declared dataclass `value` as a TOML document (every declared key, defaults filled in)."""
    return _document(value, type(value))


def _document(value: Any, tp: Any) -> Any:
    s = spec(tp)
    if value is None:
        return s.extra.get("none")
    if "keys" in s.extra:
        item_types = s.item_types(len(s.extra["keys"]))
        return {k: _document(v, t) for k, v, t in zip(s.extra["keys"], value, item_types, strict=True)}
    if s.extra.get("hex"):
        return HexInt(value)
    if is_table(type(value)):
        out = {}
        table: type = type(value)  # as `type`: mypy takes type[Any] for unhashable (the cache's key)
        for f in table_fields(table):
            item = _document(getattr(value, f.name), f.tp)
            if item is not None:
                out[f.name] = item
        return out
    if isinstance(value, Mapping):
        return {k: _document(v, s.value_type) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_document(v, t) for v, t in zip(value, s.item_types(len(value)), strict=True)]
    if isinstance(value, PurePath):
        return str(value)
    return value
