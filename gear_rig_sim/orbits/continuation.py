"""
Pseudo-arclength continuation of periodic orbits, with special points located on the way.

:func:`continue_branch` is the entry point: plain validated values + :class:`ContinuationSettings`
in, rows and special points out. It writes nothing (``output`` does). It traces the primary
branch from the start of the range and, at each period doubling found, switches onto the
period-doubled branch (up to ``max_branches`` of them).

The work is split by what it does: ``branch`` holds the settings and the result, ``arclength``
the predictor-corrector and its step control along one branch, ``special_points`` the test
functions and the detection and location of folds, period doublings, Neimark-Sacker points
and grazings; this module drives them and switches branches.
"""
from __future__ import annotations

from dataclasses import asdict
from typing import Any, Mapping

import numpy as np

from ..model.gear_pair import GearPair
from ..model.params import ParameterError
from . import floquet as FQ
from .arclength import BranchPoint, Tracer
from .branch import ContinuationResult, ContinuationSettings, parameter_column, steps_per_period
from .flow import FlowMap, OrbitFault
from .segments import propagate
from .shooting import NoConvergence, settle
from .special_points import SpecialPoints, special_point_tests


class _Run:
    """One continuation: the primary branch and any period-doubled branches switched onto."""

    def __init__(self, values: dict, settings: ContinuationSettings):
        self.values = values
        self.s = settings
        self.column = parameter_column(settings.parameter)
        probe = FlowMap(values, settings.parameter, 1, settings.period_multiple,
                        settings.section_phase)
        self.spp = steps_per_period(values, settings, probe.mesh_cycles)
        self.flow = FlowMap(values, settings.parameter, self.spp, settings.period_multiple,
                            settings.section_phase)
        self.rows: list[dict] = []
        self.specials = SpecialPoints(self.column, settings.locate_tol)
        self.branches: list[dict] = []
        self.fault: str | None = None

    def _row(self, p: BranchPoint, tracer: Tracer, branch: int, index: int) -> dict:
        """Return the CSV row of an accepted point (``output.csv_columns``)."""
        o = p.orbit
        row = {self.column: o.lam, 'branch': branch, 'point': index,
               'period_multiple': o.period_multiple}
        row.update({k: float(v) for k, v in asdict(o.stats).items()})
        row['max_abs_multiplier'] = o.max_abs_multiplier
        row['stable'] = 1 if o.stable else 0
        for i, m in enumerate(o.multipliers, 1):
            row[f'multiplier_{i}_re'] = float(m.real)
            row[f'multiplier_{i}_im'] = float(m.imag)
        if tracer.flow.chart.has_free_rotation:
            row['free_rotation_multiplier'] = float(o.free_rotation_multiplier)
        for name, v in zip(tracer.flow.chart.names, o.z):
            row[f'state_{name}'] = float(v)
        row['newton_iterations'] = o.iterations
        return row

    def branch(self, tracer: Tracer, first: BranchPoint, branch: int, budget: int,
               source: str) -> str:
        """Trace one branch from ``first``, keep its rows and special points; the stop reason."""
        base = len(self.rows)
        n = [0]

        def on_special(a, b, ds):
            self.specials.detect(tracer, branch, n[0], a, b, ds)
            n[0] += 1
        try:
            pts, reason = tracer.trace(first, budget, on_special, self.s.ds_initial)
        except OrbitFault as exc:
            self.fault = str(exc)
            pts, reason = tracer.points, f'numerical_fault: {exc}'
        for i, p in enumerate(pts):
            self.rows.append(self._row(p, tracer, branch, i))
        self.branches.append({'branch': branch, 'period_multiple': tracer.flow.period_multiple,
                              'points': len(self.rows) - base, 'stop_reason': reason,
                              'source': source, 'shooting_segments': tracer.seg.m,
                              'fold_zigzags_dropped': self.specials.zigzags.get(branch, 0)})
        return reason

    def switch_at(self, pd: dict, branch: int, budget: int) -> str | None:
        """
        Start the doubled branch at a period doubling: the 2nT map's pitchfork.

        At the PD point the doubled orbits leave along the eigenvector v of μ = -1 with the
        parameter stationary, so the first point is corrected on the hyperplane v·(w - w_PD) = ds.
        """
        src_pt: BranchPoint = pd['_point']
        n2 = 2 * src_pt.orbit.period_multiple
        tracer = Tracer(self.flow.with_period_multiple(n2), self.s)
        mu, v = FQ.eigenvector(src_pt.orbit.monodromy, -1.0)
        if abs(mu.imag) > 1e-9:
            return None
        if tracer.seg.m == 1:
            w_src = src_pt.w
            vw = np.r_[v / tracer.unit, 0.0]        # v in z units, so divide by the w unit
        else:
            # the doubled orbit's pieces: the source's twice round, v carried round once and
            # come back as -v (μ = -1) for the second round
            zs, jacs = src_pt.zs, src_pt.jacobians
            vs = propagate(v, jacs)
            if tracer.seg.m != 2 * len(zs):
                return None
            w_src = tracer.w_of(np.vstack([zs, zs]), src_pt.w[-1])
            vw = tracer.w_of(np.vstack([vs, -vs]), 0.0)
        t0 = vw / np.linalg.norm(vw)
        for ds in (0.02, 0.005, 0.05, 0.001):
            try:
                first = tracer.correct(w_src, t0, ds)
            except NoConvergence:
                continue
            # it must be a new orbit: not a fixed point of the single-period map
            one = self.flow.flow(first.orbit.z, first.orbit.lam).z
            if np.max(np.abs(one - first.orbit.z) / self.flow.chart.fd_scale) > 1e3:
                break
        else:
            self.branches.append({'branch': branch, 'period_multiple': n2, 'points': 0,
                                  'stop_reason': 'branch_switch_failed: no doubled orbit found',
                                  'source': f'period_doubling at {pd[self.column]!r}'})
            return None
        # orient the tangent away from the period-n branch
        if first.t @ (first.w - w_src) < 0:
            first.t = -first.t
            first.tests = special_point_tests(first.orbit, first.t, tracer.b)
        return self.branch(tracer, first, branch, budget,
                           f'period_doubling at {self.column} = {pd[self.column]!r}')


def prepare(values: Mapping[str, Any], settings: ContinuationSettings) -> GearPair:
    """Check settings and values (at both bounds) without running; ParameterError if bad."""
    settings.check()
    model = GearPair.from_values({**dict(values), **(
        {settings.parameter: float(settings.start)} if settings.parameter != 'mesh_frequency'
        else {})})
    for bound in (settings.start, settings.stop):            # both ends must validate
        GearPair.from_values({**model.values, settings.parameter: float(bound)})
    return model


def continue_branch(values: Mapping[str, Any], settings: ContinuationSettings,
                    initial_state: np.ndarray | None = None) -> ContinuationResult:
    """
    Trace the branch of periodic orbits from ``settings.start`` towards ``settings.stop``.

    ``values``: model parameter values (checked here with ``gear_pair.validate``; a plain dict,
    so it pickles for a Dask task). ``initial_state``: a kernel state (6 floats) on the section
    phase to start Newton from, e.g. a sweep's end state; default the static equilibrium.
    Raises ParameterError on bad input; returns rows and special points; writes nothing.
    A Newton that fails ends the branch with ``stop_reason`` saying so; a numerical fault of
    the kernel does too and sets ``fault``.
    """
    model = prepare(values, settings)
    vals = dict(model.values)
    run = _Run(vals, settings)
    tracer = Tracer(run.flow, settings)
    y0 = model.static_equilibrium(settings.section_phase) if initial_state is None \
        else np.asarray(initial_state, dtype=float)
    if y0.shape != (6,):
        raise ParameterError('initial_state', f'expected 6 kernel state values, got {y0.shape}')
    z0 = run.flow.chart.reduce(y0)
    stop_reason = ''
    try:
        z0 = settle(run.flow, z0, tracer.lam(0.0), settings.settle_periods)
        first = tracer.first_point(z0)
    except NoConvergence as exc:
        stop_reason = f'newton_failed: no orbit at the start: {exc}'
        run.branches.append({'branch': 0, 'period_multiple': settings.period_multiple,
                             'points': 0, 'stop_reason': stop_reason, 'source': 'start'})
    except OrbitFault as exc:
        run.fault = str(exc)
        stop_reason = f'numerical_fault: {exc}'
        run.branches.append({'branch': 0, 'period_multiple': settings.period_multiple,
                             'points': 0, 'stop_reason': stop_reason, 'source': 'start'})
    else:
        stop_reason = run.branch(tracer, first, 0, settings.max_points, 'start')
        if settings.branch_switching and run.fault is None:
            done = 0
            queue = [s for s in run.specials.records if s['kind'] == 'period_doubling']
            while queue and done < settings.max_branches and run.fault is None:
                pd = queue.pop(0)
                before = len(run.specials.records)
                run.switch_at(pd, done + 1, settings.max_points)
                done += 1
                queue += [s for s in run.specials.records[before:]
                          if s['kind'] == 'period_doubling']
    run.specials.mark_grazing_before_folds()
    special = run.specials.public()
    chart = run.flow.chart
    return ContinuationResult(
        parameter=settings.parameter, column=run.column, rows=run.rows, special_points=special,
        stop_reason=stop_reason, branches=run.branches, multiplier_count=chart.dim,
        free_rotation=chart.has_free_rotation, fault=run.fault,
        inputs={'settings': asdict(settings), 'model_values': vals,
                'steps_per_period': run.spp, 'forcing_mesh_cycles': run.flow.mesh_cycles,
                'reduced_coordinates': list(chart.names), 'log_parameter': settings.use_log})


def run_branch(task: tuple[Mapping[str, Any], ContinuationSettings]) -> ContinuationResult:
    """
    Run one continuation as one task (``scale.run_tasks``).

    ``(values, settings)`` in, the result out, nothing written where it runs.
    """
    values, settings = task
    return continue_branch(values, settings)
