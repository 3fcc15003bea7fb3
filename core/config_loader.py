"""Strict YAML -> dataclass conversion with errors that name the file and field.

Kept generic and tiny: every config in the project (robots, later cameras,
graphs, models) is a frozen dataclass tree, and a malformed file must fail
with one message that says where, not with a KeyError deep in a node.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A config file is malformed; the message names the file and the field."""

    def __init__(self, source: str | Path, field: str, message: str):
        self.source = str(source)
        self.field = field
        super().__init__(f"{source}: {field or '<root>'}: {message}")


class StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader with two YAML 1.1 habits removed: a key given twice in one mapping is an error
    (PyYAML keeps the last, so a second node of the same name silently replaced the first), and numbers in
    YAML 1.2's forms are numbers (`1e9`, `1.0e9`, `-2E-3` are strings to YAML 1.1)."""


def _no_duplicate_keys(loader: StrictLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: dict[Any, yaml.Node] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping", node.start_mark,
                f"found key {key!r} twice (first on line {seen[key].start_mark.line + 1})", key_node.start_mark)
        seen[key] = key_node
    return loader.construct_mapping(node, deep=deep)


StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _no_duplicate_keys)
StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def parse_yaml(text: str, source: str | Path = "<yaml>") -> Any:
    try:
        return yaml.load(text, Loader=StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        raise ConfigError(source, "", f"invalid YAML: {exc}") from None


def load_yaml(path: Path) -> Any:
    if not path.is_file():
        raise ConfigError(path, "", "file not found")
    return parse_yaml(path.read_text(), path)


def from_dict(cls: type[T], data: Any, source: str | Path, field: str = "") -> T:
    """Build dataclass `cls` from parsed YAML, checking keys and types."""
    return _convert(cls, data, source, field)


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(tp: Any, value: Any, source: str | Path, field: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)

    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(source, field, f"expected a mapping for {tp.__name__}, got {type(value).__name__}")
        hints = typing.get_type_hints(tp)
        known = {f.name for f in dataclasses.fields(tp) if f.init}
        unknown = sorted(set(value) - known)
        if unknown:
            raise ConfigError(source, _join(field, str(unknown[0])), f"unknown key (expected one of {sorted(known)})")
        kwargs = {}
        for f in dataclasses.fields(tp):
            if not f.init:
                continue
            sub = _join(field, f.name)
            if f.name not in value:
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                    raise ConfigError(source, sub, "missing required key")
                continue
            kwargs[f.name] = _convert(hints[f.name], value[f.name], source, sub)
        return tp(**kwargs)

    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        if len(non_none) == 1:
            return _convert(non_none[0], value, source, field)
        raise TypeError(f"unsupported union {tp}")

    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(source, field, f"must be one of {list(args)}, got {value!r}")
        return value

    if origin in (list, tuple):
        if not isinstance(value, list):
            raise ConfigError(source, field, f"expected a list, got {type(value).__name__}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(source, field, f"expected {len(args)} values, got {len(value)}")
            return tuple(_convert(a, v, source, f"{field}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
        item = args[0] if args else Any
        items = [_convert(item, v, source, f"{field}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items

    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(source, field, f"expected a mapping, got {type(value).__name__}")
        key_t, val_t = args
        return {
            _convert(key_t, str(k) if key_t is str else k, source, _join(field, str(k))): _convert(
                val_t, v, source, _join(field, str(k))
            )
            for k, v in value.items()
        }

    if tp is Any:
        return value
    if tp is float:
        # YAML reads `1` as int; accept ints for floats, never bools.
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, field, f"expected a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):  # a NaN limit or timeout compares false with everything: it disables checks
            raise ConfigError(source, field, f"must be a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, field, f"expected an integer, got {type(value).__name__} {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, field, f"expected true/false, got {type(value).__name__} {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, field, f"expected a string, got {type(value).__name__} {value!r}")
        return value
    raise TypeError(f"unsupported config type {_type_name(tp)} at {field}")


def _join(field: str, name: str) -> str:
    return f"{field}.{name}" if field else name
