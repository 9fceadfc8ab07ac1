"""JSON documents read into typed dataclasses, checked field by field against the type hints.

The project's files (shard manifests and records, checkpoint headers, reports)
are dataclasses; reading one goes through ``load``, so a file of the wrong
shape is refused with an ``InputError`` that names the file and the field path
(``manifest.json: episodes[3].start must be an integer, got "x"``) instead of
failing later with a ``KeyError`` or, worse, loading. Hand-written rather than
pydantic or jsonschema: those would be a second declaration of the types the
dataclasses already state, and a dependency the ROS side would have to carry.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from typing import Any

from vidpred_ros.errors import InputError


def parse(text: str, where: str, max_bytes: int, max_depth: int = 32) -> Any:
    """JSON text parsed within limits: InputError naming ``where`` for text over ``max_bytes``, nesting deeper
    than ``max_depth`` (checked before parsing: the parser recurses, and a deep document is a RecursionError
    with a traceback) or invalid JSON."""
    if len(text) > max_bytes:
        raise InputError(f"{where} is {len(text)} bytes of JSON, over the limit of {max_bytes}")
    depth = deepest = 0
    in_string = escaped = False
    for char in text:  # brackets outside strings
        if in_string:
            escaped, in_string = (False, True) if escaped else (char == "\\", char != '"')
        elif char == '"':
            in_string = True
        elif char in "[{":
            depth += 1
            deepest = max(deepest, depth)
            if deepest > max_depth:
                raise InputError(f"{where} nests JSON deeper than {max_depth} levels")
        elif char in "]}":
            depth -= 1
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError) as error:
        raise InputError(f"{where} is not valid JSON: {error}") from None


def to_text(instance: Any, indent: int | None = 2) -> str:
    """Strict JSON (RFC 8259) of a result: ``dump``, with non-finite floats as null, since JSON has no NaN
    or Infinity and strict parsers refuse Python's ``NaN``."""
    return json.dumps(_finite(dump(instance)), indent=indent, allow_nan=False)


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, dict):
        return {key: _finite(v) for key, v in value.items()}
    return value


def dump(instance: Any) -> Any:
    """A dataclass (or nested values) as JSON-ready values; fields that are None are left out."""
    if dataclasses.is_dataclass(instance):
        return {f.name: dump(getattr(instance, f.name)) for f in dataclasses.fields(instance)
                if getattr(instance, f.name) is not None}
    if isinstance(instance, (list, tuple)):
        return [dump(v) for v in instance]
    if isinstance(instance, dict):
        return {k: dump(v) for k, v in instance.items()}
    return instance


def load(cls: type, data: Any, where: str) -> Any:
    """``data`` (parsed JSON) as an instance of dataclass ``cls``; InputError names ``where`` and the field."""
    return _convert(cls, data, where)


def _optional(kind: Any) -> bool:
    return (typing.get_origin(kind) is typing.Union or isinstance(kind, types.UnionType)) and \
        type(None) in typing.get_args(kind)


def _fail(where: str, expected: str, value: Any) -> InputError:
    shown = repr(value) if len(repr(value)) < 60 else repr(value)[:57] + "..."
    return InputError(f"{where} must be {expected}, got {shown}")


def _convert(kind: Any, value: Any, where: str) -> Any:
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if kind is Any:
        return value
    if origin is typing.Union or isinstance(kind, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(inner[0], value, where)
    if dataclasses.is_dataclass(kind):
        if not isinstance(value, dict):
            raise _fail(where, "an object", value)
        hints = typing.get_type_hints(kind)
        fields = {f.name: f for f in dataclasses.fields(kind) if f.init}
        unknown = sorted(set(value) - set(fields))
        if unknown:
            raise InputError(f"{where} has unknown field(s) {unknown}")
        values = {}
        for name, f in fields.items():
            if name not in value:
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                    if not _optional(hints[name]):
                        raise InputError(f"{where} lacks the field {name!r}")
                    values[name] = None  # ``dump`` leaves out fields that are None
                continue
            values[name] = _convert(hints[name], value[name], f"{where}.{name}")
        try:
            return kind(**values)
        except InputError as error:
            raise InputError(f"{where}: {error}") from None
    if origin in (tuple, list):
        if not isinstance(value, list):
            raise _fail(where, "a list", value)
        element = args[0] if args else Any
        items = [_convert(element, v, f"{where}[{i}]") for i, v in enumerate(value)]
        if origin is tuple and len(args) > 1 and args[1] is not Ellipsis:
            if len(items) != len(args):
                raise _fail(where, f"a list of {len(args)} values", value)
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise _fail(where, "an object", value)
        return {str(k): _convert(args[1], v, f"{where}.{k}") for k, v in value.items()}
    if kind is bool:
        if not isinstance(value, bool):
            raise _fail(where, "true or false", value)
        return value
    if kind is int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise _fail(where, "an integer", value)
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise _fail(where, "a finite number", value)
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise _fail(where, "a string", value)
        return value
    raise TypeError(f"{where}: no JSON conversion for {kind!r}")
