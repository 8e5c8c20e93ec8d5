"""Strict TOML configuration: dataclass schemas, validated once at load (stdlib only).

Unknown keys are an error naming the file and the dotted key; values are type-checked and
range-checked by each dataclass's ``validate`` (when it has one).  Every unit lives in the
field name (``speed_m_s``, ``timeout_s``), never in a comment.

A key's one line of meaning lives with its field (:func:`knob`, dataclass field metadata);
:func:`config_keys` lists a schema's accepted keys from there (``iaco-onboard
--print-config``).  A nested table declared with :func:`table` may accept only some of its
dataclass's fields (the rest stay at their defaults).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import typing
from pathlib import Path
from typing import Any, TypeVar

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

T = TypeVar("T")

#: Key-name suffix -> unit, longest first (``max_speed_m_s`` -> m/s); no suffix: unitless.
UNIT_SUFFIXES = (("_m_s2", "m/s^2"), ("_rad_s2", "rad/s^2"), ("_m_s", "m/s"), ("_rad_s", "rad/s"),
                 ("_per_s", "1/s"), ("_per_m", "1/m"), ("_rad", "rad"), ("_deg", "deg"), ("_hz", "Hz"),
                 ("_us", "us"), ("_s", "s"), ("_m", "m"))


def knob(default: Any, meaning: str) -> Any:
    """A config key's field: its default and one line of meaning (``--print-config``)."""
    return dataclasses.field(default=default, metadata={"meaning": meaning})


def table(cls: type, keys: "tuple[str, ...] | None" = None) -> Any:
    """A nested table of dataclass ``cls``; ``keys``: the only fields a config may set
    (None: all of them)."""
    return dataclasses.field(default_factory=cls, metadata={} if keys is None else {"keys": tuple(keys)})


def unit_of(name: str) -> str:
    """The unit a key's name states by its suffix, or "-"."""
    return next((unit for suffix, unit in UNIT_SUFFIXES if name.endswith(suffix)), "-")


@dataclasses.dataclass(frozen=True)
class ConfigKey:
    """One accepted key: dotted name, value (the default, or a loaded config's), unit, meaning."""

    name: str
    value: Any
    unit: str
    meaning: str


def config_keys(schema: Any, prefix: str = "", keys: "tuple[str, ...] | None" = None) -> list[ConfigKey]:
    """Every key a config for ``schema`` (a dataclass type, or an instance for its values)
    accepts, depth first in field order; ``meaning`` is "" where the field gives none."""
    cls = schema if isinstance(schema, type) else type(schema)
    hints = typing.get_type_hints(cls)
    out: list[ConfigKey] = []
    for f in dataclasses.fields(cls):
        if not f.init or (keys is not None and f.name not in keys):
            continue
        if isinstance(schema, type):
            value = f.default if f.default is not dataclasses.MISSING else (
                f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
        else:
            value = getattr(schema, f.name)
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(hints[f.name]):
            out += config_keys(value if not isinstance(schema, type) else hints[f.name], name + ".",
                               f.metadata.get("keys"))
        else:
            out.append(ConfigKey(name, value, unit_of(f.name), f.metadata.get("meaning", "")))
    return out


def toml_value(value: Any) -> str:
    """``value`` as TOML writes it (true, 1.0, "strict")."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (str, Path)):
        return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'
    if value is None:
        return "(none)"
    return repr(value)


class ConfigError(ValueError):
    """A config file or table that does not match its schema; the message says where."""


def read_toml(path: "str | Path") -> dict:
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None


def _coerce(value: Any, hint: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is Any:
        return value
    if origin is typing.Union or (origin is not None and str(origin) == "<class 'types.UnionType'>"):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: bad value {value!r}")
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {type(value).__name__}")
        return from_dict(hint, value, where)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected an array, got {type(value).__name__}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
            return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        seq = [_coerce(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(seq) if origin is tuple else seq
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: must be finite, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if isinstance(hint, type) and issubclass(hint, Path):
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a path string, got {value!r}")
        return Path(value)
    return value


def from_dict(cls: type[T], data: dict, where: str = "", keys: "tuple[str, ...] | None" = None) -> T:
    """Build dataclass ``cls`` from a TOML table; unknown keys and bad types are errors.

    ``where`` prefixes messages (e.g. ``configs/planner.toml: iaco``); ``keys``: the only
    fields the table may set (None: every field).  After building, the instance's
    ``validate()`` runs when defined and its ValueError becomes ConfigError.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init and (keys is None or f.name in keys)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        known = ", ".join(sorted(fields))
        raise ConfigError(f"{where}: unknown key(s) {', '.join(repr(k) for k in unknown)} (known: {known})")
    kwargs = {}
    for name, f in fields.items():
        key_where = f"{where}.{name}" if where else name
        if name in data and "keys" in f.metadata:
            if not isinstance(data[name], dict):
                raise ConfigError(f"{key_where}: expected a table, got {type(data[name]).__name__}")
            kwargs[name] = from_dict(hints[name], data[name], key_where, f.metadata["keys"])
        elif name in data:
            kwargs[name] = _coerce(data[name], hints[name], key_where)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{key_where}: required key missing")
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if callable(validate):
        try:
            validate()
        except ValueError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    return obj


def load(cls: type[T], path: "str | Path", table: str | None = None) -> T:
    """Load ``cls`` from a TOML file (optionally from one top-level table of it)."""
    data = read_toml(path)
    where = str(path)
    if table is not None:
        sub = data.get(table, {})
        extra = sorted(set(data) - {table})
        if extra:
            raise ConfigError(f"{path}: unknown table(s) {', '.join(extra)} (expected only [{table}])")
        data, where = sub, f"{path}: [{table}]"
    return from_dict(cls, data, where)


def require(cond: bool, message: str) -> None:
    """Raise ValueError(message) unless cond: the one-liner every ``validate`` uses."""
    if not cond:
        raise ValueError(message)
