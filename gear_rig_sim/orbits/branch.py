"""
What a continuation is asked and what it returns: its settings and its result.

:class:`ContinuationSettings` says how to trace a branch (the parameter and its range, the
steps per period, the step control and the tolerances) and checks itself.
:class:`ContinuationResult` is what :func:`continuation.continue_branch` returns: the rows, one
per orbit, the special points and the stop reason of every branch; ``output`` writes it. Both
are plain data, so they pickle for a Dask task.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..model.params import BY_NAME, ParameterError
from .flow import check_continuation_parameter


@dataclass(frozen=True)
class ContinuationSettings:
    """How to trace a branch. ``start < stop`` bound the parameter; the branch starts at start."""

    parameter: str = 'mesh_frequency'
    start: float = 1000.0
    stop: float = 5000.0
    steps_per_mesh_period: int = 128
    period_multiple: int = 1
    max_points: int = 3000
    log_parameter: bool | None = None          # None: log when both bounds are > 0
    ds_initial: float = 0.01
    ds_min: float = 1e-7
    ds_max: float = 0.1
    max_parameter_step: float = 0.005          # of the normalised range, per step
    newton_tol: float = 1e-2                   # FD steps (1e-12 m on the DTE)
    newton_max_iter: int = 8
    locate_tol: float = 1e-7                   # relative, on the parameter value
    settle_periods: int = 0
    section_phase: float = 0.0
    branch_switching: bool = True
    max_branches: int = 3
    shooting_segments: int | None = None       # pieces per forcing period; None: auto

    def check(self) -> None:
        """Raise ParameterError, naming the setting, if a setting is out of its range."""
        check_continuation_parameter(self.parameter)
        spec = BY_NAME[self.parameter]
        for name in ('start', 'stop'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(name, f'{v!r} is not a finite number')
            spec.check(float(v))
        if self.parameter == 'mesh_frequency' and not self.start > 0:
            raise ParameterError('start', f'{self.start} must be > 0 Hz')
        if not self.start < self.stop:
            raise ParameterError('start', f'{self.start!r} must be below stop = {self.stop!r}')
        if self.log_parameter and not self.start > 0:
            raise ParameterError('log_parameter', 'needs bounds > 0')
        for name, lo in (('steps_per_mesh_period', 8), ('period_multiple', 1), ('max_points', 1),
                         ('newton_max_iter', 1), ('max_branches', 0), ('settle_periods', 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ParameterError(name, f'{v!r} must be a whole number >= {lo}')
        for name in ('ds_initial', 'ds_min', 'ds_max', 'max_parameter_step', 'newton_tol',
                     'locate_tol'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(name, f'{v!r} must be a number > 0')
        v = self.shooting_segments
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise ParameterError('shooting_segments', f'{v!r} must be a whole number >= 1')
        if not self.ds_min <= self.ds_initial <= self.ds_max:
            raise ParameterError('ds_initial', 'must lie in [ds_min, ds_max]')

    @property
    def use_log(self) -> bool:
        """Whether the branch is continued in log λ (``log_parameter``, or bounds > 0)."""
        return self.start > 0 if self.log_parameter is None else bool(self.log_parameter)


@dataclass
class ContinuationResult:
    """One continuation: its rows (one per orbit), special points and branches."""

    parameter: str
    column: str                               # the parameter's CSV column name
    rows: list[dict]
    special_points: list[dict]
    stop_reason: str                          # of the primary branch (branch 0)
    branches: list[dict]
    multiplier_count: int
    free_rotation: bool
    fault: str | None = None                  # a numerical fault ended a branch
    inputs: dict = field(default_factory=dict)


def parameter_column(parameter: str) -> str:
    """Return the CSV column of the continuation parameter."""
    return 'mesh_frequency_hz' if parameter == 'mesh_frequency' else parameter


def segments_per_period(settings: ContinuationSettings, mesh_cycles: int) -> int:
    """
    Return the multiple-shooting pieces per forcing period.

    They are the setting, or 1 without excitation and one per mesh period with it
    (``segments.auto_segments``).
    """
    if settings.shooting_segments is not None:
        return settings.shooting_segments
    return 1 if mesh_cycles == 1 else mesh_cycles


def steps_per_period(values: Mapping[str, Any], settings: ContinuationSettings,
                     mesh_cycles: int) -> int:
    """
    Return the steps per forcing period, fixed for the branch.

    They are the setting, or finer if that would be coarser than the model's dt at the lowest
    mesh frequency of the range; a whole number of steps per shooting piece.
    """
    n = settings.steps_per_mesh_period * mesh_cycles
    f_low = settings.start if settings.parameter == 'mesh_frequency' else values['mesh_frequency']
    n = max(n, math.ceil(mesh_cycles / f_low / values['dt'] - 1e-9))
    m = segments_per_period(settings, mesh_cycles)
    return -(-n // m) * m
