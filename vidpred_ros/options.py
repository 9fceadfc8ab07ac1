"""Option dataclasses: one declaration of each setting, read by the library, the CLI and the nodes.

A setting is a dataclass field made with ``option``: its default, a help text,
and its bounds or choices. From that one declaration

* ``check`` validates an instance (each options class calls it in ``__post_init__``),
* ``from_mapping`` builds one from loose values (YAML, key=value words), naming the setting,
* ``add_flags`` / ``from_flags`` give the ``vidpred`` verbs their flags, whose
  defaults are the dataclass's (an unset flag is simply not passed),
* the ROS layer declares node parameters with the same names, descriptions
  and ranges (``vidpred_ros.ros.parameters``).
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from dataclasses import MISSING, Field
from typing import Any

from vidpred_ros.errors import InputError


def option(default: Any = MISSING, help: str = "", *, low: float | None = None, high: float | None = None,
           above: float | None = None, choices: tuple[Any, ...] | None = None, flag: str | None = None,
           length: int | None = None) -> Any:
    """A dataclass field with its help, bounds (``low``/``high`` inclusive, ``above`` exclusive) and choices.

    ``flag`` renames the command-line flag (default: the field name with dashes);
    ``length`` fixes a tuple's length. Without a default the setting is required.
    """
    metadata = {"help": help, "low": low, "high": high, "above": above, "choices": choices, "flag": flag,
                "length": length}
    if isinstance(default, (list, dict, set)):
        raise TypeError("mutable defaults are not options; use a tuple")
    return dataclasses.field(default=default, metadata=metadata)


def settings(cls: type) -> list[tuple[Field, type]]:
    """The option fields of a dataclass with their resolved types."""
    hints = typing.get_type_hints(cls)
    return [(f, hints[f.name]) for f in dataclasses.fields(cls) if "help" in f.metadata]


def _scalar_type(kind: type) -> type:
    """int, float, str or bool; for tuple[X, ...] the element type."""
    if typing.get_origin(kind) is tuple:
        return typing.get_args(kind)[0]
    if typing.get_origin(kind) is typing.Union or type(kind).__name__ == "UnionType":
        return next(a for a in typing.get_args(kind) if a is not type(None))
    return kind


def _check_value(name: str, value: Any, kind: type, meta: dict[str, Any]) -> Any:
    scalar = _scalar_type(kind)
    values = value if typing.get_origin(kind) is tuple else (value,)
    if typing.get_origin(kind) is tuple:
        if not isinstance(value, (tuple, list)):
            raise InputError(f"{name} must be a list, got {value!r}")
        if meta["length"] is not None and len(value) != meta["length"]:
            raise InputError(f"{name} must hold {meta['length']} values, got {list(value)}")
    checked = []
    for item in values:
        if scalar is float and isinstance(item, int) and not isinstance(item, bool):
            item = float(item)
        if scalar is int and (not isinstance(item, int) or isinstance(item, bool)):
            raise InputError(f"{name} must be an integer, got {item!r}")
        if scalar is float and (not isinstance(item, float) or item != item):
            raise InputError(f"{name} must be a number, got {item!r}")
        if scalar in (str, bool) and not isinstance(item, scalar):
            raise InputError(f"{name} must be a {scalar.__name__}, got {item!r}")
        if meta["choices"] is not None and item not in meta["choices"]:
            raise InputError(f"{name} must be one of {list(meta['choices'])}, got {item!r}")
        if meta["low"] is not None and not item >= meta["low"]:
            raise InputError(f"{name} must be at least {meta['low']}, got {item!r}")
        if meta["high"] is not None and not item <= meta["high"]:
            raise InputError(f"{name} must be at most {meta['high']}, got {item!r}")
        if meta["above"] is not None and not item > meta["above"]:
            raise InputError(f"{name} must be above {meta['above']}, got {item!r}")
        checked.append(item)
    return tuple(checked) if typing.get_origin(kind) is tuple else checked[0]


def _optional(kind: type) -> bool:
    return (typing.get_origin(kind) is typing.Union or type(kind).__name__ == "UnionType") and \
        type(None) in typing.get_args(kind)


def check(instance: Any) -> None:
    """Validate every option of a (frozen) dataclass instance; normalises ints to floats and lists to tuples."""
    for f, kind in settings(type(instance)):
        value = getattr(instance, f.name)
        if value is None and (f.default is None or _optional(kind)):
            continue
        object.__setattr__(instance, f.name, _check_value(f.name, value, kind, dict(f.metadata)))


def from_mapping(cls: type, values: dict[str, Any], what: str) -> Any:
    """An instance of ``cls`` from loose values (a YAML mapping, parsed key=value words): unknown names and
    values of the wrong type are refused as "``what`` NAME=VALUE ...", then the class checks itself."""
    fields = {f.name: kind for f, kind in settings(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise InputError(f"unknown {what}(s) {unknown}; known: {sorted(fields)}")
    values = dict(values)
    for name, value in values.items():  # YAML reads 1e-3 (no dot) as a string
        if _scalar_type(fields[name]) is float and isinstance(value, str):
            try:
                values[name] = float(value)
            except ValueError:
                pass
    try:
        return cls(**values)
    except InputError as error:
        name = next((n for n in values if str(error).startswith(f"{n} ")), None)
        if name is None:
            raise InputError(f"{what}: {error}") from None
        raise InputError(f"{what} {name}={values[name]!r}: {str(error)[len(name) + 1:]}") from None


def _parser(kind: type, scalar: type):
    def parse(text: str):
        try:
            return scalar(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a valid {scalar.__name__}") from None

    if typing.get_origin(kind) is tuple:
        return lambda text: tuple(parse(part) for part in text.split(",") if part)
    return parse


def flag_name(f: Field) -> str:
    return "--" + (f.metadata.get("flag") or f.name.replace("_", "-"))


def add_flags(parser: argparse.ArgumentParser, cls: type, skip: tuple[str, ...] = (),
              only: tuple[str, ...] | None = None) -> None:
    """One flag per option of ``cls`` (or those in ``only``); an unset flag is not passed, so the default holds."""
    for f, kind in settings(cls):
        if f.name in skip or (only is not None and f.name not in only):
            continue
        scalar = _scalar_type(kind)
        text = f.metadata["help"]
        choices = f.metadata["choices"]
        if choices:
            text += f"; one of {', '.join(map(str, choices))}"
        if f.default is MISSING:
            text += " (required)"
        elif f.default is not None and "default:" not in text:  # None: the help says what happens
            shown = ",".join(map(str, f.default)) if isinstance(f.default, tuple) else f.default
            text += f" (default: {shown})"
        if scalar is bool:
            parser.add_argument(flag_name(f), dest=f.name, action=argparse.BooleanOptionalAction,
                                default=argparse.SUPPRESS, help=text)
        else:
            name = scalar.__name__.upper()
            metavar = None if choices else (f"{name}[,{name}...]" if typing.get_origin(kind) is tuple else name)
            parser.add_argument(flag_name(f), dest=f.name, type=_parser(kind, scalar), default=argparse.SUPPRESS,
                                required=f.default is MISSING, metavar=metavar, help=text)


def settings_help(cls: type, title: str) -> str:
    """The options of ``cls`` as a help section (an argparse epilog): name, default, help."""
    lines = [title]
    for f, _ in settings(cls):
        shown = ",".join(map(str, f.default)) if isinstance(f.default, tuple) else f.default
        lines.append(f"  {f.name}={shown!s:<10} {f.metadata['help']}")
    return "\n".join(lines)


def from_flags(cls: type, args: argparse.Namespace, **fixed: Any) -> Any:
    """An instance of ``cls`` from the flags given (and ``fixed`` values); the rest keep their defaults."""
    given = {f.name: getattr(args, f.name) for f, _ in settings(cls) if hasattr(args, f.name)}
    return cls(**{**given, **fixed})

