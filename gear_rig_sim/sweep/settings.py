"""
The sweep node's settings: its parameter table and the checked configuration, without ROS.

``sweep_node`` declares exactly :data:`PARAMETERS` (through ``nodes/ros_params.py``), its docs
table is generated from them, and :func:`make_config` turns a complete set of values into a
:class:`SweepConfig` or raises :class:`ParameterError` naming the parameter. The grid is checked
by :func:`gear_rig_sim.sweep.grid.sweep_plan`, the same validator ``batch_sweep`` uses.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..model.params import (BY_NAME as SIM_PARAMETERS, CLUTCH_CONFIGS, EXCITATIONS, Param,
                            ParameterError, check_values, parse_assignment)
from ..response.point import AnalysisSettings
from ..response.sidefile import side_file_path
from .grid import DIRECTIONS, PAPER, check_windows, sweep_plan
from .ticks import MAX_TICK_STEPS

SPEED_UNITS = ('hz', 'rpm')
MODES = ('stepped', 'live')

#: Parameters of the sim that the sweep itself commands; sim_parameters may not name them.
SWEEP_OWNED = {
    'mesh_frequency': 'set by the sweep grid (f_start, f_stop, ratio)',
    'speed_ramp_rate': 'the sweep steps the speed (it sets 0 and restores the old value)',
    'steps_per_tick': 'the sweep sizes ticks to its windows',
    'step_ticks': 'the sweep sets it for every ~/step call',
    'paused': 'the sweep pauses the sim (and restores the old value)',
    'real_time_factor': 'the sweep sets 0 while it steps (and restores the old value)',
}

_F_MAX = SIM_PARAMETERS['mesh_frequency'].maximum

PARAMETERS: tuple[Param, ...] = (
    Param('sim_node', '/sim_node', '-', 'Fully qualified name of the sim node to sweep; its '
          'services are <name>/pause, /step, /reset and its dte_batch topic is in its namespace',
          group='sweep'),
    Param('f_start', PAPER.f_start, 'Hz or rpm', 'First (lowest) speed of the grid (mesh '
          'frequency, or input shaft speed with speed_unit rpm)', 0.0, _F_MAX, True,
          group='sweep'),
    Param('f_stop', PAPER.f_stop, 'Hz or rpm', 'Last (highest) speed of the grid, at least '
          'f_start', 0.0, _F_MAX, True, group='sweep'),
    Param('ratio', PAPER.ratio, '-', 'Constant ratio between neighbouring points, > 1 (ignored '
          'when points >= 2)', 1.0, 100.0, group='sweep'),
    Param('points', 0, '-', 'Points per direction, log-spaced from f_start to f_stop; 0 uses '
          'ratio instead', 0, 100_000, group='sweep'),
    Param('speed_unit', 'hz', '-', 'Unit of f_start and f_stop: hz (mesh frequency) or rpm '
          '(input shaft speed, mesh frequency = rpm * gear1_teeth / 60)', choices=SPEED_UNITS,
          group='sweep'),
    Param('direction', 'updown', '-', 'up, down, or updown (the down branch starts where the up '
          'branch ended)', choices=DIRECTIONS, group='sweep'),
    Param('settle_steps', PAPER.settle_steps, 'steps', 'Integration steps discarded after each '
          'speed change', 0, 10**12, group='sweep'),
    Param('average_steps', PAPER.average_steps, 'steps', 'Integration steps of each measured '
          'window; one tick of the sim', 1, MAX_TICK_STEPS, group='sweep'),
    Param('mode', 'stepped', '-', "stepped: the sim is paused and stepped, and the results are "
          "bit for bit batch_sweep's; live: the sim plays at its own pace and each point is "
          'measured from the first tick at the new speed (windows must then be whole ticks of '
          'the sim)', choices=MODES, group='sweep'),
    Param('excitation', '', '-', "Excitation to command ('' keeps the sim's)",
          choices=('',) + EXCITATIONS, group='sweep'),
    Param('excitation_amplitude', -1.0, 'm', "Excitation amplitude to command (negative keeps "
          "the sim's)", -1.0, SIM_PARAMETERS['excitation_amplitude'].maximum, group='sweep'),
    Param('clutch_config', '', '-', "Clutch configuration to command ('' keeps the sim's)",
          choices=('',) + CLUTCH_CONFIGS, group='sweep'),
    Param('sim_parameters', [], '-', "Other sim parameters to set before the sweep, as "
          "NAME=VALUE with the sim's names (e.g. backlash=0.0002, clutch_stiffness=20000)",
          group='sweep'),
    Param('output_dir', '.', '-', 'Directory of the CSV and the JSON summary', group='sweep'),
    Param('output_name', 'sweep', '-', 'File stem: <output_dir>/<output_name>.csv and .json',
          group='sweep'),
    Param('overwrite', False, '-', 'Replace an existing <output_name>.csv; false refuses to start '
          'a sweep that would overwrite one', group='sweep'),
    Param('analysis', True, '-', 'Order spectra and the response class of every point (the CSV '
          'columns after status, and <output_name>_spectra.npz), as batch_sweep computes them; '
          'false writes the classic columns only', group='sweep'),
    Param('poincare_periods', AnalysisSettings().poincare_periods, 'periods', 'Forcing periods '
          'of the Poincare section that classifies each point (with analysis)', 2, 100_000,
          group='sweep'),
    Param('autostart', True, '-', 'Start the sweep as soon as the node is up', group='sweep'),
    Param('running', False, '-', 'True while a sweep runs. Set it true to start one, false to '
          'stop it (as ~/start and ~/stop); the node sets it itself when a sweep starts and ends',
          group='sweep'),
    Param('exit_when_done', True, '-', 'Exit when the sweep ends (code 0 done, 1 failed, '
          '3 stopped); false keeps the node up for ~/start', group='sweep'),
    Param('point_timeout', 60.0, 's', 'Wall time one point may take before the sweep fails',
          0.0, 1e6, True, group='sweep'),
    Param('sim_timeout', 30.0, 's', 'Wall time to wait for the sim node to appear', 0.0, 1e6,
          True, group='sweep'),
)
BY_NAME: dict[str, Param] = {p.name: p for p in PARAMETERS}


@dataclass
class SweepConfig:
    """Validated sweep settings (the node's parameters)."""

    sim_node: str
    f_start: float
    f_stop: float
    ratio: float
    points: int
    speed_unit: str
    direction: str
    settle_steps: int
    average_steps: int
    sim_values: dict = field(default_factory=dict)     # what is set on the sim before the sweep
    sim_parameters: list = field(default_factory=list)
    output_dir: str = '.'
    output_name: str = 'sweep'
    point_timeout: float = 60.0
    sim_timeout: float = 30.0
    mode: str = 'stepped'
    overwrite: bool = False
    analysis: AnalysisSettings | None = None

    @property
    def csv_path(self) -> Path:
        return Path(self.output_dir) / f'{self.output_name}.csv'

    @property
    def json_path(self) -> Path:
        return Path(self.output_dir) / f'{self.output_name}.json'

    @property
    def side_path(self) -> Path:
        """Return the analysis side file, named as batch_sweep names it beside its CSV."""
        return side_file_path(self.csv_path)

    def plan(self, teeth: int) -> list[tuple[str, float]]:
        """
        Return the points in mesh frequency.

        Speeds in rpm are converted with the sim's gear1_teeth.
        """
        scale = teeth / 60.0 if self.speed_unit == 'rpm' else 1.0
        return sweep_plan(self.f_start * scale, self.f_stop * scale, self.ratio, self.direction)


def resolve_node_name(name: str, namespace: str) -> str:
    name = name.strip().rstrip('/')
    if not name:
        raise ParameterError('sim_node', 'is empty')
    if not name.startswith('/'):
        name = namespace.rstrip('/') + '/' + name
    if not re.fullmatch(r'(/[A-Za-z_][A-Za-z0-9_]*)+', name):
        raise ParameterError('sim_node', f'{name!r} is not a valid node name')
    return name


def _sim_values(v: Mapping[str, Any]) -> tuple[dict, list]:
    """Return what the sweep sets on the sim: sim_parameters plus the shorthands, checked."""
    sim_values: dict = {}
    texts = [t for t in v['sim_parameters'] if t.strip()]
    for text in texts:
        try:
            name, value = parse_assignment(text)
        except ParameterError as exc:
            raise ParameterError('sim_parameters', f'{text!r}: {exc}') from None
        if name in SWEEP_OWNED:
            raise ParameterError('sim_parameters', f'{name}: {SWEEP_OWNED[name]}')
        if name in sim_values:
            raise ParameterError('sim_parameters', f'{name} given twice')
        sim_values[name] = value
    for name in ('clutch_config', 'excitation'):
        if v[name] == '':
            continue
        if name in sim_values and sim_values[name] != v[name]:
            raise ParameterError(name, 'also given in sim_parameters')
        sim_values[name] = v[name]
    amp = v['excitation_amplitude']
    if amp >= 0:
        try:
            amp = SIM_PARAMETERS['excitation_amplitude'].check(amp)
        except ParameterError as exc:
            raise ParameterError('excitation_amplitude', exc.reason) from None
        if 'excitation_amplitude' in sim_values and sim_values['excitation_amplitude'] != amp:
            raise ParameterError('excitation_amplitude', 'also given in sim_parameters')
        sim_values['excitation_amplitude'] = amp
    return sim_values, texts


def make_config(values: Mapping[str, Any], namespace: str = '/') -> SweepConfig:
    """
    Check a complete set of sweep parameter values; raise ParameterError naming the first bad one.

    Names outside the table (rclpy's own) are ignored.
    """
    v = check_values({k: x for k, x in values.items() if k in BY_NAME}, BY_NAME)
    f_start, f_stop, points, ratio = v['f_start'], v['f_stop'], v['points'], v['ratio']
    if points == 1:
        raise ParameterError('points', f'{points} must be 0 (use ratio) or >= 2')
    if points >= 2:
        if not f_start < f_stop:
            raise ParameterError('points', f'{points} points need f_start below f_stop')
        ratio = (f_stop / f_start) ** (1.0 / (points - 1))
    plan = sweep_plan(f_start, f_stop, ratio, v['direction'])     # the one grid validator
    if points >= 2 and len(plan) != points * (2 if v['direction'] == 'updown' else 1):
        raise ParameterError('points', f'{points} points do not make a grid here')
    check_windows(v['settle_steps'], v['average_steps'], MAX_TICK_STEPS)
    sim_values, texts = _sim_values(v)
    out_dir, out_name = v['output_dir'] or '.', v['output_name']
    if not re.fullmatch(r'[A-Za-z0-9][A-Za-z0-9_.-]*', out_name or ''):
        raise ParameterError('output_name',
                             f'{out_name!r} is not a file stem (letters, digits, _ . -)')
    if not Path(out_dir).is_dir():
        raise ParameterError('output_dir', f'{out_dir!r} is not a directory')
    return SweepConfig(sim_node=resolve_node_name(v['sim_node'], namespace), f_start=f_start,
                       f_stop=f_stop, ratio=ratio, points=points, speed_unit=v['speed_unit'],
                       direction=v['direction'], settle_steps=v['settle_steps'],
                       average_steps=v['average_steps'], sim_values=sim_values,
                       sim_parameters=texts, output_dir=out_dir, output_name=out_name,
                       mode=v['mode'], point_timeout=v['point_timeout'],
                       sim_timeout=v['sim_timeout'], overwrite=v['overwrite'],
                       analysis=(AnalysisSettings(poincare_periods=v['poincare_periods'])
                                 if v['analysis'] else None))
