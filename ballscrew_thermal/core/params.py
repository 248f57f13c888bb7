# Copyright 2026 The ballscrew_thermal authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Typed, validated parameters of the ball-screw axis and its working conditions.

The machine (paper Tables 1-3) and the working conditions (Tables 4-5) are
frozen dataclasses whose fields carry their SI unit and a plausible range.
They are read from YAML once, by :func:`load_machine` and
:func:`load_conditions`; every value is checked on load, and a bad file gets a
:class:`ParameterError` naming the file, the key and what is wrong (missing,
unknown, wrong type, negative, or of the wrong order of magnitude, which is
how a value given in mm instead of m shows up).

Coordinates (see ``docs/data_contract.md``): the screw coordinate ``s`` runs from
0 at the fixed front (motor) end to ``length_m`` at the rear; the axis
coordinate ``x`` runs over the travel, and the nut covers
``[travel_start_m + x, travel_start_m + x + nut.length_m]``.
"""

from __future__ import annotations

import collections.abc
import dataclasses
from dataclasses import dataclass, field
import importlib.resources
import math
from pathlib import Path
import typing
from typing import Any, Mapping

import yaml

from ballscrew_thermal.core.effect_specs import check_effects
from ballscrew_thermal.core.errors import ParameterError

#: The package whose data holds the shipped config files.
PACKAGE = 'ballscrew_thermal'
#: Plausible cell size of the FDM grid (``quantity(**CELL_SIZE_M, default=...)``).
CELL_SIZE_M = {'unit': 'm', 'lo': 1e-4, 'hi': 0.2, 'doc': 'cell size of the FDM grid'}
#: Most cells of a grid: the run time grows faster than the cell count.
MAX_CELLS = 100_000


def quantity(unit: str, lo: float, hi: float, doc: str, default: Any = dataclasses.MISSING,
             lo_open: bool = False) -> Any:
    """Declare a float field with its unit and plausible range [lo, hi]."""
    meta = {'unit': unit, 'lo': lo, 'hi': hi, 'doc': doc, 'lo_open': lo_open}
    return field(default=default, metadata=meta)


def option(doc: str, default: Any, false_is: str | None = None) -> Any:
    """
    Declare a non-numeric field with a default.

    ``false_is``: the text a boolean false stands for (YAML and ROS read a
    bare ``off`` as false).
    """
    meta = {'doc': doc} if false_is is None else {'doc': doc, 'false_is': false_is}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Screw:
    """Screw shaft geometry (paper Table 1)."""

    length_m: float = quantity('m', 0.1, 20.0, 'full length of the screw shaft')
    diameter_m: float = quantity('m', 0.005, 0.3, 'shaft (equivalent) diameter d')
    lead_m: float = quantity('m', 0.001, 0.1, 'lead P_h: travel per revolution')
    travel_start_m: float = quantity(
        'm', 0.0, 20.0, 'screw coordinate of the nut front edge at axis x = 0')
    travel_m: float = quantity(
        'm', 0.001, 20.0, 'effective moving range of the axis', lo_open=True)


@dataclass(frozen=True)
class Nut:
    """Ball nut (paper Table 1 and Eqs 6-9)."""

    length_m: float = quantity('m', 0.005, 2.0, 'length of the nut L_n')
    preload_n: float = quantity('N', 0.0, 1e5, 'nut preload F_nut_b (Eq 9)', default=0.0)
    axial_load_n: float = quantity('N', 0.0, 1e6, 'axial (feed) force F_nut_a (Eq 8)', default=0.0)
    efficiency: float = quantity(
        '1', 0.5, 1.0, 'transmission efficiency eta (Eqs 8-9)', default=0.95)


@dataclass(frozen=True)
class Material:
    """Screw material (paper Table 2)."""

    density_kg_per_m3: float = quantity('kg/m^3', 1000.0, 25000.0, 'density rho')
    youngs_modulus_pa: float = quantity('Pa', 1e9, 1e12, 'elastic modulus E')
    specific_heat_j_per_kg_k: float = quantity('J/(kg K)', 50.0, 5000.0, 'specific heat c')
    conductivity_w_per_m_k: float = quantity('W/(m K)', 0.1, 1000.0, 'heat conductivity lambda')
    expansion_per_k: float = quantity(
        '1/K', 1e-7, 1e-4, 'coefficient of linear thermal expansion alpha')


@dataclass(frozen=True)
class Bearing:
    """A support bearing: its width on the screw and its friction data (Eqs 1-5)."""

    width_m: float = quantity('m', 0.001, 0.5, 'width of the bearing seat on the screw')
    designation: str = option('catalogue designation', '')
    pitch_diameter_m: float = quantity('m', 0.005, 1.0, 'pitch diameter d_bm', default=0.04)
    rows: float = quantity('1', 1.0, 8.0, 'number of bearings in the set', default=1.0)
    load_factor_f1: float = quantity('1', 0.0, 0.01, 'load-torque factor f_b1 (Eq 3)', default=0.0)
    equivalent_load_n: float = quantity('N', 0.0, 1e6, 'load P_b1 = a F_br + b F_ba (Eq 5)',
                                        default=0.0)
    viscous_factor_f0: float = quantity('1', 0.0, 20.0, 'viscous-torque factor f_b2 (Eq 4)',
                                        default=2.0)
    lubricant_viscosity_cst: float = quantity(
        'cSt', 1.0, 2000.0, 'kinematic viscosity of the lubricant v_b', default=30.0)


@dataclass(frozen=True)
class Boundary:
    """
    Boundary conditions of the FDM model (paper Table 3, x1..x4).

    The heat fluxes are per unit of the shaft's lateral surface under the
    bearing or nut (Eqs 10, 20) at the reference feed; they follow the screw
    speed through Eqs 1-9, and the forced convection coefficient through
    Eq 17 (``h ~ n^(2/3)``).
    """

    q_front_w_per_m2: float = quantity('W/m^2', 0.0, 1e5, 'x1: heat flux of the front bearing')
    q_rear_w_per_m2: float = quantity('W/m^2', 0.0, 1e5, 'x2: heat flux of the rear bearing')
    q_nut_w_per_m2: float = quantity('W/m^2', 0.0, 1e5, 'x3: heat flux of the nut')
    h_forced_w_per_m2_k: float = quantity(
        'W/(m^2 K)', 0.0, 1000.0, 'x4: forced convection coefficient at the reference feed')
    h_free_w_per_m2_k: float = quantity('W/(m^2 K)', 0.0, 100.0,
                                        'free convection coefficient (screw at rest)', default=9.0)
    reference_feed_m_per_min: float = quantity('m/min', 0.01, 200.0,
                                               'feed at which x1..x4 hold', default=5.4)


@dataclass(frozen=True)
class CalibrationBox:
    """
    Bounds ``[low, high]`` of x1..x4 that calibration keeps to.

    The default is paper Eq 35, the prior for the DK-1200; another machine
    may sit outside it, and a fit that ends on a bound is reported and
    refitted in a widened box (:mod:`~ballscrew_thermal.core.calibration`).
    """

    q_front_w_per_m2: tuple[float, float] = option('x1 range [W/m^2]', (1500.0, 2500.0))
    q_rear_w_per_m2: tuple[float, float] = option('x2 range [W/m^2]', (1000.0, 1800.0))
    q_nut_w_per_m2: tuple[float, float] = option('x3 range [W/m^2]', (400.0, 1000.0))
    h_forced_w_per_m2_k: tuple[float, float] = option('x4 range [W/(m^2 K)]', (50.0, 100.0))

    def __post_init__(self) -> None:
        """Check that each range is two finite numbers, 0 <= low < high (x4 within 5..500)."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            ok = isinstance(value, (list, tuple)) and len(value) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                for v in value)
            if not ok or not 0.0 <= value[0] < value[1]:
                raise ParameterError(f'{f.name}: expected [low, high] with 0 <= low < high, '
                                     f'got {value!r}')
            if f.name == 'h_forced_w_per_m2_k' and not 5.0 <= value[0] < value[1] <= 500.0:
                raise ParameterError(f'{f.name}: {value!r} must lie within 5..500 W/(m^2 K) '
                                     '(the convection responses are marched there)')
            object.__setattr__(self, f.name, (float(value[0]), float(value[1])))

    def bounds(self) -> tuple[tuple[float, float], ...]:
        """Return the four ranges in the order x1..x4."""
        return tuple(getattr(self, f.name) for f in dataclasses.fields(self))


@dataclass(frozen=True)
class Installation:
    """How the screw is held (paper Fig. 6)."""

    method: str = option("'fixed_supported' (free growth) or 'fixed_fixed' (pre-stretched)",
                         'fixed_supported')
    prestretch_m: float = quantity(
        'm', 0.0, 0.01, 'pre-stretch of a fixed-fixed screw', default=0.0)

    def __post_init__(self) -> None:
        """Check the method name."""
        if self.method not in ('fixed_supported', 'fixed_fixed'):
            raise ParameterError(
                f"method: '{self.method}' is not one of 'fixed_supported', 'fixed_fixed'")


@dataclass(frozen=True)
class MachineModel:
    """Everything the thermal model needs to know about one axis."""

    screw: Screw
    nut: Nut
    material: Material
    front_bearing: Bearing
    rear_bearing: Bearing
    boundary: Boundary
    boundary_before_optimisation: Boundary | None = None
    installation: Installation = field(default_factory=Installation)
    ambient_c: float = quantity('degC', -50.0, 200.0, 'ambient (boundary) temperature T0',
                                default=20.0)
    initial_c: float | None = quantity(
        'degC', -50.0, 200.0, 'initial screw temperature (default: ambient)', default=None)
    name: str = option('free-text name of the axis', '')
    effects: Mapping[str, Mapping[str, float]] = option(
        'effects added to the paper model: name -> parameters', None)
    calibration_box: CalibrationBox | None = option(
        'bounds of x1..x4 for calibration (default: paper Eq 35)', None)

    def __post_init__(self) -> None:
        """Check the geometric consistency of screw, nut and bearings."""
        s, n = self.screw, self.nut
        end = s.travel_start_m + s.travel_m + n.length_m
        if n.length_m > s.travel_m:
            raise ParameterError(
                f'nut.length_m: {n.length_m:g} m is longer than the travel '
                f'screw.travel_m = {s.travel_m:g} m')
        if s.travel_start_m < self.front_bearing.width_m:
            raise ParameterError(
                f'screw.travel_start_m: {s.travel_start_m} m puts the nut on the front '
                f'bearing (width {self.front_bearing.width_m} m)')
        if end > s.length_m - self.rear_bearing.width_m + 1e-12:
            raise ParameterError(
                f'screw.travel_m: the nut reaches s = {end:g} m at the end of the travel, '
                f'beyond the rear bearing at {s.length_m - self.rear_bearing.width_m:g} m '
                f'(nut {n.length_m} m long, travel {s.travel_m} m from {s.travel_start_m} m)')
        if self.effects is None:
            object.__setattr__(self, 'effects', {})

    @property
    def initial_temperature_c(self) -> float:
        """Return the initial uniform screw temperature [degC]."""
        return self.ambient_c if self.initial_c is None else self.initial_c

    def with_boundary(self, **changes: float) -> 'MachineModel':
        """Return a copy with some boundary values replaced (validated)."""
        return dataclasses.replace(self, boundary=_replace_checked(self.boundary, changes))


@dataclass(frozen=True)
class Segment:
    """
    One segment of a working condition.

    The nut runs back and forth between ``p1_m`` and ``p2_m`` (axis
    coordinate) at ``feed_m_per_min`` for ``duration_s`` (paper Eq 30).
    A segment with zero feed is idle: the nut rests where it is.
    """

    duration_s: float = quantity('s', 0.0, 1e7, 'duration of the segment', lo_open=True)
    feed_m_per_min: float = quantity('m/min', 0.0, 200.0, 'feed rate v', default=0.0)
    p1_m: float = quantity(
        'm', 0.0, 20.0, 'start of the moving range (axis coordinate)', default=0.0)
    p2_m: float = quantity(
        'm', 0.0, 20.0, 'end of the moving range (axis coordinate)', default=0.0)

    def __post_init__(self) -> None:
        """Check the moving range."""
        if self.feed_m_per_min > 0.0 and not self.p2_m > self.p1_m:
            raise ParameterError(
                f'p2_m: a moving segment needs p2_m > p1_m, got p1_m = {self.p1_m}, '
                f'p2_m = {self.p2_m}')

    @property
    def idle(self) -> bool:
        """Tell whether the nut rests in this segment."""
        return self.feed_m_per_min == 0.0


BOUNDARY_OVERRIDES = ('q_front_w_per_m2', 'q_rear_w_per_m2', 'q_nut_w_per_m2',
                      'h_forced_w_per_m2_k')


@dataclass(frozen=True)
class Condition:
    """A working condition: segments played one after the other, and overrides."""

    name: str
    segments: tuple[Segment, ...]
    description: str = ''
    overrides: Mapping[str, float] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        """Total duration of the condition [s]."""
        return float(sum(seg.duration_s for seg in self.segments))

    def apply(self, machine: MachineModel) -> MachineModel:
        """Return the machine with this condition's boundary overrides applied."""
        return machine.with_boundary(**self.overrides) if self.overrides else machine


# --------------------------------------------------------------------------- loading

def _type_name(tp: Any) -> str:
    return getattr(tp, '__name__', str(tp))


def _check_number(value: Any, meta: Mapping[str, Any], where: str) -> float:
    if isinstance(value, str):
        # PyYAML reads YAML 1.1, where '12e-6' (no dot, no sign) is text; YAML 1.2
        # and every user read it as a number.
        try:
            value = float(value)
        except ValueError:
            pass
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f'{where}: expected a number in {meta["unit"]}, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f'{where}: {value} is not a finite number')
    lo, hi = meta['lo'], meta['hi']
    if value < 0.0 and lo >= 0.0:
        raise ParameterError(f'{where}: {value:g} {meta["unit"]} is negative')
    if value < lo or value > hi or (meta.get('lo_open') and value == lo):
        hint = ''
        if meta['unit'] == 'm' and value > hi:
            hint = '; was it given in mm? values are in metres'
        raise ParameterError(
            f'{where}: {value:g} {meta["unit"]} is outside the plausible range '
            f'{lo:g}..{hi:g} {meta["unit"]} ({meta["doc"]}){hint}')
    return value


def from_mapping(cls: type, data: Any, where: str) -> Any:
    """
    Build the dataclass ``cls`` from a YAML mapping, checking every key.

    Parameters
    ----------
    cls
        A dataclass of this module.
    data
        The mapping read from YAML.
    where
        ``'<file>: <key path>'`` prefix used in error messages.

    """
    if not isinstance(data, Mapping):
        at = where if where.endswith(': ') else f'{where}: '
        raise ParameterError(f'{at}expected a mapping of keys, got {data!r}')
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(map(str, data)) - set(fields))
    if unknown:
        raise ParameterError(
            f'{where}: unknown key {unknown[0]!r} (known: {", ".join(sorted(fields))})')
    kwargs: dict[str, Any] = {}
    for name, fld in fields.items():
        key = _join(where, name)
        if name not in data:
            if fld.default is dataclasses.MISSING and fld.default_factory is dataclasses.MISSING:
                raise ParameterError(f'{key}: missing key ({fld.metadata.get("doc", name)})')
            continue
        value = data[name]
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = from_mapping(tp, value, key)
        elif 'unit' in fld.metadata:
            if value is None and fld.default is not None:
                raise ParameterError(f'{key}: expected a number in {fld.metadata["unit"]}, '
                                     'got null')
            kwargs[name] = None if value is None else _check_number(value, fld.metadata, key)
        elif tp is str or tp == 'str':
            if value is False and 'false_is' in fld.metadata:
                value = fld.metadata['false_is']
            if not isinstance(value, str):
                raise ParameterError(f'{key}: expected text, got {value!r}')
            kwargs[name] = value
        elif typing.get_origin(tp) is typing.Union or 'None' in str(tp):
            inner = [a for a in typing.get_args(tp) if a is not type(None)]
            if value is not None and inner and dataclasses.is_dataclass(inner[0]):
                kwargs[name] = from_mapping(inner[0], value, key)
            else:
                kwargs[name] = value
        elif typing.get_origin(tp) is collections.abc.Mapping:  # the effects
            kwargs[name] = _check_effects({} if value is None else value, key)
        else:
            kwargs[name] = value
    try:
        return cls(**kwargs)
    except ParameterError as exc:
        raise ParameterError(_join(where, str(exc))) from None


def _join(where: str, key: str) -> str:
    """Append a key to an error location ``'file: a.b'``."""
    return f'{where}{key}' if where.endswith(': ') else f'{where}.{key}'


def _check_effects(value: Any, where: str) -> dict[str, dict[str, float]]:
    if not isinstance(value, Mapping):
        raise ParameterError(f'{where}: expected a mapping name -> parameters, got {value!r}')
    out: dict[str, dict[str, float]] = {}
    for name, params in value.items():
        if params is None:
            params = {}
        if not isinstance(params, Mapping):
            raise ParameterError(f'{where}.{name}: expected a mapping of parameters')
        checked: dict[str, float] = {}
        for key, val in params.items():
            if isinstance(val, bool) or not isinstance(val, (int, float)) \
                    or not math.isfinite(float(val)):
                raise ParameterError(f'{where}.{name}.{key}: expected a finite number, '
                                     f'got {val!r}')
            checked[str(key)] = float(val)
        out[str(name)] = checked
    check_effects(out, where)
    return out


def _replace_checked(obj: Any, changes: Mapping[str, float]) -> Any:
    fields = {f.name: f for f in dataclasses.fields(obj)}
    checked = {}
    for key, value in changes.items():
        if key not in fields:
            raise ParameterError(f'{key}: unknown {type(obj).__name__} key')
        checked[key] = _check_number(value, fields[key].metadata, key)
    return dataclasses.replace(obj, **checked)


def _read_yaml(path: Path) -> Any:
    try:
        text = Path(path).read_text(encoding='utf-8')
    except FileNotFoundError:
        raise ParameterError(f'{path}: no such file (looked for {Path(path).absolute()})') \
            from None
    except IsADirectoryError:
        raise ParameterError(f'{path}: is a directory, expected a YAML file') from None
    except UnicodeDecodeError as exc:
        raise ParameterError(f'{path}: not UTF-8 text (byte {exc.start}); '
                             'expected a UTF-8 YAML file') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        at = f' at line {mark.line + 1}' if mark is not None else ''
        raise ParameterError(f'{path}: not valid YAML{at}: '
                             f'{getattr(exc, "problem", exc)}') from None
    if data is None:
        raise ParameterError(f'{path}: empty file, expected a mapping of keys')
    return data


def shipped_config_dir() -> Path:
    """
    Return the directory of the config files shipped with the package.

    They are package data (``ballscrew_thermal/config``), found through
    :mod:`importlib.resources` wherever the package is imported from: a
    source tree, an editable or a regular pip install, or a colcon install.
    """
    root = importlib.resources.files(PACKAGE) / 'config'
    if not isinstance(root, Path):
        raise ParameterError(f'{PACKAGE}: its config files are not on the file system '
                             f'({root}); install the package unzipped')
    return root


def default_config(name: str) -> Path:
    """Return the path of a shipped config file (machine, conditions, params file, data set)."""
    path = shipped_config_dir() / name
    if not path.exists():
        raise ParameterError(f'{name}: no such file shipped with {PACKAGE} '
                             f'(looked in {path.parent})')
    return path


#: The shipped machine file every default refers to (the DK-1200 X axis).
DEFAULT_MACHINE_FILE = 'dk1200_x_axis.yaml'


def load_machine(path: str | Path | None = None) -> MachineModel:
    """Load and validate a machine parameter file (default: the DK-1200 X axis)."""
    path = Path(path) if path is not None else default_config(DEFAULT_MACHINE_FILE)
    return machine_from_mapping(_read_yaml(path), str(path))


def machine_from_mapping(data: Any, source: str) -> MachineModel:
    """Build a :class:`MachineModel` from a mapping read from ``source``."""
    return from_mapping(MachineModel, data, f'{source}: ')


def machine_to_mapping(machine: MachineModel) -> dict[str, Any]:
    """Turn a machine model back into the mapping :func:`load_machine` reads."""
    out = dataclasses.asdict(machine)
    out['effects'] = {k: dict(v) for k, v in machine.effects.items()}
    if machine.calibration_box is not None:
        out['calibration_box'] = {k: list(v) for k, v in out['calibration_box'].items()}
    return {k: v for k, v in out.items() if v is not None}


def load_conditions(path: str | Path | None = None) -> dict[str, Condition]:
    """Load and validate a working-conditions file (default: Tables 4 and 5)."""
    path = Path(path) if path is not None else default_config('working_conditions.yaml')
    data = _read_yaml(path)
    where = f'{path}: '
    if not isinstance(data, Mapping):
        raise ParameterError(f'{where}expected a mapping with the key conditions, got {data!r}')
    if 'conditions' not in data:
        raise ParameterError(f'{where}conditions: missing key (a mapping name -> condition)')
    if not isinstance(data['conditions'], Mapping):
        raise ParameterError(f'{where}conditions: expected a mapping name -> condition, '
                             f'got {data["conditions"]!r}')
    unknown = sorted(set(data) - {'conditions'})
    if unknown:
        raise ParameterError(f'{where}unknown key {unknown[0]!r} (known: conditions)')
    out: dict[str, Condition] = {}
    for name, cond in data['conditions'].items():
        key = f'{where}conditions.{name}'
        if not isinstance(cond, Mapping):
            raise ParameterError(f'{key}: expected a mapping with segments')
        extra = sorted(set(cond) - {'segments', 'description', 'overrides'})
        if extra:
            raise ParameterError(f'{key}: unknown key {extra[0]!r} '
                                 f'(known: description, overrides, segments)')
        segs = cond.get('segments')
        if not isinstance(segs, list) or not segs:
            raise ParameterError(f'{key}.segments: missing key or empty list')
        segments = tuple(from_mapping(Segment, seg, f'{key}.segments[{i}]')
                         for i, seg in enumerate(segs))
        overrides = cond.get('overrides') or {}
        if not isinstance(overrides, Mapping):
            raise ParameterError(f'{key}.overrides: expected a mapping')
        meta = {f.name: f.metadata for f in dataclasses.fields(Boundary)}
        checked = {}
        for okey, val in overrides.items():
            if okey not in BOUNDARY_OVERRIDES:
                raise ParameterError(f'{key}.overrides: unknown key {okey!r} '
                                     f'(known: {", ".join(BOUNDARY_OVERRIDES)})')
            checked[okey] = _check_number(val, meta[okey], f'{key}.overrides.{okey}')
        description = cond.get('description', '')
        if not isinstance(description, str):
            raise ParameterError(f'{key}.description: expected text')
        out[str(name)] = Condition(str(name), segments, description, checked)
    return out


def check_cell_size(dx_m: float, length_m: float, where: str = 'dx_m') -> float:
    """Check a cell size against :data:`CELL_SIZE_M` and :data:`MAX_CELLS`."""
    dx_m = _check_number(dx_m, CELL_SIZE_M, where)
    cells = round(length_m / dx_m)
    if cells > MAX_CELLS:
        raise ParameterError(
            f'{where}: {dx_m:g} m cuts the {length_m:g} m screw into {cells} cells, more than '
            f'{MAX_CELLS} (the run time grows faster than the cell count); use at least '
            f'{length_m / MAX_CELLS:g} m')
    return dx_m


def check_condition(condition: Condition, machine: MachineModel, source: str = '') -> None:
    """Check that a condition's moving ranges lie within the machine's travel."""
    for i, seg in enumerate(condition.segments):
        for key in ('p1_m', 'p2_m'):
            val = getattr(seg, key)
            if val > machine.screw.travel_m + 1e-12:
                raise ParameterError(
                    f'{source}conditions.{condition.name}.segments[{i}].{key}: {val:g} m is '
                    f'beyond the travel of {machine.screw.travel_m:g} m')
