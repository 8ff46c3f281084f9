"""Parameter declaration: typed by the default, read-only unless dynamic, numbers in an enforced range.

A value the descriptor refuses (out of range, wrong type) raises :class:`ParameterError` naming the
parameter and the reason in one line; the node's main turns it into exit code 2 with that line.
"""

from __future__ import annotations

import math


class ParameterError(ValueError):
    """A parameter with a value the node cannot run with."""

    def __init__(self, name: str, reason: str):
        super().__init__(f'parameter {name}: {reason}')
        self.name = name
        self.reason = reason


def _range_text(lo, hi) -> str:
    return f'[{lo:g}, {hi:g}]' if isinstance(lo, float) else f'[{lo}, {hi}]'


def descriptor(name: str, default, description: str, lo=None, hi=None, step=0, dynamic: bool = False,
               constraints: str = ''):
    """The ParameterDescriptor of :func:`declare` (a range only for numbers, when ``lo`` is given)."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    d = ParameterDescriptor(name=name, description=description, read_only=not dynamic,
                            additional_constraints=constraints)
    if lo is not None and isinstance(default, float):
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=float(step))]
    elif lo is not None and isinstance(default, int) and not isinstance(default, bool):
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=int(step))]
    return d


def declare(node, name: str, default, description: str, lo=None, hi=None, step=0, dynamic: bool = False,
            choices=None):
    """Declare ``name`` (typed by ``default``) and return its value.

    Read-only unless ``dynamic``: the nodes read most parameters once at start, so a later change
    would be silently ignored; rclpy refuses it instead. ``lo``/``hi`` give floats and integers a
    range rclpy enforces, at start and on every change; NaN is refused for a ranged float.
    ``choices`` (strings): the start value must be one of them (named in the descriptor's
    additional_constraints; a later change is the node's to check). A refused start value raises
    :class:`ParameterError`.
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    constraints = ('one of ' + ', '.join(choices)) if choices else ''
    d = descriptor(name, default, description, lo, hi, step, dynamic, constraints)
    try:
        value = node.declare_parameter(name, default, d).value
    except InvalidParameterValueException:
        given = _given(node, name)
        raise ParameterError(name, f'{given!r} is out of range {_range_text(lo, hi)} ({description})') from None
    except InvalidParameterTypeException:
        given = _given(node, name)
        raise ParameterError(name, f'{given!r} is a {_type_name(given)}, expected a {_type_name(default)} '
                                   f'({description})') from None
    if lo is not None and isinstance(value, float) and math.isnan(value):
        raise ParameterError(name, f'NaN is out of range {_range_text(lo, hi)} ({description})')
    if choices and value not in choices:
        raise ParameterError(name, f'{value!r} is not {constraints}')
    return value


def _given(node, name: str):
    """The value given for ``name`` on the command line or in a parameter file (for the message)."""
    override = getattr(node, '_parameter_overrides', {}).get(name)
    return override.value if override is not None else '?'


def _type_name(value) -> str:
    if isinstance(value, bool):
        return 'bool'
    if isinstance(value, int):
        return 'integer'
    if isinstance(value, float):
        return 'float'
    if isinstance(value, str):
        return 'string'
    if isinstance(value, (list, tuple)):
        return 'list'
    return type(value).__name__
