"""Typed, validated configuration: YAML into frozen dataclasses.

Shared by the daemon and the sim (neither imports the other; both import this neutral helper).
A configuration class is a frozen dataclass whose fields are declared with :func:`param` (scalar
with a range or a set of choices) or with a nested dataclass type. :func:`load_file` reads YAML,
rejects unknown keys, wrong types and out-of-range values with a :class:`ConfigError` that names the
file, the dotted key and the allowed range. The command-line front ends turn that error into exit
status 2.

Supported field types: ``float``, ``int``, ``bool``, ``str``, nested config dataclasses,
``tuple[float, ...]`` / ``tuple[int, ...]`` (ranges apply to each element, ``length`` to the count)
and ``tuple[SomeDataclass, ...]`` (a YAML list of mappings).
"""
from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, Mapping

import yaml

__all__ = ["ConfigError", "param", "load_file", "load_mapping", "replace_path", "describe"]


class ConfigError(ValueError):
    """A configuration problem; the message names the file and the key."""

    def __init__(self, source: str, key: str, message: str):
        self.source = source
        self.key = key
        self.message = message
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {message}")


def param(default: Any = dataclasses.MISSING, *, lo: float | None = None, hi: float | None = None,
          lo_open: bool = False, choices: tuple | None = None, length: int | tuple[int, int] | None = None,
          unit: str = "", doc: str = "", default_factory: Any = dataclasses.MISSING) -> Any:
    """A configuration field with its allowed range (``lo``..``hi``, inclusive unless ``lo_open``),
    or its allowed ``choices``, its unit and a one-line description."""
    meta = {"lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices, "length": length,
            "unit": unit, "doc": doc}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _range_text(meta: Mapping[str, Any]) -> str:
    if meta.get("choices") is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    lo, hi = meta.get("lo"), meta.get("hi")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    left = "(" if meta.get("lo_open") else "["
    if lo is not None and hi is not None:
        return f"{left}{lo}, {hi}]{unit}"
    if lo is not None:
        return f"{'>' if meta.get('lo_open') else '>='} {lo}{unit}"
    if hi is not None:
        return f"<= {hi}{unit}"
    return "any value"


def _check_scalar(value: Any, typ: type, meta: Mapping[str, Any], source: str, key: str) -> Any:
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expected true or false, got {value!r}")
        return value
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"expected an integer, got {value!r} (allowed: {_range_text(meta)})")
    elif typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, key, f"expected a number, got {value!r} (allowed: {_range_text(meta)})")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(source, key, f"must be finite, got {value!r} (allowed: {_range_text(meta)})")
    elif typ is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"expected a string, got {value!r} (allowed: {_range_text(meta)})")
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(source, key, f"{value!r} is not allowed (allowed: {_range_text(meta)})")
    lo, hi = meta.get("lo"), meta.get("hi")
    if typ in (int, float):
        too_low = lo is not None and (value <= lo if meta.get("lo_open") else value < lo)
        too_high = hi is not None and value > hi
        if too_low or too_high:
            raise ConfigError(source, key, f"{value!r} is out of range (allowed: {_range_text(meta)})")
    return value


def _tuple_item_type(typ: Any) -> Any | None:
    if typing.get_origin(typ) is tuple:
        args = typing.get_args(typ)
        if len(args) == 2 and args[1] is Ellipsis:
            return args[0]
        raise TypeError(f"only tuple[T, ...] fields are supported, got {typ}")
    return None


def _optional_inner(typ: Any) -> Any | None:
    origin = typing.get_origin(typ)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(typ)) == 2:
            return args[0]
    return None


def _convert(value: Any, typ: Any, meta: Mapping[str, Any], source: str, key: str) -> Any:
    inner = _optional_inner(typ)
    if inner is not None:
        if value is None:
            return None
        return _convert(value, inner, meta, source, key)
    if dataclasses.is_dataclass(typ):
        if not isinstance(value, Mapping):
            raise ConfigError(source, key, f"expected a mapping of {typ.__name__} settings, got {value!r}")
        return load_mapping(typ, value, source, prefix=key)
    item = _tuple_item_type(typ)
    if item is not None:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, key, f"expected a list, got {value!r}")
        length = meta.get("length")
        if length is not None:
            lo_n, hi_n = (length, length) if isinstance(length, int) else length
            if not lo_n <= len(value) <= hi_n:
                want = f"{lo_n}" if lo_n == hi_n else f"{lo_n}..{hi_n}"
                raise ConfigError(source, key, f"expected {want} items, got {len(value)}")
        return tuple(_convert(v, item, meta, source, f"{key}[{i}]") for i, v in enumerate(value))
    if typ in (bool, int, float, str):
        if value is None:
            raise ConfigError(source, key, f"a value is required (allowed: {_range_text(meta)})")
        return _check_scalar(value, typ, meta, source, key)
    raise TypeError(f"unsupported config field type {typ!r} at {key}")


def load_mapping(cls: type, data: Mapping[str, Any], source: str, prefix: str = "") -> Any:
    """Build ``cls`` from ``data``; unknown keys and bad values raise :class:`ConfigError`."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(source, prefix, f"expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        key = f"{prefix}.{unknown[0]}" if prefix else str(unknown[0])
        raise ConfigError(source, key, "unknown key (known keys: " + ", ".join(sorted(fields)) + ")")
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], f.metadata, source, key)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(source, key, "missing required key")
    try:
        obj = cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:  # cross-field checks in __post_init__
        raise ConfigError(source, prefix or "(top level)", str(exc)) from exc
    return obj


def read_yaml(path: str | Path) -> Any:
    """YAML file contents; unreadable or malformed files raise :class:`ConfigError`."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(source, "", f"cannot read: {exc.strerror or exc}") from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(source, "", f"malformed YAML{where}: {problem}") from exc


def load_file(cls: type, path: str | Path) -> Any:
    """Read ``path`` (YAML) into ``cls``."""
    data = read_yaml(path)
    if data is not None and not isinstance(data, Mapping):
        raise ConfigError(str(path), "", f"top level must be a mapping, got {type(data).__name__}")
    return load_mapping(cls, data or {}, str(path))


def replace_path(obj: Any, dotted: str, value: Any, source: str, _prefix: str = "") -> Any:
    """A copy of ``obj`` with the field at ``dotted`` (e.g. ``"loop.rate_hz"``) set to ``value``,
    validated like a value from a file (``source`` names where it came from, e.g. ``--rate``);
    errors name the full dotted key."""
    head, _, rest = dotted.partition(".")
    full = f"{_prefix}.{head}" if _prefix else head
    fields = {f.name: f for f in dataclasses.fields(obj)}
    if head not in fields:
        raise ConfigError(source, full, "unknown key (known keys: " + ", ".join(sorted(fields)) + ")")
    if rest:
        new = replace_path(getattr(obj, head), rest, value, source, full)
    else:
        new = _convert(value, typing.get_type_hints(type(obj))[head], fields[head].metadata, source, full)
    try:
        return dataclasses.replace(obj, **{head: new})
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(source, full, str(exc)) from exc


def describe(cls: type, prefix: str = "") -> list[tuple[str, str, str]]:
    """(key, allowed range, description) for every field, for documentation and --help."""
    rows = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        typ = _optional_inner(hints[f.name]) or hints[f.name]
        if dataclasses.is_dataclass(typ):
            rows.extend(describe(typ, key))
        else:
            rows.append((key, _range_text(f.metadata), f.metadata.get("doc", "")))
    return rows


def _type_text(typ: Any) -> str:
    item = _tuple_item_type(typ) if typing.get_origin(typ) is tuple else None
    if item is not None:
        return f"list[{_type_text(item)}]"
    return getattr(typ, "__name__", str(typ))


def describe_rows(cls: type, prefix: str = "") -> list[tuple[str, str, str, str, str]]:
    """(key, type, allowed range, default, description) for every field (``--describe``)."""
    rows = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        typ = _optional_inner(hints[f.name]) or hints[f.name]
        if dataclasses.is_dataclass(typ):
            rows.extend(describe_rows(typ, key))
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = "(required)"
        if isinstance(default, tuple):
            default = list(default) if not (default and dataclasses.is_dataclass(default[0])) else \
                [dataclasses.asdict(x) for x in default]
        rows.append((key, _type_text(typ), _range_text(f.metadata), repr(default) if isinstance(default, str)
                     else str(default), f.metadata.get("doc", "")))
    return rows
