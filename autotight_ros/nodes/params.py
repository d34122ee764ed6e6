"""Declared, described and validated node parameters.

Each parameter is a :class:`Param` (name, default, description, constraint). ``declare_params``
declares all of them on a node with a ``ParameterDescriptor`` (so ``ros2 param describe`` shows the
description and the constraint), reads the values (defaults, ``--ros-args --params-file`` or
overrides) and raises :class:`ParameterError` naming the first invalid parameter.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Optional, Sequence

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node

from autotight_ros.errors import AutotightError


class ParameterError(AutotightError, ValueError):
    """A node parameter has an invalid value; the message names the parameter."""


@dataclass(frozen=True)
class Param:
    """One node parameter; the type is the type of ``default`` (bool, int, float or str)."""

    name: str
    default: Any
    description: str
    choices: tuple = ()
    greater_than: Optional[float] = None   # exclusive lower bound
    at_least: Optional[float] = None       # inclusive lower bound
    check: Optional[Callable[[Any], Optional[str]]] = None  # returns an error text or None

    def constraint_text(self) -> str:
        parts = []
        if self.choices:
            parts.append("one of " + ", ".join(repr(c) for c in self.choices))
        if self.greater_than is not None:
            parts.append(f"> {self.greater_than:g}")
        if self.at_least is not None:
            parts.append(f">= {self.at_least:g}")
        return "; ".join(parts)

    def validate(self, value: Any) -> None:
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f"parameter '{self.name}' must be finite, got {value}")
        if self.choices and value not in self.choices:
            raise ParameterError(
                f"parameter '{self.name}' must be one of {list(self.choices)}, got {value!r}")
        if self.greater_than is not None and not value > self.greater_than:
            raise ParameterError(
                f"parameter '{self.name}' must be > {self.greater_than:g}, got {value!r}")
        if self.at_least is not None and not value >= self.at_least:
            raise ParameterError(
                f"parameter '{self.name}' must be >= {self.at_least:g}, got {value!r}")
        if self.check is not None:
            problem = self.check(value)
            if problem:
                raise ParameterError(f"parameter '{self.name}' {problem}, got {value!r}")


_TYPE_NAMES = {bool: "a boolean", int: "an integer", float: "a double (write e.g. 1.0)",
               str: "a string"}


def declare_params(node: Node, params: Sequence[Param]) -> dict[str, Any]:
    """Declare ``params`` on ``node``; return ``{name: value}``; ParameterError on a bad value."""
    values: dict[str, Any] = {}
    for p in params:
        descriptor = ParameterDescriptor(description=p.description,
                                         additional_constraints=p.constraint_text(),
                                         read_only=True)
        try:
            node.declare_parameter(p.name, p.default, descriptor)
        except (InvalidParameterTypeException, InvalidParameterValueException) as err:
            raise ParameterError(
                f"parameter '{p.name}' must be {_TYPE_NAMES[type(p.default)]}: {err}") from err
        value = node.get_parameter(p.name).value
        if type(value) is not type(p.default):
            raise ParameterError(
                f"parameter '{p.name}' must be {_TYPE_NAMES[type(p.default)]}, got {value!r}")
        p.validate(value)
        values[p.name] = value
    return values


def positive(name: str, default: float, description: str) -> Param:
    return Param(name, float(default), description, greater_than=0.0)
