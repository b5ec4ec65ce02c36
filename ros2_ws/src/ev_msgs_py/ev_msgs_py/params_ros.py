"""Declare a core parameter section on a node: ROS parameters with descriptors and ranges.

``<section>_params`` names a built-in set or a YAML file; each ``<section>.<key>`` is declared
with that set's value as default, so ``--params-file pmsm2.yaml`` (``/**: ros__parameters:
motor: ...``) or ``-p motor.ra_ohm:=0.02`` override single values. The result is validated by the
core schema, so a bad value is refused with the key and the allowed range.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable, Iterable, Mapping

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rclpy.parameter import Parameter

from ev_core import params as P

_LOADERS = {'motor': P.load_motor, 'inverter': P.load_inverter, 'vehicle': P.load_vehicle,
            'battery': P.load_battery}


def descriptor(field: P.Field, description: str, read_only: bool = True) -> ParameterDescriptor:
    d = ParameterDescriptor(description=description, read_only=read_only)
    if field.kind == 'float':
        d.type = ParameterType.PARAMETER_DOUBLE
        d.floating_point_range = [FloatingPointRange(
            from_value=float(field.lo if field.lo is not None else -1e300),
            to_value=float(field.hi if field.hi is not None else 1e300), step=0.0)]
    elif field.kind == 'int':
        d.type = ParameterType.PARAMETER_INTEGER
        d.integer_range = [IntegerRange(from_value=int(field.lo), to_value=int(field.hi), step=1)]
    else:
        d.type = ParameterType.PARAMETER_STRING
    return d


def declare_section(node, section: str, default_set: str, prefix: str | None = None):
    """Declare ``<prefix>_params`` and ``<prefix>.<key>``; return the validated dataclass."""
    prefix = prefix or section
    base_name = node.declare_parameter(
        f'{prefix}_params', default_set,
        ParameterDescriptor(description=f'{section} parameter set: built-in name or path to a YAML file',
                            read_only=True)).value
    base = _LOADERS[section](base_name)
    _, schema = P.SCHEMAS[section]
    values = {}
    for key, field in schema.items():
        default = getattr(base, key)
        values[key] = node.declare_parameter(
            f'{prefix}.{key}', default, descriptor(field, f'{field.description} ({field.range_text()})')).value
    return P.build(section, values, source=f'node {node.get_fully_qualified_name()} parameters')


def as_dict(obj) -> dict:
    return dataclasses.asdict(obj)


def float_param(node, name: str, default: float, text: str, lo: float, hi: float, read_only: bool = True) -> float:
    """Declare a double parameter with a range; returns its value."""
    d = ParameterDescriptor(description=f'{text} ([{lo:g}, {hi:g}])', read_only=read_only,
                            type=ParameterType.PARAMETER_DOUBLE,
                            floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)])
    return float(node.declare_parameter(name, float(default), d).value)


def tunable(node, names: Iterable[str], apply: Callable[[dict], None],
            check: Callable[[Mapping[str, float]], str | None] | None = None) -> None:
    """Let the declared double parameters ``names`` (declared with read_only=False) be set at runtime.

    rclpy itself refuses a wrong type, a value outside the declared range (it lets values within
    a 1e-6 relative tolerance of an edge through) and read-only parameters. On top of that a new
    value must be finite and inside the declared range exactly, and ``check`` (given all the
    values as they would be after the set) may refuse a combination by returning the reason. A
    refused set answers with the reason and keeps the old values. An integer is taken as the
    double it names (``ros2 param set /vcu kp_nm_per_mps 100``). Accepted values are passed to
    ``apply({name: value})`` after rclpy has stored them.
    """
    names = tuple(names)
    ranges = {}
    for n in names:
        d = node.describe_parameter(n)
        if d.read_only or d.type != ParameterType.PARAMETER_DOUBLE or not d.floating_point_range:
            raise ValueError(f'{n}: a tunable parameter must be a writable double with a range')
        r = d.floating_point_range[0]
        ranges[n] = (min(r.from_value, r.to_value), max(r.from_value, r.to_value))

    def as_double(params):
        return [Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
                if p.name in names and p.type_ == Parameter.Type.INTEGER else p for p in params]

    def validate(params) -> SetParametersResult:
        new = {n: node.get_parameter(n).value for n in names}
        for p in params:
            if p.name not in names:
                continue
            lo, hi = ranges[p.name]
            old = node.get_parameter(p.name).value
            if p.type_ != Parameter.Type.DOUBLE:
                return SetParametersResult(successful=False, reason=(
                    f'{p.name}: expected a double, got {p.type_.name.lower()} {p.value!r}; kept {old!r}'))
            if not (math.isfinite(p.value) and lo <= p.value <= hi):
                return SetParametersResult(successful=False, reason=(
                    f'{p.name}: expected a finite number in [{lo:g}, {hi:g}], got {p.value!r}; kept {old!r}'))
            new[p.name] = p.value
        reason = check(new) if check is not None else None
        if reason:
            return SetParametersResult(successful=False, reason=f'{reason}; kept the old values')
        return SetParametersResult(successful=True)

    def applied(params) -> None:
        new = {p.name: float(p.value) for p in params if p.name in names}
        if new:
            apply(new)

    node.add_pre_set_parameters_callback(as_double)
    node.add_on_set_parameters_callback(validate)
    node.add_post_set_parameters_callback(applied)
