"""
The measures behind the verdicts, as pure functions of the sweep rows of a case.

The rows are those read back from the case's CSV; :func:`analyse_case` gathers the measures into
the metrics of one case.

The branch, jump and multi-valued-band primitives are :mod:`gear_rig_sim.sweep.summary`'s, so a
jump or band here is the one ``batch_sweep`` and ``sweep_node`` report. What is defined here is
what the verdicts need beyond them: comparing two cases point by point, reversals, jumps merged
over neighbouring steps, the interval of the primary resonance and its edge jumps.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..model.gear_pair import GearPair
from ..sweep.summary import (BAND_TOLERANCE, branch, find_jumps, multivalued_bands, runs_of,
                             summarize)
from .linear import mesh_mode_frequency

#: a reversal: a point whose ODTE is this factor above (or below) both neighbours
REVERSAL_RATIO = 1.1


def _key(f: float) -> float:
    return round(float(f), 6)


def _on_common_frequencies(fa, va, fb, vb) -> list[tuple[float, float, float]]:
    """(f, a, b) for the frequencies of branch a that branch b has too, in increasing frequency."""
    mb = {_key(f): v for f, v in zip(fb, vb)}
    return sorted((float(f), float(v), float(mb[_key(f)])) for f, v in zip(fa, va)
                  if _key(f) in mb)


def paired(rows_a, rows_b, direction, key='odte_m'):
    """
    Return (freqs, a, b) of two cases on the frequencies both have, in one sweep direction.

    The frequencies are in increasing order. The summary pairs the up and down branches of ONE case
    (:func:`multivalued_bands`); the verdicts compare two cases (CB against NC, a parameter value
    against its nominal) point by point, which the summary has no function for.
    """
    trip = _on_common_frequencies(*branch(rows_a, direction, key), *branch(rows_b, direction, key))
    if not trip:
        return np.array([]), np.array([]), np.array([])
    f, a, b = (np.array(x) for x in zip(*trip))
    return f, a, b


def count_lower(rows_a, rows_b, key='odte_m') -> tuple[int, int]:
    """Points (both branches) where a's value is below b's at the same frequency and direction."""
    k = n = 0
    for d in ('up', 'down'):
        _, a, b = paired(rows_a, rows_b, d, key)
        k += int(np.sum(a < b))
        n += len(a)
    return k, n


def multivalued_intervals(rows, tolerance=BAND_TOLERANCE, gap=1) -> list[dict]:
    """
    Contiguous frequency runs where the branches differ (relative > tolerance).

    The runs are the summary's :func:`multivalued_bands`, the same test of "the branches
    differ". Two things are the study's own: runs separated by at most ``gap`` agreeing grid
    points are merged (one point where the branches happen to cross does not split a hysteresis
    loop in two), and each interval gives its edges, points, the hysteresis area
    sum|ln(up/down)| and the mean ln(up/down) (> 0: the up branch is higher, a hardening loop;
    < 0: the down branch is higher, softening), which the verdicts read the loop's kind from.
    """
    pts = _on_common_frequencies(*branch(rows, 'up'), *branch(rows, 'down'))
    index = {f: i for i, (f, _, _) in enumerate(pts)}
    groups: list[list[tuple[int, int]]] = []
    for lo, hi in multivalued_bands(rows, tolerance):
        run = (index[lo], index[hi])
        if groups and run[0] - groups[-1][-1][1] - 1 <= gap:
            groups[-1].append(run)
        else:
            groups.append([run])
    out = []
    for runs in groups:
        sel = [pts[t] for i, j in runs for t in range(i, j + 1)]
        lr = [math.log(u / d) for _, u, d in sel]
        out.append({'lo_hz': pts[runs[0][0]][0], 'hi_hz': pts[runs[-1][1]][0],
                    'points': len(sel), 'area': float(sum(abs(x) for x in lr)),
                    'mean_ln_up_over_down': float(np.mean(lr)),
                    'kind': 'hardening' if np.mean(lr) > 0 else 'softening'})
    return out


def reversals(freqs, vals, lo=None, hi=None) -> list[float]:
    """
    Return the frequencies of interior points REVERSAL_RATIO above or below both neighbours.

    The points are in sweep order; restricted to [lo, hi] when given (all three points inside).

    A one-point spike up and back is below the summary's jump ratio yet is the chatter the paper
    calls unsteady; the summary has no such measure.
    """
    out = []
    t = math.log(REVERSAL_RATIO)
    for i in range(1, len(vals) - 1):
        a, b, c = vals[i - 1], vals[i], vals[i + 1]
        if not (a > 0 and b > 0 and c > 0):
            continue
        if lo is not None and not all(lo * (1 - 1e-9) <= freqs[k] <= hi * (1 + 1e-9)
                                      for k in (i - 1, i, i + 1)):
            continue
        s1, s2 = math.log(b / a), math.log(c / b)
        if (s1 >= t and s2 <= -t) or (s1 <= -t and s2 >= t):
            out.append(float(freqs[i]))
    return out


def merge_jumps(jumps) -> list[dict]:
    """
    Merge jumps of the same kind on consecutive grid steps into one.

    A transition spread over two points is one jump. Applied to :func:`find_jumps`' output, which
    reports every neighbour pair over the ratio and stays as the summary and the figures' jump
    marks show it; only the counting of interior (repeated) jumps needs the merged view.
    """
    out: list[dict] = []
    for j in jumps:
        last = out[-1] if out else None
        if last and last['kind'] == j['kind'] and math.isclose(last['to_hz'], j['from_hz']):
            out[-1] = dict(last, to_hz=j['to_hz'], odte_after_m=j['odte_after_m'],
                           ratio=last['ratio'] * j['ratio'])
        else:
            out.append(dict(j))
    return out


def repeated(jumps) -> bool:
    """Jumps of both kinds: the response went up and came back (or down and back)."""
    return len({j['kind'] for j in jumps}) == 2


def interior_jumps(jumps, lo, hi) -> list[dict]:
    """Jumps with both ends inside [lo, hi] (a steady hysteresis loop jumps only at its edges)."""
    return [j for j in jumps if lo * (1 - 1e-9) <= min(j['from_hz'], j['to_hz'])
            and max(j['from_hz'], j['to_hz']) <= hi * (1 + 1e-9)]


def _log_dist(f, lo, hi) -> float:
    if lo <= f <= hi:
        return 0.0
    return min(abs(math.log(f / lo)), abs(math.log(f / hi)))


def pick_primary(intervals, fn) -> dict | None:
    """
    Return the overlap band of the primary resonance, picked from ``intervals``.

    Of the intervals that end below 1.05 fn (a softening loop lies below the linear mesh-mode
    frequency fn), the highest; without one, the interval nearest fn in log frequency.
    """
    if not intervals:
        return None
    below = [iv for iv in intervals if iv['hi_hz'] <= 1.05 * fn]
    if below:
        return max(below, key=lambda iv: iv['hi_hz'])
    return min(intervals, key=lambda iv: (round(_log_dist(fn, iv['lo_hz'], iv['hi_hz']), 9),
                                          -iv['area']))


def edge_jump(jumps, f_edge, ratio, kind=None) -> dict | None:
    best = None
    for j in jumps:
        d = abs(math.log(j['from_hz'] / f_edge))
        if d <= 1.5 * math.log(ratio) and (kind is None or j['kind'] == kind):
            if best is None or d < best[0]:
                best = (d, j)
    return best[1] if best else None


def analyse_case(rows: list[dict], values: dict, settings: dict) -> dict:
    """Every number the verdicts use, from one case's rows (as read back from its CSV)."""
    model = GearPair.from_values(values)
    fn = mesh_mode_frequency(model.values)
    y0 = model.static_equilibrium()
    ok = [r for r in rows if r.get('status', 'ok') == 'ok']
    m: dict[str, Any] = {'points': len(rows), 'ok_points': len(ok), 'fn_hz': fn,
                         'faults': [r['status'] for r in rows if r.get('status', 'ok') != 'ok']}
    m['summary'] = summarize(rows)
    ratio = settings['ratio']
    intervals = multivalued_intervals(rows)
    primary = pick_primary(intervals, fn)
    m['intervals'] = intervals
    m['primary_band_hz'] = [primary['lo_hz'], primary['hi_hz']] if primary else None
    m['primary_kind'] = primary['kind'] if primary else None
    br = {}
    unsteady = band_unsteady = False
    for d in ('up', 'down'):
        f, v = branch(rows, d)
        jumps = find_jumps(f, v)
        b: dict[str, Any] = {'n': int(len(f)), 'jumps': jumps}
        if len(f):
            i = int(np.argmax(v))
            b['peak_hz'], b['peak_odte_m'] = float(f[i]), float(v[i])
            b['log_mean_odte_m'] = float(np.exp(np.mean(np.log(v[v > 0])))) if np.any(v > 0) \
                else 0.0
            # point-to-point roughness: RMS of the second difference of ln ODTE
            lv = np.log(np.clip(v, 1e-30, None))
            b['roughness'] = float(np.sqrt(np.mean(np.diff(lv, 2) ** 2))) if len(v) > 2 else 0.0
        b['reversals_hz'] = reversals(f, v)
        merged = merge_jumps(jumps)
        per_iv = [interior_jumps(merged, iv['lo_hz'], iv['hi_hz']) for iv in intervals]
        b['interior_jumps'] = [j for js in per_iv for j in js]
        if primary:
            lo, hi = primary['lo_hz'], primary['hi_hz']
            b['band_interior_jumps'] = interior_jumps(merged, lo, hi)
            b['band_reversals_hz'] = reversals(f, v, lo, hi)
        else:
            b['band_interior_jumps'], b['band_reversals_hz'] = [], []
        b['unsteady'] = any(repeated(js) for js in per_iv) or len(b['reversals_hz']) >= 2
        b['band_unsteady'] = repeated(b['band_interior_jumps']) or \
            len(b['band_reversals_hz']) >= 2
        unsteady |= b['unsteady']
        band_unsteady |= b['band_unsteady']
        # contact loss and back-side contact along this branch, in increasing frequency
        order = np.argsort(f)
        _, sep = branch(rows, d, 'separation_fraction')
        _, bs = branch(rows, d, 'backside_contact_fraction')
        b['separation_runs_hz'] = runs_of(f[order], sep[order] > 0)
        b['backside_runs_hz'] = runs_of(f[order], bs[order] > 0)
        br[d] = b
    m['branches'] = br
    m['unsteady'] = unsteady
    m['band_unsteady'] = band_unsteady
    if primary and 'up' in br and 'down' in br:
        m['primary_up_edge_jump'] = edge_jump(br['up']['jumps'], primary['hi_hz'], ratio)
        m['primary_down_edge_jump'] = edge_jump(br['down']['jumps'], primary['lo_hz'], ratio)
    m['peak_odte_m'] = max((b.get('peak_odte_m', 0.0) for b in br.values()), default=0.0)
    # response classes (whole sweep and overlap band) and the order lines' resonance peaks,
    # when the CSV carries the analysis columns
    m['analysis'] = has_analysis(rows)
    if m['analysis']:
        m['classes'] = class_census(rows)
        m['band_classes'] = class_census(rows, primary['lo_hz'], primary['hi_hz']) if primary \
            else None
        m['order_resonances'] = order_peaks(rows, fn, ratio)

    def col(k):
        return np.array([r[k] for r in ok], dtype=float)

    n = len(ok)
    if n:
        bs = col('backside_contact_fraction')
        m['backside_max_fraction'] = float(bs.max())
        m['backside_points'] = int(np.sum(bs > 0))
        for side in ('in', 'out'):
            fr = col(f'clutch_{side}_disengaged_fraction')
            m[f'clutch_{side}_max_disengaged_fraction'] = float(fr.max())
            m[f'clutch_{side}_disengaged_points'] = int(np.sum(fr > 0))
            m[f'clutch_{side}_disengage_events'] = int(
                col(f'clutch_{side}_disengage_events').sum())
        for g, idx in (('gear1', 0), ('gear2', 1)):
            rel = col(f'{g}_displacement_rad') - y0[idx]
            a = np.abs(rel)
            m[f'{g}_static_rad'] = float(y0[idx])
            m[f'{g}_first_rad'] = float(rel[0])
            m[f'{g}_final_rad'] = float(rel[-1])
            m[f'{g}_maxabs_rad'] = float(a.max())
            m[f'{g}_maxabs_at_hz'] = float(ok[int(np.argmax(a))]['mesh_frequency_hz'])
            m[f'{g}_median_abs_rad'] = float(np.median(a))
            m[f'{g}_growth_fraction'] = float(np.mean(np.diff(a) > 0)) if n > 1 else 0.0
            m[f'{g}_absolute_mean_rad'] = float(np.mean(col(f'{g}_displacement_rad')))
    return m


def grows(m, g='gear1') -> bool:
    """
    Return True when gear ``g``'s |displacement| 'increases with time'.

    That is: it rises at >= 60 % of the steps between points and ends at least twice where it
    started.
    """
    return (m.get(f'{g}_growth_fraction', 0) >= 0.6
            and abs(m.get(f'{g}_final_rad', 0)) >= 2 * abs(m.get(f'{g}_first_rad', 0)))


def _abs_log_ratios(rows_a, rows_b) -> list[float]:
    """|ln(ODTE_a / ODTE_b)| at every common point of both branches where both are positive."""
    vals = []
    for d in ('up', 'down'):
        _, a, b = paired(rows_a, rows_b, d)
        good = (a > 0) & (b > 0)
        vals += list(np.abs(np.log(a[good] / b[good])))
    return vals


def median_log_change(rows_a, rows_b) -> float:
    """Median over both branches' points of |ln(ODTE_a / ODTE_b)|."""
    vals = _abs_log_ratios(rows_a, rows_b)
    return float(np.median(vals)) if vals else float('nan')


def max_log_change(rows_a, rows_b) -> float:
    """Largest |ln(ODTE_a / ODTE_b)| over both branches' common points."""
    return float(max([0.0] + _abs_log_ratios(rows_a, rows_b)))


def steps_between(f1, f2, ratio) -> int:
    return int(round(abs(math.log(f1 / f2)) / math.log(ratio)))


# ------------------------------------------------ response classes and order amplitudes

#: the classes that are not periodic: the study's "unsteady"
NOT_PERIODIC = ('quasi-periodic', 'chaotic')
#: a sweep direction is unsteady over a band with at least this many non-periodic points (one
#: isolated point could be a slow transient caught by the section)
UNSTEADY_MIN_POINTS = 2
#: a resonance peak of an order line: a local maximum this factor above the higher of the two
#: lowest points that separate it from a higher peak (its topographic prominence), on one
#: sweep direction
PEAK_PROMINENCE = 1.5
#: peaks of different order lines within this many grid steps are one resonance
PEAK_MERGE_STEPS = 2
#: an order line counts only where it exceeds this fraction of the case's largest order
#: amplitude: below it a line is leakage or the numerical floor (the 0.5 order of a period-1
#: response reads 1e-17..1e-8 m), and its wiggles are no resonance
ORDER_FLOOR = 0.01
#: the order lines (mesh orders) and their CSV columns
ORDER_COLUMNS = {0.5: 'amp_mesh_order_0p5_m', 1.0: 'amp_mesh_order_1_m',
                 2.0: 'amp_mesh_order_2_m', 3.0: 'amp_mesh_order_3_m'}


def has_analysis(rows) -> bool:
    """Return True when the rows carry the analysis columns (a CSV written with the analysis)."""
    return bool(rows) and 'response_class' in rows[0]


def class_kind(cls: str) -> str:
    """
    Return the kind of a response class: steady, subharmonic, unsteady or undetermined.

    'steady' (period-1), 'subharmonic' (period-n, n > 1: steady, but repeating only every n
    forcing periods), 'unsteady' (quasi-periodic, chaotic) or 'undetermined'.
    """
    if cls == 'period-1':
        return 'steady'
    if cls.startswith('period-'):
        return 'subharmonic'
    if cls in NOT_PERIODIC:
        return 'unsteady'
    return 'undetermined'


def _in_band(f, lo, hi) -> bool:
    return lo is None or lo * (1 - 1e-9) <= f <= hi * (1 + 1e-9)


def class_census(rows, lo=None, hi=None) -> dict:
    """
    Count the response classes of each sweep direction over [lo, hi] (all points if lo is None).

    Per direction: the counts by class, the points, the non-periodic and the subharmonic points
    (their frequencies), the undetermined points, and whether the direction is unsteady
    (at least UNSTEADY_MIN_POINTS non-periodic points). Fault rows are left out.
    """
    out: dict[str, Any] = {}
    for d in ('up', 'down'):
        pts = sorted((r for r in rows if r['direction'] == d and r.get('status', 'ok') == 'ok'
                      and _in_band(r['mesh_frequency_hz'], lo, hi)),
                     key=lambda r: r['mesh_frequency_hz'])
        counts: dict[str, int] = {}
        by_kind: dict[str, list[float]] = {'steady': [], 'subharmonic': [], 'unsteady': [],
                                           'undetermined': []}
        for r in pts:
            c = r.get('response_class', '') or 'undetermined'
            counts[c] = counts.get(c, 0) + 1
            by_kind[class_kind(c)].append(float(r['mesh_frequency_hz']))
        out[d] = {'points': len(pts), 'counts': dict(sorted(counts.items())),
                  'unsteady_points': len(by_kind['unsteady']),
                  'unsteady_hz': by_kind['unsteady'],
                  'subharmonic_points': len(by_kind['subharmonic']),
                  'subharmonic_hz': by_kind['subharmonic'],
                  'undetermined_points': len(by_kind['undetermined']),
                  'undetermined_hz': by_kind['undetermined'],
                  'unsteady': len(by_kind['unsteady']) >= UNSTEADY_MIN_POINTS}
    out['unsteady'] = out['up']['unsteady'] or out['down']['unsteady']
    out['unsteady_both'] = out['up']['unsteady'] and out['down']['unsteady']
    out['band_hz'] = [lo, hi] if lo is not None else None
    return out


def order_line(rows, direction, order):
    """(freqs, amplitude) of one order line on one sweep direction, in increasing frequency."""
    return branch(rows, direction, ORDER_COLUMNS[order])


def _prominent_peaks(v, factor):
    """
    Return the interior local maxima of v (> 0) whose prominence is at least ``factor``.

    As (index, prominence) pairs; the prominence is the peak over the higher of the lowest points
    on either side before a higher value.
    """
    out = []
    for i in range(1, len(v) - 1):
        if not (v[i] > 0 and v[i] >= v[i - 1] and v[i] > v[i + 1]):
            continue
        lo_l, j = v[i], i - 1
        while j >= 0 and v[j] <= v[i]:
            lo_l = min(lo_l, v[j])
            j -= 1
        lo_r, j = v[i], i + 1
        while j < len(v) and v[j] <= v[i]:
            lo_r = min(lo_r, v[j])
            j += 1
        base = max(lo_l, lo_r)
        if base > 0 and v[i] / base >= factor:
            out.append((i, float(v[i] / base)))
    return out


def order_peaks(rows, fn, ratio, orders=(0.5, 1.0, 2.0, 3.0), factor=PEAK_PROMINENCE) -> dict:
    """
    Resonance peaks of the order amplitudes, per sweep direction.

    Each order line, raised to the floor (ORDER_FLOOR of the largest order amplitude of the
    case, both directions), gives its prominent interior maxima (:func:`_prominent_peaks`),
    then merged across
    the order lines: peaks within PEAK_MERGE_STEPS grid steps are one resonance, named after
    the order whose peak is the most prominent there. A resonance gives its mesh frequency, its
    order k, the DTE frequency k fm and k fm / fn, the amplitude and the prominence.
    """
    top = max([float(np.nanmax(order_line(rows, d, o)[1])) for d in ('up', 'down')
               for o in orders if len(order_line(rows, d, o)[1])] or [0.0])
    floor = ORDER_FLOOR * top
    out: dict[str, Any] = {'floor_m': floor}
    for d in ('up', 'down'):
        peaks = []
        for o in orders:
            f, v = order_line(rows, d, o)
            v = np.where(np.isfinite(v), np.maximum(v, floor), floor)
            for i, prom in _prominent_peaks(v, factor):
                peaks.append({'order': o, 'fm_hz': float(f[i]), 'amp_m': float(v[i]),
                              'dte_hz': float(o * f[i]), 'dte_over_fn': float(o * f[i] / fn),
                              'prominence': prom})
        peaks.sort(key=lambda p: p['fm_hz'])
        groups: list[list[dict]] = []
        for p in peaks:
            if groups and steps_between(p['fm_hz'], groups[-1][-1]['fm_hz'], ratio) \
                    <= PEAK_MERGE_STEPS:
                groups[-1].append(p)
            else:
                groups.append([p])
        res = []
        for g in groups:
            best = max(g, key=lambda p: p['prominence'])
            res.append(dict(best, lines=sorted({p['order'] for p in g})))
        out[d] = {'peaks': peaks, 'resonances': res}
    return out


def order_ratio(rows_a, rows_b, order, lo=None, hi=None, floor=0.0) -> dict:
    """
    Return the largest ratio a/b of one order line, within [lo, hi] and anywhere.

    Over the common points of both directions; points where both amplitudes are below ``floor``
    are left out (the ratio of two lines at the numerical floor means nothing).
    """
    best_in, best_all = (0.0, None), (0.0, None)
    col = ORDER_COLUMNS[order]
    for d in ('up', 'down'):
        f, a, b = paired(rows_a, rows_b, d, col)
        for x, va, vb in zip(f, a, b):
            if not (vb > 0 and max(va, vb) >= floor):
                continue
            r = float(va / vb)
            if r > best_all[0]:
                best_all = (r, float(x))
            if _in_band(x, lo, hi) and r > best_in[0]:
                best_in = (r, float(x))
    return {'ratio_in_window': best_in[0], 'at_hz_in_window': best_in[1],
            'ratio_max': best_all[0], 'at_hz': best_all[1]}
