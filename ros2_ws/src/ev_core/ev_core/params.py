"""Parameter sets: dataclasses, schemas with allowed ranges, and YAML loading with line numbers.

Files are ROS 2 parameter files (``/**: ros__parameters: <section>: {...}``) so a node can take
them with ``--ros-args --params-file``. Each section (motor, inverter, vehicle, battery) has a
schema: key -> (kind, lower bound, upper bound, description). Every error names the file, the
line, the key and the allowed range.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import yaml


class ParameterError(ValueError):
    """Invalid parameter value or file. The message names file, line, key and allowed range."""


# kind: 'float' | 'int' | 'str'; lo/hi inclusive unless noted by the open flags.
@dataclass(frozen=True)
class Field:
    kind: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    description: str = ''

    def range_text(self) -> str:
        if self.kind == 'str':
            return 'a string'
        lo = '-inf' if self.lo is None else f'{self.lo:g}'
        hi = 'inf' if self.hi is None else f'{self.hi:g}'
        left = '(' if self.lo_open or self.lo is None else '['
        right = ')' if self.hi_open or self.hi is None else ']'
        kind = 'an integer' if self.kind == 'int' else 'a number'
        return f'{kind} in {left}{lo}, {hi}{right}'

    def check(self, value: Any) -> Any:
        """Return the value converted to its kind, or raise ValueError with the reason."""
        try:
            return self._check(value)
        except ValueError:
            text = repr(value)
            text = text if len(text) <= 60 else f'{text[:40]}...({len(text)} characters)'
            raise ValueError(f'expected {self.range_text()}, got {text}') from None

    def _check(self, value: Any) -> Any:
        if self.kind == 'str':
            if not isinstance(value, str) or not value:
                raise ValueError(f'expected {self.range_text()}, got {value!r}')
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'expected {self.range_text()}, got {value!r}')
        if self.kind == 'int':
            if isinstance(value, float) and not value.is_integer():   # also nan, inf
                raise ValueError(f'expected {self.range_text()}, got {value!r}')
            value = int(value)          # a huge int stays exact and is compared exactly below
        else:
            try:
                value = float(value)
            except OverflowError:       # an int beyond the float range
                raise ValueError(f'expected {self.range_text()}, got {value!r}') from None
            if not math.isfinite(value):
                raise ValueError(f'expected {self.range_text()}, got {value!r}')
        if self.lo is not None and (value < self.lo or (self.lo_open and value == self.lo)):
            raise ValueError(f'expected {self.range_text()}, got {value!r}')
        if self.hi is not None and (value > self.hi or (self.hi_open and value == self.hi)):
            raise ValueError(f'expected {self.range_text()}, got {value!r}')
        return value


def _pos(desc: str, hi: float | None = None) -> Field:
    return Field('float', 0.0, hi, lo_open=True, description=desc)


def _nonneg(desc: str, hi: float | None = None) -> Field:
    return Field('float', 0.0, hi, description=desc)


@dataclass(frozen=True)
class PmsmParams:
    """Surface PMSM (paper Table 3). R_i = ri0 + ri_slope * w_e (w_e electrical rad/s)."""
    name: str = 'pmsm1'
    pole_pairs: int = 23
    ra_ohm: float = 0.031
    ri0_ohm: float = 1.5
    ri_slope_ohm_s_per_rad: float = 0.006
    ld_h: float = 7.6e-5
    lq_h: float = 7.6e-5
    psi_f_wb: float = 0.0204
    friction_torque_nm: float = 0.2
    max_torque_nm: float = 80.0
    max_speed_rpm: float = 500.0
    max_power_w: float = 2000.0

    @property
    def max_speed_radps(self) -> float:
        return self.max_speed_rpm * 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class InverterParams:
    """MOSFET two-level inverter (paper Table 2)."""
    diode_drop_v: float = 1.3
    rds_on_ohm: float = 5.6e-3
    diode_resistance_ohm: float = 1.0e-4
    dead_time_s: float = 3.0e-6
    switching_frequency_hz: float = 16000.0
    k_on_j_per_a: float = 5.48e-5
    k_off_j_per_a: float = 1.62e-5


@dataclass(frozen=True)
class VehicleParams:
    """Vehicle road load (paper Table 1) and brake blending."""
    mass_kg: float = 660.0
    wheel_radius_m: float = 0.25
    rolling_coefficient: float = 0.014
    drag_coefficient: float = 0.4
    frontal_area_m2: float = 1.4
    air_density_kg_per_m3: float = 1.29
    gravity_mps2: float = 9.81
    regen_share: float = 0.3


@dataclass(frozen=True)
class BatteryParams:
    """Battery pack (paper Sec. 4.1): Thevenin source with ohmic resistance."""
    open_circuit_voltage_v: float = 53.0
    capacity_ah: float = 60.0
    internal_resistance_ohm: float = 0.018
    initial_soc: float = 0.9


SCHEMAS: dict[str, tuple[type, dict[str, Field]]] = {
    'motor': (PmsmParams, {
        'name': Field('str', description='motor name'),
        'pole_pairs': Field('int', 1, 200, description='pole pairs n_p'),
        'ra_ohm': _pos('armature resistance R_a', 10.0),
        'ri0_ohm': _pos('iron-loss resistance at standstill', 1e4),
        'ri_slope_ohm_s_per_rad': _nonneg('iron-loss resistance slope per electrical rad/s', 10.0),
        'ld_h': _pos('d-axis inductance', 1.0),
        'lq_h': _pos('q-axis inductance', 1.0),
        'psi_f_wb': _pos('PM flux linkage', 10.0),
        'friction_torque_nm': _nonneg('friction torque', 1e3),
        'max_torque_nm': _pos('maximum output torque', 1e5),
        'max_speed_rpm': _pos('rated maximum speed', 1e6),
        'max_power_w': _pos('maximum output power', 1e8),
    }),
    'inverter': (InverterParams, {
        'diode_drop_v': _nonneg('body-diode forward drop U_f', 100.0),
        'rds_on_ohm': _nonneg('MOSFET on-resistance R_ds', 10.0),
        'diode_resistance_ohm': _nonneg('body-diode resistance R_ak', 10.0),
        'dead_time_s': Field('float', 0.0, 1e-3, description='dead time t_d'),
        'switching_frequency_hz': _pos('switching frequency f_s', 1e7),
        'k_on_j_per_a': _nonneg('turn-on energy per ampere', 1.0),
        'k_off_j_per_a': _nonneg('turn-off energy per ampere', 1.0),
    }),
    'vehicle': (VehicleParams, {
        'mass_kg': _pos('vehicle mass', 1e6),
        'wheel_radius_m': _pos('wheel radius', 10.0),
        'rolling_coefficient': _nonneg('rolling resistance coefficient', 1.0),
        'drag_coefficient': _nonneg('aerodynamic drag coefficient', 10.0),
        'frontal_area_m2': _nonneg('frontal area', 100.0),
        'air_density_kg_per_m3': _nonneg('air density', 10.0),
        'gravity_mps2': _pos('gravitational acceleration', 100.0),
        'regen_share': Field('float', 0.0, 1.0, description='share of braking torque asked of the motors'),
    }),
    'battery': (BatteryParams, {
        'open_circuit_voltage_v': _pos('open-circuit voltage', 1e5),
        'capacity_ah': _pos('capacity', 1e6),
        'internal_resistance_ohm': _pos('internal resistance', 100.0),
        'initial_soc': Field('float', 0.0, 1.0, description='initial state of charge'),
    }),
}

BUILTIN_MOTORS = ('pmsm1', 'pmsm2')


def config_dir() -> Path:
    """Directory of the shipped parameter files (inside the package, so it works uninstalled)."""
    return Path(str(resources.files('ev_core') / 'config'))


def closest(name: Any, candidates) -> str | None:
    """The candidate most like ``name`` (a misspelling), or None."""
    hit = difflib.get_close_matches(str(name), [str(c) for c in candidates], n=1, cutoff=0.6)
    return hit[0] if hit else None


def _did_you_mean(name: Any, candidates) -> str:
    guess = closest(name, candidates)
    return f"did you mean '{guess}'? " if guess else ''


@dataclass
class _Layout:
    """Where things are in a YAML file (1-based lines), from its node tree."""
    top: dict[str, int] = dataclasses.field(default_factory=dict)          # top-level keys
    keys: dict[str, int] = dataclasses.field(default_factory=dict)         # keys of the section
    section: int | None = None                                             # the section's own key
    duplicate: tuple[str, int, int] | None = None                          # (dotted key, line, first line)


def _layout(text: str, section: str) -> _Layout:
    out = _Layout()
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return out
    seen: set[int] = set()           # aliased nodes are walked once (no exponential 'billion laughs')

    def walk(node: Any, path: tuple[str, ...], inside: bool) -> None:
        if not isinstance(node, yaml.MappingNode) or id(node) in seen:
            return
        seen.add(id(node))
        first: dict[str, int] = {}
        for key_node, value_node in node.value:
            key = str(getattr(key_node, 'value', ''))
            line = key_node.start_mark.line + 1
            if key in first and out.duplicate is None:
                out.duplicate = ('.'.join(path[-1:] + (key,)) if inside else key, line, first[key])
            first.setdefault(key, line)
            if not path:
                out.top.setdefault(key, line)
            if inside:
                out.keys.setdefault(key, line)
            elif key == section and len(path) >= 1 and path[-1] == 'ros__parameters':
                out.section = out.section or line
                walk(value_node, path + (key,), True)
            else:
                walk(value_node, path + (key,), False)

    walk(root, (), False)
    return out


def _section_values(doc: Any, section: str) -> Mapping[str, Any] | None:
    """``section`` under ``<node>: ros__parameters:``, or None."""
    if not isinstance(doc, Mapping):
        return None
    for value in doc.values():
        if isinstance(value, Mapping) and isinstance(value.get('ros__parameters'), Mapping):
            found = value['ros__parameters'].get(section)
            if isinstance(found, Mapping):
                return found
    return None


def _find_section(doc: Any, section: str, path: Path, layout: _Layout) -> Mapping[str, Any]:
    """The section's values; a ParameterError names the file and line if the file has another form."""
    form = f"expected '/**:' then 'ros__parameters:' then '{section}:' with one key per line"
    if doc is None:
        raise ParameterError(f'{path}: empty parameter file ({form})')
    if not isinstance(doc, Mapping):
        raise ParameterError(f'{path}:1: not a ROS 2 parameter file: the top level is a '
                             f'{type(doc).__name__}, not a mapping ({form})')
    nodes = [v['ros__parameters'] for v in doc.values()
             if isinstance(v, Mapping) and 'ros__parameters' in v]
    if not nodes:
        key = next(iter(doc), None)
        line = f':{layout.top[str(key)]}' if str(key) in layout.top else ''
        raise ParameterError(f"{path}{line}: not a ROS 2 parameter file: no '<node>: ros__parameters:' "
                             f"(top-level keys: {', '.join(map(str, doc))}; {form})")
    found: list[str] = []
    for params in nodes:
        if isinstance(params, Mapping):
            if section in params:
                values = params[section]
                if not isinstance(values, Mapping):
                    line = f':{layout.section}' if layout.section else ''
                    raise ParameterError(f"{path}{line}: '{section}' must be a mapping of keys to values, "
                                         f"got {values!r} ({form})")
                return values
            found.extend(map(str, params))
    guess = closest(section, found)
    hint = f"; is '{guess}' a misspelling of '{section}'?" if guess else ''
    raise ParameterError(f"{path}: no '{section}' section (expected '/**: ros__parameters: {section}: ...'; "
                         f"found: {', '.join(found) or 'nothing'}{hint})")


def build(section: str, values: Mapping[str, Any], *, source: str = '<dict>',
          lines: Mapping[str, int] | None = None, partial: bool = True) -> Any:
    """Validate ``values`` against the section schema and build the dataclass.

    Keys not given keep their defaults when ``partial``; unknown keys are an error.
    """
    if section not in SCHEMAS:
        raise ParameterError(f"{source}: unknown parameter section '{section}' "
                             f"({_did_you_mean(section, SCHEMAS)}sections: {', '.join(SCHEMAS)})")
    cls, schema = SCHEMAS[section]
    lines = lines or {}
    if not isinstance(values, Mapping):
        raise ParameterError(f"{source}: '{section}' must be a mapping of keys to values, got {values!r}")
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        where = f'{source}:{lines[str(key)]}' if str(key) in lines else source
        if key not in schema:
            allowed = ', '.join(sorted(schema))
            raise ParameterError(f"{where}: unknown key '{section}.{key}' "
                                 f"({_did_you_mean(key, schema)}allowed keys: {allowed})")
        try:
            kwargs[key] = schema[key].check(value)
        except ValueError as exc:
            raise ParameterError(f"{where}: '{section}.{key}': {exc} ({schema[key].description})") from None
    if not partial:
        missing = sorted(set(schema) - set(kwargs))
        if missing:
            raise ParameterError(f"{source}: missing keys in '{section}': {', '.join(missing)}")
    return cls(**kwargs)


def load_section(path: str | Path, section: str) -> Any:
    """Load one section of a parameter file into its dataclass, validated."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ParameterError(f'{path}: parameter file not found') from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f'{path}: cannot read parameter file: {exc}') from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        line = f':{mark.line + 1}' if mark is not None else ''
        problem = str(getattr(exc, 'problem', None) or exc).removeprefix('but ')
        context = getattr(exc, 'context', None)
        context = f' ({context})' if context else ''
        raise ParameterError(f'{path}{line}: invalid YAML: {problem}{context}') from None
    layout = _layout(text, section)
    if layout.duplicate is not None:
        key, line, first = layout.duplicate
        raise ParameterError(f"{path}:{line}: duplicate key '{key}' (first at line {first}; "
                             f"YAML would silently keep the last)")
    values = _find_section(doc, section, path, layout)
    return build(section, values, source=str(path), lines=layout.keys)


def resolve_file(name_or_path: str | Path, default_section: str) -> Path:
    """A built-in name ('pmsm1', 'inverter', ...) or a path to a user's file."""
    text = str(name_or_path)
    builtin = config_dir() / f'{text}.yaml'
    if '/' not in text and not text.endswith(('.yaml', '.yml')):
        if builtin.is_file():
            return builtin
        known = sorted(p.stem for p in config_dir().glob('*.yaml')
                       if _section_values(yaml.safe_load(p.read_text()), default_section) is not None)
        raise ParameterError(f"unknown {default_section} '{text}' (built-in: {', '.join(known)}; "
                             f"{_did_you_mean(text, known)}or give a path to a .yaml file)")
    return Path(text)


def load_motor(name_or_path: str | Path) -> PmsmParams:
    return load_section(resolve_file(name_or_path, 'motor'), 'motor')


def load_inverter(name_or_path: str | Path = 'inverter') -> InverterParams:
    return load_section(resolve_file(name_or_path, 'inverter'), 'inverter')


def load_vehicle(name_or_path: str | Path = 'vehicle') -> VehicleParams:
    return load_section(resolve_file(name_or_path, 'vehicle'), 'vehicle')


def load_battery(name_or_path: str | Path = 'battery') -> BatteryParams:
    return load_section(resolve_file(name_or_path, 'battery'), 'battery')


def as_dict(params: Any) -> dict[str, Any]:
    return dataclasses.asdict(params)
