"""
The rig's parameter table: one list that the model, the nodes, the config files and the docs use.

Every physical and operating quantity of the rig is a :class:`Param` here, with its SI unit, a
description, a default and its valid range. ``sim_node`` declares exactly these as ROS parameters,
``config/sim_node.yaml`` and the README table are generated from (and tested against) this list,
and :func:`check_values` is the single place where values are checked one by one
(:func:`gear_rig_sim.model.gear_pair.validate` adds the checks of combinations).

Defaults reproduce Table 1 and section 3 of the paper (an identical pair of 50-tooth spur gears).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

CLUTCH_CONFIGS = ('NC', 'CI', 'CO', 'CB')
EXCITATIONS = ('none', 'driver', 'load', 'both')
INTEGRATORS = ('dp5', 'rk4')


class ParameterError(ValueError):
    """A parameter value that the rig refuses. ``name`` is the parameter, ``reason`` why."""

    def __init__(self, name: str, reason: str):
        super().__init__(f'{name}: {reason}')
        self.name = name
        self.reason = reason


@dataclass(frozen=True)
class Param:
    name: str
    default: Any
    unit: str
    description: str
    minimum: float | None = None
    maximum: float | None = None
    min_exclusive: bool = False
    choices: tuple = ()
    group: str = 'model'           # 'model' (the physics core) or 'node' (sim_node only)
    reinit: bool = False           # a change re-initialises the rig to static equilibrium
    read_only: bool = False        # read once at start (a node's launch settings)

    @property
    def type(self) -> type:
        """Return the value type: bool, int, float, str, or list (a list of strings)."""
        return list if isinstance(self.default, (list, tuple)) else type(self.default)

    def coerce(self, value: Any) -> Any:
        """
        Return ``value`` as this parameter's type, or raise ParameterError.

        Integers are accepted for float parameters, because ``ros2 param set /sim_node
        clutch_stiffness 20000`` sends an integer.
        """
        t = self.type
        if t is bool:
            if isinstance(value, bool):
                return value
            raise ParameterError(self.name, f'expected a bool, got {value!r}')
        if t is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(self.name, f'expected a number, got {value!r}')
            return float(value)
        if t is int:
            if isinstance(value, bool):
                raise ParameterError(self.name, f'expected an integer, got {value!r}')
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            if not isinstance(value, int):
                raise ParameterError(self.name, f'expected an integer, got {value!r}')
            return value
        if t is str:
            if not isinstance(value, str):
                raise ParameterError(self.name, f'expected a string, got {value!r}')
            return value
        if t is list:
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
                raise ParameterError(self.name, f'expected a list of strings, got {value!r}')
            return list(value)
        raise TypeError(t)

    def check(self, value: Any) -> Any:
        """Coerce and range-check one value on its own."""
        v = self.coerce(value)
        if self.choices and v not in self.choices:
            raise ParameterError(self.name, f'{v!r} is not one of {choices_text(self.choices)}')
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if not math.isfinite(v):
                raise ParameterError(self.name, f'{v} is not a finite number')
            if self.minimum is not None:
                if self.min_exclusive and not v > self.minimum:
                    raise ParameterError(
                        self.name, f'{v} must be > {self.minimum:g} {self.unit}'.rstrip())
                if not self.min_exclusive and v < self.minimum:
                    raise ParameterError(
                        self.name, f'{v} must be >= {self.minimum:g} {self.unit}'.rstrip())
            if self.maximum is not None and v > self.maximum:
                raise ParameterError(
                    self.name, f'{v} must be <= {self.maximum:g} {self.unit}'.rstrip())
        return v


_R = 0.07047          # base radius, m (Table 1)
_I = 7.875e-3         # every inertia, kg m^2 (Table 1; section 3 keeps driver and load equal)

PARAMETERS: tuple[Param, ...] = (
    # --- gears (Table 1) ---
    Param('gear1_teeth', 50, '-', 'Number of teeth of gear 1; sets the shaft frequency '
          'omega = 2*pi*mesh_frequency/gear1_teeth', 1, 1000),
    Param('gear1_base_radius', _R, 'm', 'Base circle radius r1 of gear 1', 0.0, 10.0, True),
    Param('gear2_base_radius', _R, 'm', 'Base circle radius r2 of gear 2', 0.0, 10.0, True),
    Param('gear1_inertia', _I, 'kg m^2', 'Mass moment of inertia I1 of gear 1', 0.0, 1e6, True),
    Param('gear2_inertia', _I, 'kg m^2', 'Mass moment of inertia I2 of gear 2', 0.0, 1e6, True),
    Param('driver_inertia', _I, 'kg m^2', 'Inertia Ii of the driver and input shaft', 0.0, 1e6,
          True),
    Param('load_inertia', _I, 'kg m^2', 'Inertia Io of the load and output shaft', 0.0, 1e6, True),
    # --- mesh ---
    Param('backlash', 400e-6, 'm', 'Total backlash 2b along the line of action', 0.0, 0.01),
    Param('mesh_stiffness', 462.1e6, 'N/m', 'Average mesh stiffness k0', 0.0, 1e12, True),
    Param('mesh_stiffness_ratio', 2.0, '-', 'Ratio of double- to single-tooth-contact stiffness '
          'of the rectangular stiffness wave (1 = constant stiffness)', 1.0, 100.0),
    Param('contact_ratio', 1.75, '-', 'Contact ratio; double-tooth contact lasts '
          '(contact_ratio - 1) of each mesh period', 1.0, 2.0),
    Param('mesh_stiffness_harmonics', 5, '-', 'Number R of Fourier terms of k(t) kept '
          '(0 = constant stiffness k0)', 0, 20),
    Param('mesh_damping_ratio', 0.07, '-', 'Mesh damping ratio zeta; '
          'c = 2*zeta*sqrt(k0/(r1^2/I1 + r2^2/I2))', 0.0, 10.0),
    Param('mesh_damping_in_backlash', True, '-', 'Mesh damping acts while the teeth are apart '
          '(as eq. 1 is written); false turns it off inside the gap'),
    # --- one-way clutches ---
    Param('clutch_config', 'NC', '-', 'One-way clutches: NC none, CI at the driver, CO at the '
          'load, CB both', choices=CLUTCH_CONFIGS, reinit=True),
    Param('clutch_stiffness', 15e3, 'N m/rad', 'Engaged clutch stiffness Kc', 0.0, 1e9, True),
    Param('clutch_damping_ratio', 0.07, '-', 'Clutch damping ratio zeta_c; '
          'Cc = 2*zeta_c*sqrt(Kc*Ii)', 0.0, 10.0),
    Param('clutch_torque_clamp', False, '-', 'Forbid negative engaged clutch torque from the '
          'damping term'),
    # --- loads ---
    Param('input_torque', 150.0, 'N m', 'Static input torque Ti; the load torque is '
          'To = (r2/r1)*Ti', 0.0, 1e6),
    # --- excitation ---
    Param('excitation', 'none', '-', 'Where the periodic excitation enters: none, driver, load, '
          'both', choices=EXCITATIONS),
    Param('excitation_amplitude', 3e-6, 'm', 'Excitation amplitude as a tangential displacement; '
          'Theta = amplitude / base radius', 0.0, 0.01),
    Param('excitation_order', 1, '-', 'Order p of the excitation; it runs at p*omega', 1, 100),
    # --- operating point ---
    Param('mesh_frequency', 1000.0, 'Hz', 'Mesh frequency fm (the authoritative speed); input '
          'shaft speed is 60*fm/gear1_teeth rpm', 0.0, 1e6),
    Param('speed_ramp_rate', 0.0, 'Hz/s', 'Rate at which the mesh frequency moves to a new '
          'setting (0 = a step)', 0.0, 1e9),
    # --- integrator ---
    Param('dt', 1e-5, 's', 'Integration step', 0.0, 1e-2, True),
    Param('integrator', 'dp5', '-', 'Fixed-step scheme: dp5 (Dormand-Prince 5th order) or rk4',
          choices=INTEGRATORS),
    Param('fault_dte_limit', 0.01, 'm', 'A |DTE| beyond this is a numerical fault', 0.0, 1.0,
          True),
    Param('fault_velocity_limit', 1e4, 'rad/s', 'A vibration velocity beyond this is a numerical '
          'fault', 0.0, 1e9, True),
    # --- sim_node ---
    Param('steps_per_tick', 1000, '-', 'Integration steps per tick; parameter changes, publishing '
          'and sim control act on tick boundaries', 1, 1_000_000, group='node'),
    Param('real_time_factor', 1.0, '-', 'Pacing of ticks against the wall clock (1 = real time, '
          '0 = as fast as possible)', 0.0, 1000.0, group='node'),
    Param('fast_mode_publish_decimation', 10, '-', 'With real_time_factor 0, joint, mesh and '
          'clutch states and /clock are published every N ticks (DTE batches always every tick)',
          1, 100000, group='node'),
    Param('diagnostics_period', 1.0, 's', 'Wall-clock period of /diagnostics (0 = none)', 0.0,
          3600.0, group='node'),
    Param('paused', False, '-', 'Start (or hold) the simulation paused', group='node'),
    Param('step_ticks', 1, '-', 'Ticks that one call of ~/step advances', 1, 1_000_000,
          group='node'),
)

BY_NAME: dict[str, Param] = {p.name: p for p in PARAMETERS}
MODEL_PARAMETERS = tuple(p for p in PARAMETERS if p.group == 'model')


def defaults(group: str | None = None) -> dict[str, Any]:
    return {p.name: p.default for p in PARAMETERS if group is None or p.group == group}


def model_defaults() -> dict[str, Any]:
    return defaults('model')


def check_values(values: Mapping[str, Any], table: Mapping[str, Param] | None = None
                 ) -> dict[str, Any]:
    """
    Check every value on its own against ``table`` (the sim's by default) and return them coerced.

    Unknown names are errors.
    """
    table = BY_NAME if table is None else table
    out = {}
    for name, value in values.items():
        p = table.get(name)
        if p is None:
            raise ParameterError(name, 'unknown parameter')
        out[name] = p.check(value)
    return out


def choices_text(choices) -> str:
    """``NC, CI, CO, CB``; an empty-string choice shows as ``''``."""
    return ', '.join(repr(c) if c == '' else str(c) for c in choices)


def describe(p: Param) -> str:
    """Return the ParameterDescriptor description: text, unit, range and choices."""
    parts = [p.description]
    if p.unit not in ('-', ''):
        parts.append(f'[{p.unit}]')
    if p.choices:
        parts.append('one of: ' + choices_text(p.choices))
    elif p.minimum is not None or p.maximum is not None:
        lo = '-inf' if p.minimum is None else f'{p.minimum:g}'
        hi = 'inf' if p.maximum is None else f'{p.maximum:g}'
        parts.append(f'range {"(" if p.min_exclusive else "["}{lo}, {hi}]')
    if p.reinit:
        parts.append('(a change re-initialises the rig to static equilibrium)')
    return ' '.join(parts)


def parse_assignment(text: str) -> tuple[str, Any]:
    """Parse ``NAME=VALUE`` as the command-line ``--set`` option gives it."""
    if '=' not in text:
        raise ParameterError(text, 'expected NAME=VALUE')
    name, raw = text.split('=', 1)
    name = name.strip()
    p = BY_NAME.get(name)
    if p is None:
        raise ParameterError(name, 'unknown parameter')
    raw = raw.strip()
    t = p.type
    try:
        if t is bool:
            low = raw.lower()
            if low not in ('true', 'false', '1', '0'):
                raise ValueError
            value: Any = low in ('true', '1')
        elif t is int:
            value = int(raw)
        elif t is float:
            value = float(raw)
        else:
            value = raw
    except ValueError:
        raise ParameterError(name, f'cannot read {raw!r} as {t.__name__}') from None
    return name, p.check(value)
