"""Offline speed sweeps: increasing, decreasing or both, on a constant-ratio grid, without ROS.

At each point the mesh frequency is set (the phases carry over), ``settle_steps`` are discarded
and ``average_steps`` are measured. Each point continues from the previous state; the down sweep
of ``updown`` starts where the up sweep ended, so hysteresis between the branches shows.
"""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from typing import Callable, Iterable

from ..model.gear_pair import GearPair
from ..model.rig import NumericalFault, Rig
from .grid import PAPER, check_windows, sweep_plan
from .results import CSV_COLUMNS


@dataclass
class SweepSpec:
    """One offline sweep: model values plus the grid and the windows."""
    values: dict = field(default_factory=dict)
    f_start: float = PAPER.f_start
    f_stop: float = PAPER.f_stop
    ratio: float = PAPER.ratio
    direction: str = 'updown'
    settle_steps: int = PAPER.settle_steps
    average_steps: int = PAPER.average_steps
    label: str = ''

    def plan(self) -> list[tuple[str, float]]:
        return sweep_plan(self.f_start, self.f_stop, self.ratio, self.direction)

    def check(self) -> GearPair:
        """Every setting checked (grid, windows, model values); the validated model."""
        check_windows(self.settle_steps, self.average_steps)
        self.plan()
        return GearPair.from_values(self.values)


def point_row(direction: str, index: int, f: float, teeth: int) -> dict:
    """The leading columns of a point's row."""
    return {'direction': direction, 'point': index, 'mesh_frequency_hz': f,
            'shaft_speed_rpm': 60.0 * f / teeth}


def fault_row(row: dict, reason: str) -> dict:
    """A point that hit a numerical fault: NaN statistics and the reason."""
    row.update({k: float('nan') for k in CSV_COLUMNS if k not in row})
    row['status'] = f'fault: {reason}'
    return row


def run_sweep(spec: SweepSpec, progress: Callable[[int, int, dict], None] | None = None
              ) -> list[dict]:
    """Run one sweep and return a row per point (the CSV columns)."""
    model = spec.check()
    plan = spec.plan()
    rig = Rig(model, plan[0][1])
    teeth = model.values['gear1_teeth']
    rows = []
    for i, (direction, f) in enumerate(plan):
        rig.set_mesh_frequency(f)
        row = point_row(direction, i, f, teeth)
        try:
            if spec.settle_steps:
                rig.run(spec.settle_steps)
            stats = rig.measure(spec.average_steps).as_dict()
            stats.pop('steps')
            row.update(stats)
            row['status'] = 'ok'
        except NumericalFault as exc:
            rows.append(fault_row(row, str(exc)))
            break
        rows.append(row)
        if progress:
            progress(i, len(plan), row)
    return rows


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
        return list(pool.map(run_sweep, specs))
