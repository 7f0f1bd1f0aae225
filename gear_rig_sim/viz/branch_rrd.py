"""
A continuation's branch as a Rerun recording: ODTE against the parameter, with stability.

``continuation --rrd FILE.rrd`` writes it. One 2-D view draws the diagram: each branch's
stable runs as solid lines and its unstable runs dashed in a lighter colour (separate
entities), one point per orbit (``points_stable`` and ``points_unstable``: together the rows
of the CSV), the special points labelled, and the up/down points of a sweep CSV beside them.
Two time-series views give ODTE and max |μ| along the branch, on the sequence timeline
``branch_point`` (the order of the CSV rows). Pure: rerun, numpy and
``orbits.output.branch_series``; no ROS.

The 2-D view has y pointing down, so the plot's y is -ODTE scaled: the picture is 1.5 wide
and 1 high. x is the parameter mapped linearly onto [0, 1.5], through log10 when the
continuation ran in log λ.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable

import numpy as np

from ..orbits.output import branch_series

APP_ID = 'gear_rig_sim'
TIMELINE = 'branch_point'
WIDTH = 1.5
#: (stable, unstable) colour of branch b (cycled)
BRANCH_COLORS = [((31, 119, 180), (140, 190, 235)), ((148, 103, 189), (205, 180, 230)),
                 ((140, 140, 40), (205, 205, 120)), ((90, 90, 90), (180, 180, 180))]
SPECIAL_COLORS = {'fold': (214, 39, 40), 'turning_point': (227, 119, 194),
                  'branch_point': (140, 86, 75), 'period_doubling': (148, 103, 189),
                  'neimark_sacker': (44, 160, 44), 'grazing': (0, 0, 0)}
UP_COLOR = (230, 90, 40)              # as replay's sweep
DOWN_COLOR = (40, 120, 230)
GREY = (120, 120, 120)


class _Geometry:
    """Parameter and ODTE to plot coordinates, and back for the tick labels."""

    def __init__(self, lo: float, hi: float, omax: float, log: bool):
        self.log = bool(log and lo > 0)
        g = math.log10 if self.log else float
        self.g0, self.g1 = g(lo), g(hi)
        if self.g1 == self.g0:
            self.g1 = self.g0 + 1.0
        self.omax = omax if omax > 0 else 1.0

    def x(self, p) -> np.ndarray:
        p = np.asarray(p, dtype=float)
        g = np.log10(p) if self.log else p
        return (g - self.g0) / (self.g1 - self.g0) * WIDTH

    def y(self, odte) -> np.ndarray:
        return -np.asarray(odte, dtype=float) / self.omax

    def xy(self, p, odte) -> np.ndarray:
        return np.column_stack([self.x(p), self.y(odte)]).astype(np.float32)

    def tick_values(self, n: int = 5) -> np.ndarray:
        g = np.linspace(self.g0, self.g1, n)
        return 10.0 ** g if self.log else g


def _runs(stable: np.ndarray) -> list[tuple[int, int, bool]]:
    """(start, stop, stable) of the runs of equal stability; neighbours share an end point."""
    out, start = [], 0
    for i in range(1, len(stable) + 1):
        if i == len(stable) or stable[i] != stable[start]:
            out.append((start, min(i + 1, len(stable)), bool(stable[start])))
            start = i
    return out


def _dashes(xy: np.ndarray, dash: float) -> list[np.ndarray]:
    """
    Cut a polyline into dashes of about ``dash`` length with gaps as long.

    Rerun draws no dashed lines. A line shorter than a dash stays whole.
    """
    seg = np.hypot(*np.diff(xy, axis=0).T)
    s = np.r_[0.0, np.cumsum(seg)]
    if s[-1] <= 2 * dash:
        return [xy]
    out = []
    for a in np.arange(0.0, s[-1], 2 * dash):
        b = min(a + dash, s[-1])
        inner = (s > a) & (s < b)
        pts = np.vstack([[np.interp(a, s, xy[:, 0]), np.interp(a, s, xy[:, 1])], xy[inner],
                         [np.interp(b, s, xy[:, 0]), np.interp(b, s, xy[:, 1])]])
        out.append(pts.astype(np.float32))
    return out


def _fmt(v: float) -> str:
    return f'{v:.0f}' if abs(v) >= 100 else f'{v:.3g}'


def blueprint(title: str):
    import rerun.blueprint as rrb
    everything = rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                               end=rrb.TimeRangeBoundary.infinite())

    def series(origin, name):
        return rrb.TimeSeriesView(origin=origin, name=name,
                                  axis_x=rrb.TimeAxis(view_range=everything))
    bounds = rrb.VisualBounds2D(x_range=[-0.2, WIDTH + 0.1], y_range=[-1.15, 0.15])
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Spatial2DView(origin='/branch/plot', name=title, visual_bounds=bounds),
                       rrb.Vertical(series('/branch/series/odte', 'ODTE along the branch [m]'),
                                    series('/branch/series/max_abs_multiplier',
                                           'max |multiplier| along the branch')),
                       column_shares=[3, 2]),
        rrb.BlueprintPanel(state='collapsed'), rrb.SelectionPanel(state='collapsed'),
        rrb.TimePanel(timeline=TIMELINE, state='collapsed'))


def log_branch(rec, rows: list[dict], special_points: Iterable[dict], column: str,
               log_parameter: bool = False, sweep_rows: list[dict] | None = None) -> dict:
    """Log the branch rows (CSV rows of a continuation) into ``rec``; entity -> count."""
    import rerun as rr
    rows = list(rows)
    special = list(special_points)
    counts: dict[str, int] = {}
    sweep = [r for r in (sweep_rows or []) if r.get('status', 'ok') == 'ok'
             and math.isfinite(float(r.get('odte_m', math.nan)))
             and column == 'mesh_frequency_hz']
    par = np.array([r[column] for r in rows], dtype=float)
    allp = np.r_[par, [float(r['mesh_frequency_hz']) for r in sweep]]
    odte = np.r_[[r['odte_m'] for r in rows], [float(r['odte_m']) for r in sweep]]
    if allp.size == 0:
        return counts
    geo = _Geometry(float(allp.min()), float(allp.max()), float(np.nanmax(odte)), log_parameter)
    radius = 0.003
    # axes and ticks
    axes = [[[0.0, 0.0], [WIDTH, 0.0]], [[0.0, 0.0], [0.0, -1.0]]]
    rec.log('branch/plot/axes', rr.LineStrips2D(axes, colors=GREY, radii=radius * 0.7),
            static=True)
    tv = geo.tick_values()
    rec.log('branch/plot/x_ticks', rr.Points2D(np.c_[geo.x(tv), np.zeros_like(tv)],
                                               radii=radius * 1.5, colors=GREY,
                                               labels=[_fmt(v) for v in tv]), static=True)
    yt = np.linspace(0.0, geo.omax, 3)[1:]
    rec.log('branch/plot/y_ticks', rr.Points2D(np.c_[np.zeros_like(yt), geo.y(yt)],
                                               radii=radius * 1.5, colors=GREY,
                                               labels=[f'ODTE {v * 1e6:.3g} um' for v in yt]),
            static=True)
    # the branches
    for b in sorted({int(r['branch']) for r in rows}):
        x, y, st = branch_series(rows, column, b)
        n = next(int(r['period_multiple']) for r in rows if int(r['branch']) == b)
        c_st, c_un = BRANCH_COLORS[b % len(BRANCH_COLORS)]
        xy = geo.xy(x, y)
        solid, dashed = [], []
        for i, j, s in _runs(st):
            if j - i >= 2:
                (solid.append(xy[i:j]) if s else dashed.extend(_dashes(xy[i:j], 0.012)))
        base = f'branch/plot/b{b}'
        what = f'branch {b} (period {n}T)'
        if solid:
            rec.log(f'{base}/stable', rr.LineStrips2D(solid, colors=c_st, radii=radius,
                                                      labels=[f'{what}, stable']), static=True)
        if dashed:
            rec.log(f'{base}/unstable', rr.LineStrips2D(dashed, colors=c_un, radii=radius,
                                                        labels=[f'{what}, unstable']),
                    static=True)
        for name, mask, c in (('points_stable', st, c_st), ('points_unstable', ~st, c_un)):
            if mask.any():
                rec.log(f'{base}/{name}', rr.Points2D(xy[mask], colors=c, radii=radius * 1.2),
                        static=True)
                counts[f'{base}/{name}'] = int(mask.sum())
    # special points, labelled
    if special:
        xy = geo.xy([s[column] for s in special], [s['odte_m'] for s in special])
        labels = [s['kind'] + (f' {s["edge"]}' if s['kind'] == 'grazing' else '')
                  + f' {_fmt(s[column])}' for s in special]
        rec.log('branch/plot/special', rr.Points2D(
            xy, radii=radius * 3, labels=labels,
            colors=[SPECIAL_COLORS.get(s['kind'], (0, 0, 0)) for s in special]), static=True)
        counts['branch/plot/special'] = len(special)
    # the sweep beside it
    for d, c in (('up', UP_COLOR), ('down', DOWN_COLOR)):
        pts = [r for r in sweep if r.get('direction') == d]
        if pts:
            xy = geo.xy([float(r['mesh_frequency_hz']) for r in pts],
                        [float(r['odte_m']) for r in pts])
            rec.log(f'branch/plot/sweep_{d}', rr.Points2D(xy, colors=c, radii=radius * 1.5,
                                                          labels=None), static=True)
            counts[f'branch/plot/sweep_{d}'] = len(pts)
    # along the branch: ODTE and max |μ| against the row index, one series per branch
    idx = np.arange(len(rows))
    for b in sorted({int(r['branch']) for r in rows}):
        sel = np.array([int(r['branch']) == b for r in rows])
        c_st, _ = BRANCH_COLORS[b % len(BRANCH_COLORS)]
        for what, key in (('odte', 'odte_m'), ('max_abs_multiplier', 'max_abs_multiplier')):
            entity = f'branch/series/{what}/b{b}'
            rec.log(entity, rr.SeriesLines(names=f'branch {b}', colors=c_st), static=True)
            rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, sequence=idx[sel])],
                             columns=rr.Scalars.columns(
                                 scalars=np.array([r[key] for r in rows], dtype=float)[sel]))
            counts[entity] = int(sel.sum())
        entity = f'branch/series/odte/b{b}_stable'
        rec.log(entity, rr.SeriesPoints(names=f'branch {b} stable', colors=(44, 160, 44),
                                        marker_sizes=2.0), static=True)
        st = np.array([bool(r['stable']) for r in rows]) & sel
        if st.any():
            rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, sequence=idx[st])],
                             columns=rr.Scalars.columns(
                                 scalars=np.array([r['odte_m'] for r in rows], dtype=float)[st]))
            counts[entity] = int(st.sum())
    return counts


def write_rrd(path, rows: list[dict], special_points: Iterable[dict], column: str,
              log_parameter: bool = False, sweep_rows: list[dict] | None = None,
              title: str | None = None) -> dict:
    """Write the recording to ``path`` (with its blueprint); entity -> number of points."""
    import rerun as rr
    path = Path(path)
    title = title or f'ODTE against {column}: stable solid, unstable dashed'
    rec = rr.RecordingStream(APP_ID, recording_id=path.stem)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    rec.set_sinks(rr.FileSink(str(path)), default_blueprint=blueprint(title))
    counts = log_branch(rec, rows, special_points, column, log_parameter, sweep_rows)
    rec.flush()
    rec.disconnect()
    return counts
