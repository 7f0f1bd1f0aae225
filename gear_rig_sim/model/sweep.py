"""Offline speed sweeps: increasing, decreasing or both, on a constant-ratio grid, without ROS.

At each point the mesh frequency is set (the phases carry over), ``settle_steps`` are discarded
and ``average_steps`` are measured. Each point continues from the previous state; the down sweep
of ``updown`` starts where the up sweep ended, so hysteresis between the branches shows.
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from typing import Any, Callable, Iterable

import numpy as np

from . import kernel as K
from .gear_pair import GearPair
from .metrics import STAT_FIELDS, WindowStats, from_accumulator, new_accumulator
from .params import ParameterError

DIRECTIONS = ('up', 'down', 'updown')
CSV_COLUMNS = ('direction', 'point', 'mesh_frequency_hz', 'shaft_speed_rpm') + tuple(
    f for f in STAT_FIELDS if f != 'steps') + ('status',)


class NumericalFault(RuntimeError):
    """The state left its sane bounds; the sweep cannot go on."""


def frequency_grid(f_start: float, f_stop: float, ratio: float) -> np.ndarray:
    """fm_n = f_start * ratio**n for every n with fm_n <= f_stop (f_start == f_stop: one point)."""
    for name, v in (('f_start', f_start), ('f_stop', f_stop), ('ratio', ratio)):
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise ParameterError(name, f'{v!r} is not a finite number')
    if f_start <= 0:
        raise ParameterError('f_start', f'{f_start} must be > 0 Hz')
    if f_start > f_stop:
        raise ParameterError('f_start', f'{f_start} Hz is above f_stop = {f_stop} Hz')
    if f_start == f_stop:
        return np.array([float(f_start)])
    if not ratio > 1.0:
        raise ParameterError('ratio', f'{ratio} must be > 1')
    n = int(math.floor(math.log(f_stop / f_start) / math.log(ratio) + 1e-9))
    grid = f_start * ratio ** np.arange(n + 1)
    return grid[grid <= f_stop * (1 + 1e-12)]


def sweep_plan(f_start, f_stop, ratio, direction) -> list[tuple[str, float]]:
    """(direction, mesh frequency) of every point, in the order they are run."""
    if direction not in DIRECTIONS:
        raise ParameterError('direction', f'{direction!r} is not one of {", ".join(DIRECTIONS)}')
    grid = frequency_grid(f_start, f_stop, ratio)
    plan = []
    if direction in ('up', 'updown'):
        plan += [('up', f) for f in grid]
    if direction in ('down', 'updown'):
        plan += [('down', f) for f in grid[::-1]]
    return plan


@dataclass
class SweepSpec:
    """One offline sweep: model values plus the grid and the windows."""
    values: dict = field(default_factory=dict)
    f_start: float = 1000.0
    f_stop: float = 5000.0
    ratio: float = 1.01
    direction: str = 'updown'
    settle_steps: int = 100_000
    average_steps: int = 10_000
    label: str = ''

    def check(self) -> GearPair:
        for name in ('settle_steps', 'average_steps'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == 'average_steps' else 0):
                raise ParameterError(name, f'{v!r} must be a whole number of steps '
                                     f'(>= {1 if name == "average_steps" else 0})')
        sweep_plan(self.f_start, self.f_stop, self.ratio, self.direction)
        return GearPair.from_values(self.values)


class Rig:
    """A model with its state and clock: what a sweep or a node advances."""

    def __init__(self, model: GearPair, mesh_frequency: float | None = None):
        self.model = model
        self.y = model.static_equilibrium()
        self.clock = model.new_clock(mesh_frequency)
        self._scratch = new_accumulator()

    def set_mesh_frequency(self, f: float, ramp: bool = False) -> None:
        self.clock[K.C_FM_TARGET] = f
        if not ramp:
            self.clock[K.C_FM] = f

    def run(self, steps: int, dte_out: np.ndarray | None = None,
            acc: np.ndarray | None = None) -> None:
        if acc is None:
            acc = self._scratch
            K.init_accumulator(self.y, self.clock, self.model.p, acc)
        out = np.empty(0) if dte_out is None else dte_out
        status, done = K.advance(self.y, self.clock, self.model.p, steps, out, acc)
        if status != K.STATUS_OK:
            raise NumericalFault(fault_reason(status, self.clock))

    def measure(self, steps: int) -> WindowStats:
        acc = new_accumulator()
        K.init_accumulator(self.y, self.clock, self.model.p, acc)
        self.run(steps, acc=acc)
        return from_accumulator(acc)


def fault_reason(status: int, clock: np.ndarray) -> str:
    what = {K.STATUS_DTE_FAULT: 'DTE beyond fault_dte_limit or not finite',
            K.STATUS_VELOCITY_FAULT: 'a velocity beyond fault_velocity_limit or not finite'}
    return f'{what.get(status, f"status {status}")} at step {int(clock[K.C_STEP])}'


def run_sweep(spec: SweepSpec, progress: Callable[[int, int, dict], None] | None = None
              ) -> list[dict]:
    """Run one sweep and return a row per point (the CSV columns)."""
    model = spec.check()
    plan = sweep_plan(spec.f_start, spec.f_stop, spec.ratio, spec.direction)
    rig = Rig(model, plan[0][1])
    teeth = model.values['gear1_teeth']
    rows = []
    for i, (direction, f) in enumerate(plan):
        rig.set_mesh_frequency(f)
        row = {'direction': direction, 'point': i, 'mesh_frequency_hz': f,
               'shaft_speed_rpm': 60.0 * f / teeth}
        try:
            if spec.settle_steps:
                rig.run(spec.settle_steps)
            stats = rig.measure(spec.average_steps).as_dict()
            stats.pop('steps')
            row.update(stats)
            row['status'] = 'ok'
        except NumericalFault as exc:
            row.update({k: float('nan') for k in CSV_COLUMNS if k not in row})
            row['status'] = f'fault: {exc}'
            rows.append(row)
            break
        rows.append(row)
        if progress:
            progress(i, len(plan), row)
    return rows


def _run_spec(spec: SweepSpec) -> list[dict]:
    return run_sweep(spec)


def run_many(specs: Iterable[SweepSpec], jobs: int | None = None) -> list[list[dict]]:
    """Run independent sweeps in parallel on all cores (results in the order given)."""
    specs = list(specs)
    for s in specs:
        s.check()
    jobs = jobs or os.cpu_count() or 1
    if jobs == 1 or len(specs) == 1:
        return [run_sweep(s) for s in specs]
    with ProcessPoolExecutor(max_workers=min(jobs, len(specs)),
                             mp_context=get_context('spawn')) as pool:
        return list(pool.map(_run_spec, specs))


def write_csv(rows: list[dict], path) -> None:
    import csv
    with open(path, 'w', newline='') as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_COLUMNS, extrasaction='ignore')
        w.writeheader()
        for r in rows:
            # float(v): numpy 2 spells repr(np.float64(x)) 'np.float64(x)'; repr of a Python
            # float is the shortest text that reads back to the same double
            w.writerow({k: (repr(float(v)) if isinstance(v, float) else v) for k, v in r.items()})


def read_csv(path) -> list[dict]:
    import csv
    out = []
    with open(path, newline='') as fh:
        for r in csv.DictReader(fh):
            row: dict[str, Any] = {}
            for k, v in r.items():
                if k in ('direction', 'status'):
                    row[k] = v
                elif k == 'point' or k.endswith('_events'):
                    row[k] = float(v) if v == 'nan' else int(v)   # a fault row has NaN counts
                else:
                    row[k] = float(v)
            out.append(row)
    return out
