"""The checked-TOML reader: every table and key read, typed, range-checked, nothing unknown.

A :class:`Table` wraps one decoded TOML table (``where``: its dotted name; ``path``: the file)
and offers typed getters that raise :class:`raptor.errors.ConfigError` naming the file, the
dotted key and what is allowed; :meth:`Table.finish` refuses what was left unread, naming it —
``unknown table [controll]`` for a table, ``unknown key`` for a key — with the names allowed
there. :func:`build_dataclass` reads a table into a frozen dataclass (its fields are the keys,
typed as annotated). :func:`read_toml` reads and decodes a file, its errors one line too.

Used by the runtime config (:mod:`raptor.config`), the simulator's (:mod:`raptor.sim.config`),
the tools' settings (:mod:`raptor.link.config`) and the planner service's requests.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from raptor.errors import ConfigError

E = TypeVar("E", bound=enum.StrEnum)


def read_toml(path: str | Path) -> dict[str, Any]:
    """The decoded document of the TOML file ``path``; ConfigError (key ``(file)``) when it
    cannot be read, is not UTF-8 or not TOML."""
    path = str(path)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(path, "(file)", f"cannot read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(path, "(file)", f"not UTF-8 text (byte {exc.start})") from exc
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "(file)", f"not valid TOML: {exc}") from exc


MISSING = object()


class Table:
    """One TOML table being read: typed getters that name the dotted key, and a check that
    nothing was left unread (unknown keys)."""

    def __init__(self, path: str, where: str, doc: Any) -> None:
        self.path, self.where = path, where
        if not isinstance(doc, dict):
            raise ConfigError(path, where, f"must be a table, got {_kind(doc)}")
        self.doc = doc
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.where}.{name}" if self.where else name

    def error(self, name: str, message: str) -> ConfigError:
        return ConfigError(self.path, self.key(name), message)

    def _raw(self, name: str, default: Any) -> Any:
        self.used.add(name)
        if name in self.doc:
            return self.doc[name]
        if default is MISSING:
            raise self.error(name, "missing (required)")
        return default

    @typing.overload
    def table(self, name: str, required: typing.Literal[True] = True) -> Table: ...

    @typing.overload
    def table(self, name: str, required: bool) -> Table | None: ...

    def table(self, name: str, required: bool = True) -> Table | None:
        """The sub-table ``name``; a missing one is an error when ``required``, else None."""
        self.used.add(name)
        if name not in self.doc:
            if required:
                raise self.error(name, "missing table (required)")
            return None
        return Table(self.path, self.key(name), self.doc[name])

    def number(self, name: str, default: Any = MISSING, *, lo: float = -math.inf,
               hi: float = math.inf, lo_open: bool = False) -> float:
        value = self._raw(name, default)
        rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(name, f"must be a number in {rng}, got {_kind(value)} {value!r}")
        value = float(value)
        if not math.isfinite(value) or value < lo or value > hi or (lo_open and value == lo):
            raise self.error(name, f"must be in {rng}, got {value:g}")
        return value

    def integer(self, name: str, default: Any = MISSING, *, lo: int, hi: int) -> int:
        value = self._raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"must be an integer in [{lo}, {hi}], got "
                                   f"{_kind(value)} {value!r}")
        if not lo <= value <= hi:
            raise self.error(name, f"must be in [{lo}, {hi}], got {value}")
        return value

    def boolean(self, name: str, default: Any = MISSING) -> bool:
        value = self._raw(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"must be true or false, got {_kind(value)} {value!r}")
        return value

    def string(self, name: str, default: Any = MISSING, *, nonempty: bool = True) -> str:
        value = self._raw(name, default)
        if not isinstance(value, str):
            raise self.error(name, f"must be a string, got {_kind(value)} {value!r}")
        if nonempty and not value:
            raise self.error(name, "must not be empty")
        if "\0" in value:  # no path, name or endpoint can hold one; os.path raises on it
            raise self.error(name, "must not contain a NUL character")
        return value

    def optional_string(self, name: str) -> str | None:
        """A non-empty string when the key is given, else ``None``."""
        if name not in self.doc:
            self.used.add(name)
            return None
        return self.string(name)

    def choice(self, name: str, enum_type: type[E], default: Any = MISSING) -> E:
        value = self._raw(name, default)
        allowed = [e.value for e in enum_type]
        if isinstance(value, enum_type):
            return value
        if not isinstance(value, str) or value not in allowed:
            raise self.error(name, f"must be one of {', '.join(map(repr, allowed))}, "
                                   f"got {value!r}")
        return enum_type(value)

    def strings(self, name: str, default: Any = MISSING) -> tuple[str, ...]:
        value = self._raw(name, default)
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise self.error(name, f"must be a list of strings, got {value!r}")
        return tuple(value)

    def only(self, *names: str) -> Table:
        """Refuse at once anything but ``names`` here (before any is read: a misspelt
        required table is then reported as unknown, not as the one missing)."""
        self._refuse(sorted(set(self.doc) - set(names)), names)
        return self

    def finish(self) -> None:
        """Refuse whatever was not read."""
        self._refuse(sorted(set(self.doc) - self.used), self.used)

    def _refuse(self, unknown: list[str], allowed_names: typing.Iterable[str]) -> None:
        if not unknown:
            return
        name = unknown[0]
        allowed = ", ".join(sorted(allowed_names)) or "none"
        if isinstance(self.doc[name], dict):
            raise self.error(name, f"unknown table [{self.key(name)}] (allowed here: "
                                   f"{allowed})")
        raise self.error(name, f"unknown key (allowed here: {allowed})")


def _kind(value: Any) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "array",
            dict: "table"}.get(type(value), type(value).__name__)


def _field_value(t: Table, name: str, hint: Any) -> Any:
    origin = typing.get_origin(hint)
    if hint is bool:
        return t.boolean(name)
    if hint is int:
        return t.integer(name, lo=-(2**63), hi=2**63 - 1)
    if hint is float:
        return t.number(name)
    if hint is str:
        return t.string(name, nonempty=False)
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        value = t._raw(name, MISSING)
        allowed = [e.value for e in hint]
        if value not in allowed:
            raise t.error(name, f"must be one of {', '.join(map(repr, allowed))}, "
                                f"got {value!r}")
        return hint(value)
    if origin is tuple:
        value = t._raw(name, MISSING)
        if (not isinstance(value, list)
                or not all(isinstance(v, int | float) and not isinstance(v, bool)
                           for v in value)):
            raise t.error(name, f"must be an array of numbers, got {value!r}")
        return tuple(float(v) for v in value)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if t.doc.get(name) is None:
            t.used.add(name)
            return None
        return _field_value(t, name, args[0])
    raise t.error(name, f"cannot be set from TOML (type {hint})")


def build_dataclass(t: Table, cls: type, overrides: dict[str, Any] | None = None) -> Any:
    """Build a frozen dataclass from a table: keys are its fields, typed as annotated; fields
    not in the table keep their defaults; the dataclass's own validation becomes a
    ConfigError for the table's key."""
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = dict(overrides or {})
    for f in dataclasses.fields(cls):
        if f.name in t.doc and f.init:
            kwargs[f.name] = _field_value(t, f.name, hints[f.name])
        else:
            t.used.add(f.name)
    t.finish()
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ConfigError(t.path, t.where, str(exc)) from exc
