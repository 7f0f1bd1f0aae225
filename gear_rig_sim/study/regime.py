"""
Regime maps: 2-D maps (mesh frequency x parameter value) from up/down sweeps.

The up/down sweeps run over mesh frequency, one for each of a row of values of one model
parameter.

One up/down sweep per parameter value is one task (``scale.run_tasks``); :func:`specs` makes
them, :func:`map_rows` turns their rows into the tidy map (one row per value and grid
frequency), :func:`plot_map` draws the heat maps and :func:`write_map_csv` writes the map. The
command is :mod:`gear_rig_sim.cli.regime_map`; docs/scale-out.md shows the paper's example.

Per cell, for the up and the down sweep:

* ODTE (eq. 8 at the sweep's dt), and whether the two differ by more than
  ``sweep.summary.BAND_TOLERANCE`` of the smaller (the multi-valued band, as ``summarize`` has it);
* the contact regime: 0 no contact loss, 1 single-sided impacts (the teeth separate, no
  back-side contact), 2 double-sided impacts (back-side contact);
* clutch disengagement: the larger of the two clutches' disengaged fractions of the window;
* the response class and Poincare period of the response analysis (``response.point``).
"""
from __future__ import annotations

import csv
import math
from typing import Any, Sequence

import numpy as np

from ..model.params import BY_NAME, ParameterError
from ..response.point import AnalysisSettings
from ..sweep.results import format_value
from ..sweep.runner import SweepSpec
from ..sweep.summary import BAND_TOLERANCE

#: the parameters a regime map may run along
PARAMETERS = ('clutch_stiffness', 'backlash', 'excitation_amplitude', 'load_inertia')
CONTACT_LABELS = ('no loss', 'single-sided (separation)', 'double-sided (back-side contact)')
MAX_VALUES = 1000

MAP_COLUMNS = ('value_index', 'parameter_value', 'mesh_frequency_hz',
               'odte_up_m', 'odte_down_m', 'multivalued',
               'contact_up', 'contact_down',
               'separation_fraction_up', 'separation_fraction_down',
               'backside_contact_fraction_up', 'backside_contact_fraction_down',
               'clutch_disengaged_up', 'clutch_disengaged_down',
               'response_class_up', 'response_class_down',
               'poincare_period_up', 'poincare_period_down')


def check_parameter(name: str) -> str:
    name = name.strip()
    if name not in PARAMETERS:
        raise ParameterError('parameter', f'{name!r} is not one of {", ".join(PARAMETERS)}')
    return name


def parse_values(parameter: str, values: str | None, log_range: str | None) -> list[float]:
    """``--values v1,v2,...`` or ``--log-range LO:HI:N`` (N log-spaced, both ends included)."""
    if (values is None) == (log_range is None):
        raise ParameterError('values', 'give exactly one of --values and --log-range')
    if values is not None:
        out = []
        for t in filter(None, (x.strip() for x in values.split(','))):
            try:
                out.append(float(t))
            except ValueError:
                raise ParameterError('values', f'cannot read {t!r} as a number') from None
        if not out:
            raise ParameterError('values', 'no value given')
    else:
        parts = log_range.split(':')
        if len(parts) != 3:
            raise ParameterError('log-range', f'{log_range!r} is not LO:HI:N')
        try:
            lo, hi, n = float(parts[0]), float(parts[1]), parts[2].strip()
        except ValueError:
            raise ParameterError('log-range', f'cannot read {log_range!r} as LO:HI:N') from None
        if not n.isdigit() or int(n) < 2:
            raise ParameterError('log-range', f'N = {parts[2]!r} must be a whole number >= 2')
        if not (lo > 0 and hi > lo and math.isfinite(hi)):
            raise ParameterError('log-range', f'needs 0 < LO < HI, got {lo:g}:{hi:g}')
        out = [float(v) for v in np.logspace(math.log10(lo), math.log10(hi), int(n))]
        out[0], out[-1] = lo, hi                # the ends exactly as given
    if len(out) > MAX_VALUES:
        raise ParameterError('values', f'{len(out)} values, more than {MAX_VALUES}')
    if len(set(out)) != len(out):
        raise ParameterError('values', 'a value is given twice')
    for v in out:
        if not math.isfinite(v):
            raise ParameterError('values', f'{v} is not a finite number')
        BY_NAME[parameter].check(v)
    return sorted(out)


def specs(parameter: str, values: Sequence[float], base: dict, sweep: dict,
          analysis: AnalysisSettings) -> list[SweepSpec]:
    """One up/down sweep (with analysis) per value; each checked (ParameterError if refused)."""
    if parameter in base:
        raise ParameterError(parameter, 'is the map\'s parameter; give its values with --values '
                                        'or --log-range, not --set')
    if sweep.get('direction', 'updown') != 'updown':
        raise ParameterError('direction', 'a regime map needs updown sweeps')
    out = []
    for j, v in enumerate(values):
        s = SweepSpec(values={**base, parameter: v}, label=f'{parameter}={v:g}',
                      analysis=analysis, **{**sweep, 'direction': 'updown'})
        s.check()
        out.append(s)
    return out


def contact_regime(row: dict) -> float:
    """0 no contact loss, 1 single-sided (separation only), 2 double-sided; NaN without data."""
    sep, back = row.get('separation_fraction'), row.get('backside_contact_fraction')
    if sep is None or back is None or sep != sep or back != back:
        return float('nan')
    if back > 0:
        return 2
    return 1 if sep > 0 else 0


def _by_freq(rows: list[dict], direction: str) -> dict[float, dict]:
    return {round(float(r['mesh_frequency_hz']), 6): r for r in rows
            if r['direction'] == direction and r.get('status', 'ok') == 'ok'}


def _nan() -> float:
    return float('nan')


def _pick(r: dict | None, key: str, default: Any = None) -> Any:
    if r is None:
        return _nan() if default is None else default
    return r[key]


def _disengaged(r: dict | None) -> float:
    if r is None:
        return _nan()
    return float(max(r['clutch_in_disengaged_fraction'], r['clutch_out_disengaged_fraction']))


def map_rows(values: Sequence[float], grid: Sequence[float],
             results: Sequence[list[dict] | None]) -> list[dict]:
    """
    Return the tidy map: one row per (value, grid frequency).

    NaN / '' where a sweep has no point (it faulted before, or its task failed).
    """
    out = []
    for j, (v, rows) in enumerate(zip(values, results)):
        up = _by_freq(rows or [], 'up')
        down = _by_freq(rows or [], 'down')
        for f in grid:
            key = round(float(f), 6)
            u, d = up.get(key), down.get(key)
            ou, od = _pick(u, 'odte_m'), _pick(d, 'odte_m')
            lo = min(ou, od) if u is not None and d is not None else _nan()
            multi = (int(lo > 0 and abs(ou - od) / lo > BAND_TOLERANCE) if lo == lo else _nan())
            out.append({
                'value_index': j, 'parameter_value': float(v), 'mesh_frequency_hz': float(f),
                'odte_up_m': float(ou), 'odte_down_m': float(od), 'multivalued': multi,
                'contact_up': contact_regime(u) if u else _nan(),
                'contact_down': contact_regime(d) if d else _nan(),
                'separation_fraction_up': float(_pick(u, 'separation_fraction')),
                'separation_fraction_down': float(_pick(d, 'separation_fraction')),
                'backside_contact_fraction_up': float(_pick(u, 'backside_contact_fraction')),
                'backside_contact_fraction_down': float(_pick(d, 'backside_contact_fraction')),
                'clutch_disengaged_up': _disengaged(u), 'clutch_disengaged_down': _disengaged(d),
                'response_class_up': _pick(u, 'response_class', ''),
                'response_class_down': _pick(d, 'response_class', ''),
                'poincare_period_up': _pick(u, 'poincare_period', ''),
                'poincare_period_down': _pick(d, 'poincare_period', ''),
            })
    return out


def write_map_csv(rows: list[dict], path) -> None:
    """
    Write the tidy map as CSV to ``path``.

    Floats as ``repr`` (the sweep CSV's rule), so the same map is the same bytes whichever
    backend ran it.
    """
    with open(path, 'w', newline='') as fh:
        w = csv.DictWriter(fh, fieldnames=MAP_COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: ('' if isinstance(r[k], float) and r[k] != r[k]
                            and k.startswith(('contact', 'multivalued'))
                            else format_value(r[k])) for k in MAP_COLUMNS})


def class_order(rows: list[dict]) -> list[str]:
    """Return the response classes present: period-n by n first, the others in a fixed order."""
    seen = {r[k] for r in rows for k in ('response_class_up', 'response_class_down') if r[k]}
    periodic = sorted((c for c in seen if c.startswith('period-')),
                      key=lambda c: int(c.split('-')[1]) if c.split('-')[1].isdigit() else 99)
    rest = [c for c in ('quasi-periodic', 'chaotic', 'undetermined') if c in seen]
    return periodic + rest + sorted(seen - set(periodic) - set(rest))


def _edges(x: np.ndarray, log: bool) -> np.ndarray:
    """Cell edges around centres x (geometric midpoints when log)."""
    if len(x) == 1:
        return np.array([x[0] / 1.05, x[0] * 1.05]) if log else np.array([x[0] - 0.5,
                                                                          x[0] + 0.5])
    t = np.log(x) if log else np.asarray(x, float)
    mid = (t[1:] + t[:-1]) / 2
    e = np.concatenate([[t[0] - (mid[0] - t[0])], mid, [t[-1] + (t[-1] - mid[-1])]])
    return np.exp(e) if log else e


def plot_map(rows: list[dict], values: Sequence[float], grid: Sequence[float], parameter: str,
             path, title: str = '') -> None:
    """
    Draw the map as one 3x3 figure and save it as PNG to ``path``.

    The panels: ODTE up / down / multi-valued band; contact regime up / down; clutch
    disengagement up / down; response class up / down.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap, LogNorm

    nv, nf = len(values), len(grid)

    def field(key, conv=float):
        a = np.full((nv, nf), np.nan)
        for i, r in enumerate(rows):
            v = r[key]
            if v == '' or v is None:
                continue
            a[i // nf, i % nf] = conv(v)
        return a

    vals = np.asarray(values, float)
    log_y = bool(np.all(vals > 0) and vals.max() / vals.min() > 20)
    xe, ye = _edges(np.asarray(grid, float), True), _edges(vals, log_y)   # log-spaced cells
    classes = class_order(rows)
    cls_index = {c: i for i, c in enumerate(classes)}

    fig, axes = plt.subplots(3, 3, figsize=(15, 11), dpi=90, sharex=True, sharey=True)
    odte = [field('odte_up_m'), field('odte_down_m')]
    pos = np.concatenate([a[np.isfinite(a) & (a > 0)] for a in odte]) if nv else np.empty(0)
    norm = LogNorm(pos.min(), pos.max()) if pos.size and pos.max() > pos.min() else None

    def panel(ax, a, ttl, **kw):
        m = ax.pcolormesh(xe, ye, np.ma.masked_invalid(a), shading='flat', **kw)
        ax.set_title(ttl, fontsize=10)
        if log_y:
            ax.set_yscale('log')
        return m

    def categorical(ax, a, labels, colours, ttl):
        cmap = ListedColormap(colours[:len(labels)])
        bn = BoundaryNorm(np.arange(len(labels) + 1) - 0.5, cmap.N)
        m = panel(ax, a, ttl, cmap=cmap, norm=bn)
        cb = fig.colorbar(m, ax=ax, ticks=range(len(labels)))
        cb.ax.set_yticklabels(labels, fontsize=7)

    for ax, a, d in zip(axes[0, :2], odte, ('up', 'down')):
        fig.colorbar(panel(ax, a, f'ODTE, {d} sweep (m)', cmap='viridis', norm=norm), ax=ax)
    categorical(axes[0, 2], field('multivalued'), ['single-valued', 'multi-valued'],
                ['#e8e8e8', '#d62728'],
                f'up and down differ by > {BAND_TOLERANCE:g} (multi-valued)')
    contact_colours = ['#9ecae1', '#fdae6b', '#d62728']
    for ax, d in zip(axes[1, :2], ('up', 'down')):
        categorical(ax, field(f'contact_{d}'), list(CONTACT_LABELS), contact_colours,
                    f'contact regime, {d} sweep')
    for ax, d in zip((axes[1, 2], axes[2, 0]), ('up', 'down')):
        fig.colorbar(panel(ax, field(f'clutch_disengaged_{d}'),
                           f'clutch disengaged fraction (larger clutch), {d}',
                           cmap='magma_r', vmin=0.0, vmax=1.0), ax=ax)
    palette = ['#1f77b4', '#2ca02c', '#17becf', '#bcbd22', '#9467bd', '#ff7f0e', '#d62728',
               '#7f7f7f', '#8c564b', '#e377c2']
    palette = (palette * (len(classes) // len(palette) + 1)) if classes else palette
    for ax, d in zip(axes[2, 1:], ('up', 'down')):
        a = field(f'response_class_{d}', lambda c: cls_index[c])
        if classes:
            categorical(ax, a, classes, palette, f'response class, {d} sweep')
        else:
            panel(ax, a, f'response class, {d} sweep (no analysis)')
    for ax in axes[-1, :]:
        ax.set_xlabel('mesh frequency (Hz)')
    for ax in axes[:, 0]:
        ax.set_ylabel(parameter)
    fig.suptitle(title or f'Regime map over mesh frequency and {parameter}')
    fig.tight_layout()
    fig.savefig(path, format='png')
    plt.close(fig)
