"""Node parameters declared from the library's option dataclasses (``vidpred_ros.options``).

Each option becomes a parameter of the same name, with its default, its help as
the description and its bounds (``descriptor``), so ``ros2 param describe``
shows what the CLI's ``--help`` shows and the two cannot drift.
"""

from __future__ import annotations

import typing
from dataclasses import MISSING
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterUninitializedException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from vidpred_ros.errors import InputError
from vidpred_ros.options import settings

_TYPES = {int: Parameter.Type.INTEGER, float: Parameter.Type.DOUBLE, str: Parameter.Type.STRING,
          bool: Parameter.Type.BOOL}
_ARRAYS = {int: Parameter.Type.INTEGER_ARRAY, float: Parameter.Type.DOUBLE_ARRAY, str: Parameter.Type.STRING_ARRAY,
           bool: Parameter.Type.BOOL_ARRAY}


def descriptor(meta: dict[str, Any], scalar: type, read_only: bool) -> ParameterDescriptor:
    """The option's help as the description; bounds on both sides as the declared range, which ROS enforces,
    and a one-sided or exclusive bound as a constraint in words (a range would show an end of 2**63 - 1 or
    1e308, or a minimum that is refused), which the option's own check enforces."""
    text = meta["help"] + (f"; one of {', '.join(map(str, meta['choices']))}" if meta["choices"] else "")
    result = ParameterDescriptor(description=text, read_only=read_only)
    low, high, above = meta["low"], meta["high"], meta["above"]
    if low is not None and high is not None and scalar in (int, float):
        if scalar is int:
            result.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            result.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high),
                                                              step=0.0)]
    else:
        words = [f"at least {low:g}" if low is not None else "", f"above {above:g}" if above is not None else "",
                 f"at most {high:g}" if high is not None else ""]
        result.additional_constraints = ", ".join(w for w in words if w)
    return result


def declare_options(node: Node, cls: type, read_only: bool = True, skip: tuple[str, ...] = ()) -> Any:
    """Declare ``cls``'s options as parameters and build an instance from their values.

    ``read_only``: the values are read once at start-up, so a later ``ros2 param
    set`` is refused rather than silently ignored. InputError names a bad value.
    """
    values = {}
    for f, kind in settings(cls):
        if f.name in skip:
            continue
        is_array = typing.get_origin(kind) is tuple
        scalar = typing.get_args(kind)[0] if is_array else kind
        if typing.get_origin(kind) is typing.Union or type(kind).__name__ == "UnionType":
            raise TypeError(f"{cls.__name__}.{f.name}: optional options have no ROS parameter type")
        meta = dict(f.metadata)
        if f.default is MISSING:
            node.declare_parameter(f.name, (_ARRAYS if is_array else _TYPES)[scalar],
                                   descriptor(meta, scalar, read_only))
            try:
                value = node.get_parameter(f.name).value
            except ParameterUninitializedException:
                value = None
            if value is None:
                raise InputError(f"parameter {f.name} must be set ({meta['help']})")
        else:
            default = list(f.default) if is_array else f.default
            try:
                value = node.declare_parameter(f.name, default, descriptor(meta, scalar, read_only)).value
            except (InvalidParameterValueException, InvalidParameterTypeException) as error:
                raise InputError(f"parameter {f.name}: {error}") from None
        values[f.name] = tuple(value) if is_array else value
    try:
        return cls(**values)
    except InputError as error:
        raise InputError(f"parameter {error}") from None
