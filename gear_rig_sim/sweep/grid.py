"""
The sweep grid: one validator for every route in, and the one place for the grid presets.

A sweep visits ``fm_n = f_start * ratio**n`` for every n with ``fm_n <= f_stop``, up, down or
up and then down. :func:`frequency_grid` is the only check of a grid; ``batch_sweep``,
``sweep_node`` and the paper study all call it, so the same grid is refused (or run) the same
way everywhere.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..model.params import BY_NAME, ParameterError

DIRECTIONS = ('up', 'down', 'updown')
#: The most points a grid may have (per direction) unless the caller raises the limit; a ratio
#: of 1.0000001 would otherwise plan tens of millions of points.
MAX_POINTS = 100_000


@dataclass(frozen=True)
class GridPreset:
    """A named grid with its windows (integration steps discarded and measured per point)."""

    f_start: float
    f_stop: float
    ratio: float
    settle_steps: int
    average_steps: int

    def as_dict(self) -> dict:
        return asdict(self)


#: The paper's sweep (section 3): 1000-5000 Hz, ratio 1.01, 1e5 steps discarded, 1e4 averaged.
#: The default of batch_sweep, sweep_node and the paper study.
PAPER = GridPreset(1000.0, 5000.0, 1.01, 100_000, 10_000)
#: The demo's quick look across the NC primary resonance.
DEMO = GridPreset(1200.0, 3400.0, 1.02, 50_000, 10_000)
#: paper_study --quick: the features of interest lie in 1200-4500 Hz.
STUDY_QUICK = GridPreset(1200.0, 4500.0, 1.05, 5000, 2000)


def frequency_grid(f_start: float, f_stop: float, ratio: float,
                   max_points: int = MAX_POINTS) -> np.ndarray:
    """
    fm_n = f_start * ratio**n for every n with fm_n <= f_stop (f_start == f_stop: one point).

    The frequencies must lie in the sim's own mesh_frequency range, and the grid may have at
    most ``max_points`` points: a larger one is refused before anything runs, with its count.
    """
    for name, v in (('f_start', f_start), ('f_stop', f_stop), ('ratio', ratio)):
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise ParameterError(name, f'{v!r} is not a finite number')
    if f_start <= 0:
        raise ParameterError('f_start', f'{f_start} must be > 0 Hz')
    f_max = mesh_frequency_limit()
    if f_stop > f_max:
        raise ParameterError('f_stop', f'{f_stop:g} Hz is above the sim\'s mesh_frequency '
                             f'maximum of {f_max:g} Hz')
    if f_start > f_stop:
        raise ParameterError('f_start', f'{f_start} Hz is above f_stop = {f_stop} Hz')
    if f_start == f_stop:
        return np.array([float(f_start)])
    if not ratio > 1.0:
        raise ParameterError('ratio', f'{ratio} must be > 1')
    n = int(math.floor(math.log(f_stop / f_start) / math.log(ratio) + 1e-9))
    if n + 1 > max_points:
        raise ParameterError('ratio', f'{ratio:g} makes {n + 1} points from {f_start:g} to '
                             f'{f_stop:g} Hz, more than the limit of {max_points} (raise it '
                             'explicitly if you mean it)')
    grid = f_start * ratio ** np.arange(n + 1)
    return grid[grid <= f_stop * (1 + 1e-12)]


def sweep_plan(f_start, f_stop, ratio, direction, max_points: int = MAX_POINTS
               ) -> list[tuple[str, float]]:
    """(direction, mesh frequency) of every point, in the order they are run."""
    if direction not in DIRECTIONS:
        raise ParameterError('direction', f'{direction!r} is not one of {", ".join(DIRECTIONS)}')
    grid = frequency_grid(f_start, f_stop, ratio, max_points)
    plan = []
    if direction in ('up', 'updown'):
        plan += [('up', f) for f in grid]
    if direction in ('down', 'updown'):
        plan += [('down', f) for f in grid[::-1]]
    return plan


def check_windows(settle_steps, average_steps, max_average: int | None = None) -> None:
    """Check the per-point windows: whole numbers of steps, settle >= 0, average >= 1."""
    for name, v, lo in (('settle_steps', settle_steps, 0), ('average_steps', average_steps, 1)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ParameterError(name, f'{v!r} must be a whole number of steps (>= {lo})')
    if max_average is not None and average_steps > max_average:
        raise ParameterError('average_steps', f'{average_steps} must be in [1, {max_average}] '
                             '(the window is one tick of the sim)')


def mesh_frequency_limit() -> float:
    """Return the sim's own upper bound on mesh_frequency [Hz]."""
    return float(BY_NAME['mesh_frequency'].maximum)
