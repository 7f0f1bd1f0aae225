"""
Offline speed sweeps: increasing, decreasing or both, on a constant-ratio grid, without ROS.

At each point the mesh frequency is set (the phases carry over), ``settle_steps`` are discarded
and ``average_steps`` are measured. Each point continues from the previous state; the down sweep
of ``updown`` starts where the up sweep ended, so hysteresis between the branches shows.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..model.gear_pair import GearPair
from ..model.rig import NumericalFault, Rig
from ..response.point import (ANALYSIS_COLUMNS, SIDE_KEYS, AnalysisSettings, analyse_point,
                              empty_side, nan_result)
from .grid import MAX_POINTS, PAPER, check_windows, sweep_plan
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
    max_points: int = MAX_POINTS        # per direction; a larger grid is refused before it runs
    #: order spectra and response class per point (None: the classic columns only)
    analysis: AnalysisSettings | None = None

    def plan(self) -> list[tuple[str, float]]:
        return sweep_plan(self.f_start, self.f_stop, self.ratio, self.direction,
                          self.max_points)

    def check(self) -> GearPair:
        """Every setting checked (grid, windows, model values); the validated model."""
        check_windows(self.settle_steps, self.average_steps)
        self.plan()
        return GearPair.from_values(self.values)


def point_row(direction: str, index: int, f: float, teeth: int) -> dict:
    """Return the leading columns of a point's row."""
    return {'direction': direction, 'point': index, 'mesh_frequency_hz': f,
            'shaft_speed_rpm': 60.0 * f / teeth}


def fault_row(row: dict, reason: str, analysis: bool = False) -> dict:
    """Return a point that hit a numerical fault: NaN statistics and the reason."""
    row.update({k: float('nan') for k in CSV_COLUMNS if k not in row})
    row['status'] = f'fault: {reason}'
    if analysis:
        res = nan_result()
        row.update({k: res[k] for k in ANALYSIS_COLUMNS})
    return row


class SweepInterrupted(KeyboardInterrupt):
    """A sweep stopped by SIGINT; ``rows`` (and ``side``) hold the points it finished."""

    def __init__(self, rows: list[dict], side: list | None):
        super().__init__(f'interrupted after {len(rows)} points')
        self.rows = rows
        self.side = side


def run_sweep(spec: SweepSpec, progress: Callable[[int, int, dict], None] | None = None,
              side: list | None = None) -> list[dict]:
    """
    Run one sweep and return a row per point (the CSV columns).

    With ``spec.analysis`` every row also has the analysis columns, computed on copies of the
    state after the averaging window (the sweep itself is the same bit for bit), and ``side``
    (a list, if given) receives each point's spectrum and Poincare section for the side file.
    A KeyboardInterrupt becomes :class:`SweepInterrupted`, which carries the finished rows.
    """
    rows: list[dict] = []
    try:
        return _run(spec, progress, side, rows)
    except KeyboardInterrupt:
        n = len(rows)
        if side is not None:
            del side[n:]
        raise SweepInterrupted(rows, side) from None


def _run(spec, progress, side, rows) -> list[dict]:
    model = spec.check()
    plan = spec.plan()
    rig = Rig(model, plan[0][1])
    teeth = model.values['gear1_teeth']
    analysis = spec.analysis
    window = np.empty(spec.average_steps) if analysis is not None else None
    for i, (direction, f) in enumerate(plan):
        rig.set_mesh_frequency(f)
        row = point_row(direction, i, f, teeth)
        try:
            if spec.settle_steps:
                rig.run(spec.settle_steps)
            stats = rig.measure(spec.average_steps, dte_out=window).as_dict()
            stats.pop('steps')
            row.update(stats)
            row['status'] = 'ok'
        except NumericalFault as exc:
            rows.append(fault_row(row, str(exc), analysis is not None))
            if side is not None and analysis is not None:
                side.append(empty_side())
            break
        if analysis is not None:
            res = analyse_point(model, rig.y, rig.clock, window, analysis)
            row.update({k: res[k] for k in ANALYSIS_COLUMNS})
            if side is not None:
                side.append({k: res[k] for k in SIDE_KEYS})
        rows.append(row)                # the point is complete only now
        if progress:
            progress(i, len(plan), row)
    return rows


def run_case(spec: SweepSpec) -> tuple[list[dict], list[dict] | None]:
    """
    One sweep as one task: its rows, and with analysis the side-file arrays per point.

    The unit of work of :func:`gear_rig_sim.scale.backend.run_tasks`, on the local process pool
    or a Dask worker: inputs and outputs are plain data, so a task writes nothing where it runs.
    """
    side = [] if spec.analysis is not None else None
    return run_sweep(spec, side=side), side
