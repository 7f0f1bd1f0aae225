"""
The disputed claims judged by the response analysis and the periodic orbits.

"Unsteady" is judged by the response classes of the points (``response/``): a point that is not
periodic (quasi-periodic or chaotic) is unsteady; period-n with n > 1 is steady but subharmonic
and is counted apart. "Superharmonic rise" is judged by the 2x and 3x order lines, "multiple
resonances" by the peaks of the order lines. For the unsteady and repeated-jump claims the
continuation branch says whether a stable period-1 orbit exists over the band, and which
bifurcation ends it where none does; C5 takes the resonance peak from the branch.

Every function here also evaluates the claim's previous criterion (the ODTE curve's jumps and
reversals, or the looser C5 test) and reports its verdict, so the page can say where and why a
verdict changed. Without the analysis columns (a CSV written without analysis) the previous
criterion decides alone.
"""
from __future__ import annotations

import math

from .cases import KC_MULTIPLES, fmt_num, inertia_case, inertia_cases, kc_case
from .claims_base import HOLDS, NOT, PARTLY, band_s, hz, um
from .claims_configs import (c_cb_steady, c_cico_other_side, c_multiple, c_nc_unsteady,
                             c_primary)
from .claims_parametric import (_centre_spread, c_cb_inertia_steady, c_cb_j10_superharmonic,
                                c_kc, loop_gone)
from .measures import ORDER_FLOOR, UNSTEADY_MIN_POINTS, order_line, order_ratio
from .orbit_cases import resonance_peak, stable_orbit_verdict

#: C5: "fm ≈ fn" holds when the resonance peak lies within this fraction of fn
PEAK_AT_FN_TOL = 0.10
#: C5: "the calculated natural frequency is around 2700 Hz": fn within this fraction of 2700
FN_TOL = 0.05
#: C22: the superharmonic window, fn/k times or divided by this factor
SUPER_WINDOW = 1.2
#: C22: a rise is a ratio (10x / 1x) of at least this much; below NO_RISE there is none
RISE = 1.5
NO_RISE = 1.1


# ------------------------------------------------------------------------------- text helpers

def _counts_s(c: dict) -> str:
    return ', '.join(f'{k} {v}' for k, v in c['counts'].items()) or 'no points'


def classes_s(cen: dict | None) -> str:
    """One case's class census over a band: counts per direction and the notable points."""
    if cen is None:
        return 'no overlap band'
    parts = []
    for d in ('up', 'down'):
        c = cen[d]
        s = f'{d} {c["points"]} points: {_counts_s(c)}'
        if c['unsteady_points']:
            s += f' (non-periodic at {", ".join(hz(f) for f in c["unsteady_hz"][:6])}' + \
                 (' …' if c['unsteady_points'] > 6 else '') + ')'
        if c['subharmonic_points']:
            s += (f' ({c["subharmonic_points"]} period-n points, steady but subharmonic, at '
                  f'{", ".join(hz(f) for f in c["subharmonic_hz"][:6])}'
                  + (' …' if c['subharmonic_points'] > 6 else '') + ')')
        parts.append(s)
    word = ('UNSTEADY in both directions' if cen['unsteady_both'] else
            'UNSTEADY in one direction' if cen['unsteady'] else 'steady')
    return '; '.join(parts) + f' — {word}'


def _previous(prev: tuple, criterion: str) -> dict:
    return {'verdict': prev[0], 'evidence': prev[1], 'criterion': criterion}


def _finish(v: str, ev: str, nums: dict, prev: tuple, criterion: str, why: str) -> tuple:
    """Attach the previous criterion's verdict; say why when it differs."""
    nums['previous'] = _previous(prev, criterion)
    if prev[0] != v:
        ev += (f' **Verdict changed** from *{prev[0]}* (previous criterion: {criterion}) to '
               f'*{v}*: {why}')
    else:
        ev += f' The previous criterion ({criterion}) gives the same verdict.'
    return v, ev, nums


def orbit_s(ctx, n: str, band) -> tuple[str, dict | None]:
    """Return what the case's branch says about stable period-1 orbits over the band."""
    res = ctx.orbit(n)
    if res is None:
        return f'No continuation branch was traced for {ctx.name(n)}.', None
    if not band:
        return f'{ctx.name(n)} has no overlap band to check its branch over.', None
    sv = stable_orbit_verdict(res, band[0], band[1])
    rng = sv['branch_range_hz']
    head = (f'Orbits of {ctx.name(n)} (period-1 branch over {band_s(rng)}, stop: '
            f'{res.stop_reason})')
    if sv['covered_hz'] is None:
        return (f'{head}: the branch does not reach the band {band_s(band)} — the known limit '
                f'of the continuation with excitation — so no orbit verdict there.', sv)
    s = f'{head}: over {band_s(sv["covered_hz"])}'
    if sv['stable_everywhere']:
        s += (f' a stable period-1 orbit exists at every frequency (up to '
              f'{sv["coexisting_max"]} coexisting)')
    else:
        gaps = []
        for g in sv['gaps']:
            ends = ', '.join(f'{e["kind"]} at {e["hz"]:.1f} Hz' for e in g['ended_by'])
            gaps.append(f'{band_s([g["lo_hz"], g["hi_hz"]])}'
                        + (f' (ended by {ends})' if ends else ''))
        s += ' NO stable period-1 orbit over ' + '; '.join(gaps)
    if sv['not_covered_hz']:
        s += ('; not reached by the branch: ' + ', '.join(band_s(b) for b in sv['not_covered_hz'])
              + ' (no orbit verdict there)')
    return s + '.', sv


# ------------------------------------------------------------------------------ the claims

def c_multiple_orders(ctx):
    """C3: resonance peaks of the order lines of NC without excitation."""
    prev = c_multiple(ctx)
    crit = 'at least two multi-valued intervals or contact-loss runs of the ODTE'
    if not ctx.analysed('NC_none'):
        return prev
    m = ctx.m('NC_none')
    fn = m['fn_hz']
    orr = m['order_resonances']
    parts, n_res = [], {}
    for d in ('up', 'down'):
        res = orr[d]['resonances']
        n_res[d] = len(res)
        parts.append(f'{d} sweep {len(res)}: ' + ('; '.join(
            f'order {r["order"]:g} at fm = {hz(r["fm_hz"])} (DTE line {hz(r["dte_hz"])} = '
            f'{r["dte_over_fn"]:.2f} fn, {um(r["amp_m"])}, prominence ×{r["prominence"]:.1f})'
            for r in res) or 'none'))
    ev = (f'Resonance peaks of the order lines (0.5x, 1x, 2x, 3x; a peak stands ×'
          f'{1.5:g} above the lowest points separating it from a higher one, lines below '
          f'{100 * ORDER_FLOOR:g} % of the largest amplitude ({um(orr["floor_m"])}) ignored, '
          f'peaks of several lines within 2 grid steps one resonance): ' + '. '.join(parts)
          + f'. fn = {hz(fn)}, fn/2 = {hz(fn / 2)}, fn/3 = {hz(fn / 3)} (below the sweep).')
    both = all(v >= 2 for v in n_res.values())
    v = HOLDS if both else PARTLY if any(v >= 2 for v in n_res.values()) else NOT
    why = ('the order lines show ' + ', '.join(f'{k} {n_res[k]}' for k in n_res)
           + ' resonance peaks, where the ODTE criterion counted intervals and contact-loss runs.')
    return _finish(v, ev, {'resonances': {d: orr[d]['resonances'] for d in ('up', 'down')}},
                   prev, crit, why)


def c_primary_orbit(ctx):
    """C5: the resonance peak of the NC orbit curve against fn."""
    prev = c_primary(ctx)
    crit = ('fn within 5 % of 2700 Hz and fn inside the down sweep\'s contact-loss region of the '
            'primary band')
    m = ctx.m('NC_none')
    fn = m['fn_hz']
    fn_ok = abs(fn - 2700) / 2700 <= FN_TOL
    res = ctx.orbit('NC_none')
    pk = resonance_peak(res) if res is not None else None
    sweep_peak = max((m['branches'][d] for d in ('up', 'down') if 'peak_hz' in m['branches'][d]),
                     key=lambda b: b['peak_odte_m'])
    if pk is not None:
        f_pk, src = pk['hz'], 'orbit curve'
        fold = pk['nearest_fold_hz']
        at_fold = fold is not None and abs(math.log(fold / f_pk)) <= 0.02
        ev = (f'The resonance peak of the orbit curve (largest ODTE along the branch): '
              f'{um(pk["odte_m"])} at {f_pk:.1f} Hz, {"stable" if pk["stable"] else "unstable"}'
              + (f', next to the fold at {fold:.1f} Hz (the upper branch of the softening loop '
                 f'peaks at its left end)' if at_fold else
                 f' (nearest fold {fold:.1f} Hz)' if fold else ' (no fold on the branch)')
              + '. ')
    else:
        f_pk, src = sweep_peak['peak_hz'], 'sweep'
        ev = ('No branch for this case; the resonance peak is the largest ODTE of the sweep, '
              f'{um(sweep_peak["peak_odte_m"])} at {hz(f_pk)}. ')
    rel = f_pk / fn
    peak_ok = abs(rel - 1) <= PEAK_AT_FN_TOL
    ev += (f'It lies at {rel:.3f} fn (fn = {hz(fn)}, {100 * (fn / 2700 - 1):+.1f} % from 2700); '
           f'"fm ≈ fn" is taken as within ±{100 * PEAK_AT_FN_TOL:.0f} % of fn, "around 2700 Hz" '
           f'as within ±{100 * FN_TOL:.0f} %. The sweep\'s own largest ODTE is '
           f'{um(sweep_peak["peak_odte_m"])} at {hz(sweep_peak["peak_hz"])} '
           f'({sweep_peak["peak_hz"] / fn:.2f} fn); the up sweep peaks at '
           f'{hz(m["branches"]["up"]["peak_hz"])} ({m["branches"]["up"]["peak_hz"] / fn:.2f} fn),'
           ' just after its jump onto the upper branch. The calculated fn itself is '
           + ('around 2700 Hz.' if fn_ok else 'not around 2700 Hz.'))
    v = HOLDS if fn_ok and peak_ok else PARTLY if fn_ok or peak_ok else NOT
    why = (f'the resonance peak of the {src} lies at {rel:.2f} fn, '
           + (f'within ±{100 * PEAK_AT_FN_TOL:.0f} % of fn' if peak_ok else
              f'outside ±{100 * PEAK_AT_FN_TOL:.0f} % of fn (the softening bends the peak to '
              f'the left)')
           + ', and fn is ' + ('' if fn_ok else 'not ') + 'around 2700 Hz; the previous test '
           'asked instead that fn lie inside the down sweep\'s contact-loss region of the '
           'primary band, which says nothing about where the peak is.')
    return _finish(v, ev, {'fn_hz': fn, 'peak_hz': f_pk, 'peak_over_fn': rel,
                           'peak_source': src, 'tolerance': PEAK_AT_FN_TOL,
                           'orbit_peak': pk}, prev, crit, why)


_ODTE_CRIT = ('interior repeated jumps or ≥ 2 reversals of the ODTE curve in the overlap band')


def c_nc_unsteady_classes(exc):
    """C7, C8: NC with excitation unsteady over the band, by response class."""
    old = c_nc_unsteady(exc)

    def fn(ctx):
        prev = old(ctx)
        n = f'NC_{exc}'
        if not ctx.analysed(n, 'NC_none'):
            return prev
        m, m0 = ctx.m(n), ctx.m('NC_none')
        c, c0 = m['band_classes'], m0['band_classes']
        ev = (f'Response classes over the overlap band — {n} ({band_s(m["primary_band_hz"])}): '
              f'{classes_s(c)}; NC_none ({band_s(m0["primary_band_hz"])}): {classes_s(c0)}. '
              f'A direction is unsteady with ≥ {UNSTEADY_MIN_POINTS} quasi-periodic or chaotic '
              f'points. ')
        os_, sv = orbit_s(ctx, n, m['primary_band_hz'])
        os0, sv0 = orbit_s(ctx, 'NC_none', m0['primary_band_hz'])
        ev += os_ + ' ' + os0
        if c is None:
            v = NOT
        elif c['unsteady_both'] and not (c0 and c0['unsteady']):
            v = HOLDS
        elif c['unsteady']:
            v = PARTLY
        else:
            v = NOT
        why = ('by class ' + ('every point of the band is periodic' if c and not c['unsteady']
                              else 'the band has non-periodic points') +
               ', where the ODTE curve ' + ('showed' if prev[0] != NOT else 'showed no') +
               ' repeated jumps or reversals.')
        return _finish(v, ev, {'band_classes': c, 'band_classes_without_excitation': c0,
                               'orbits': sv, 'orbits_without_excitation': sv0},
                       prev, _ODTE_CRIT, why)
    return fn


def c_cb_steady_classes(ctx):
    """C12: CB steady over the band in every excitation condition, by response class."""
    prev = c_cb_steady(ctx)
    names = [f'CB_{e}' for e in ('none', 'driver', 'load') if ctx.has(f'CB_{e}')]
    if not ctx.analysed(*names):
        return prev
    parts, st, orb = [], [], {}
    for n in names:
        c = ctx.m(n)['band_classes']
        parts.append(f'{n} ({band_s(ctx.m(n)["primary_band_hz"])}): {classes_s(c)}')
        st.append(not (c and c['unsteady']))
    ev = 'Response classes over the overlap band — ' + '; '.join(parts) + '. '
    for n in names:
        s, sv = orbit_s(ctx, n, ctx.m(n)['primary_band_hz'])
        if sv is not None:
            ev += s + ' '
            orb[n] = sv
    nc = [f'NC_{e}' for e in ('none', 'driver', 'load') if ctx.has(f'NC_{e}')
          and ctx.m(f'NC_{e}').get('analysis')]
    nc_uns = [n for n in nc if (ctx.m(n)['band_classes'] or {}).get('unsteady')]
    ev += (f'For contrast, NC is unsteady by class in {len(nc_uns)} of {len(nc)} excitation '
           'conditions' + (', so the clutch has no unsteadiness to remove here.' if not nc_uns
                           else '.'))
    v = HOLDS if all(st) else PARTLY if any(st) else NOT
    why = 'the classes ' + ('find non-periodic points in the band' if not all(st) else
                            'find every point periodic') + '.'
    return _finish(v, ev, {'steady': st, 'orbits': orb}, prev, _ODTE_CRIT, why)


def c_cico_other_side_classes(ctx):
    """C16: CI and CO unsteady with the excitation on the other side, by response class."""
    prev = c_cico_other_side(ctx)
    names = ('CI_load', 'CO_driver', 'CI_driver', 'CO_load')
    if not ctx.analysed(*names):
        return prev
    uns = {n: bool((ctx.m(n)['band_classes'] or {}).get('unsteady')) for n in names}
    other = {k: uns[k] for k in ('CI_load', 'CO_driver')}
    same = {k: uns[k] for k in ('CI_driver', 'CO_load')}
    ev = ('Response classes over the overlap band — ' + '; '.join(
        f'{n} ({band_s(ctx.m(n)["primary_band_hz"])}): {classes_s(ctx.m(n)["band_classes"])}'
        for n in names) + '. No continuation branch was traced for CI or CO (with excitation '
        'it would not reach the band: the known limit).')
    n_other = sum(other.values())
    v = HOLDS if n_other == 2 and not any(same.values()) else PARTLY if n_other else NOT
    why = 'the classes ' + ('find non-periodic points' if any(uns.values()) else
                            'find every point periodic') + ' in these bands.'
    return _finish(v, ev, {'other_side_unsteady': other, 'same_side_unsteady': same},
                   prev, _ODTE_CRIT, why)


def c_cb_inertia_steady_classes(ctx):
    """C21: CB steady over the band at every load inertia, by response class; band fixed."""
    prev = c_cb_inertia_steady(ctx)
    names = [n for n in inertia_cases('CB', 'driver') + inertia_cases('CB', 'load')
             if ctx.has(n)]
    if not ctx.analysed(*names):
        return prev
    uns = [n for n in names if (ctx.m(n)['band_classes'] or {}).get('unsteady')]
    spread = _centre_spread(ctx, names)
    ev = ('Response classes over the overlap band — ' + '; '.join(
        f'{n}: {classes_s(ctx.m(n)["band_classes"])}' for n in names) +
        f'. {len(uns)} of {len(names)} unsteady; band centres spread by {100 * spread:.1f} %. No '
        'branch was traced for the inertia cases (with excitation it would not reach the band).')
    steady, still = not uns, spread <= 0.05
    v = HOLDS if steady and still else PARTLY if steady or still else NOT
    why = 'the classes ' + ('find non-periodic points in ' + ', '.join(uns) if uns else
                            'find every point periodic') + '.'
    return _finish(v, ev, {'unsteady': uns, 'centre_spread': spread}, prev, _ODTE_CRIT, why)


def c_kc_classes(ctx):
    """
    C29, C36: CB unsteady above some clutch stiffness, by response class; the typical loop lost.

    The response classes are those of the whole sweep.
    """
    prev = c_kc(ctx)
    avail = [(mult, kc_case('CB', mult)) for mult in KC_MULTIPLES if ctx.has(kc_case('CB', mult))]
    if not ctx.analysed(*[n for _, n in avail]):
        return prev
    series, parts = [], []
    for mult, n in avail:
        c = ctx.m(n)['classes']
        series.append((mult, c['unsteady']))
        k = c['up']['unsteady_points'] + c['down']['unsteady_points']
        sub = c['up']['subharmonic_points'] + c['down']['subharmonic_points']
        und = c['up']['undetermined_points'] + c['down']['undetermined_points']
        parts.append(f'{fmt_num(mult)}x: {"UNSTEADY" if c["unsteady"] else "steady"} '
                     f'({k} non-periodic, {sub} period-n, {und} undetermined of '
                     f'{c["up"]["points"] + c["down"]["points"]} points; up {_counts_s(c["up"])})')
    flags = [u for _, u in series]
    unst = any(flags) and all(flags[flags.index(True):])
    unst_any = any(u for mlt, u in series if mlt > 1.0)
    gone = [(mult, loop_gone(ctx, n, 'CB_driver')) for mult, n in avail]
    lost = any(g for mlt, g in gone if mlt > 1.0)
    ev = ('CB, driver excitation, response classes over the whole sweep by clutch stiffness '
          '(multiples of 15e3 N m/rad) — ' + '; '.join(parts) + f'. Unsteady from some multiple '
          f'on: {"yes" if unst else "no"} (anywhere above 1x: {"yes" if unst_any else "no"}); '
          f'the nominal loop lost somewhere above 1x: {"yes" if lost else "no"} (at '
          f'{", ".join(fmt_num(mlt) + "x" for mlt, g in gone if g) or "none"}). Holds when both '
          'happen; partly when one does.')
    v = HOLDS if unst and lost else PARTLY if unst_any or lost else NOT
    why = 'by class the stiff clutches ' + ('are' if unst_any else 'are not') + \
        ' unsteady anywhere above 1x.'
    return _finish(v, ev, {'series': series, 'loop_gone': gone}, prev,
                   'repeated jumps in a multi-valued interval or ≥ 2 ODTE reversals over the '
                   'whole sweep', why)


def c_cb_j10_superharmonic_orders(ctx):
    """
    C22: at 10x load inertia the superharmonic order lines rise, more than anything else changes.

    The 2x order line rises where fm = fn/2 (and the 3x where fm = fn/3).
    """
    prev = c_cb_j10_superharmonic(ctx)
    crit = 'the ODTE ratio 10x / 1x within fn/2 ± 20 %'
    pairs = [(inertia_case('CB', e, 10.0), f'CB_{e}') for e in ('driver', 'load')]
    pairs = [p for p in pairs if ctx.has(p[0]) and ctx.has(p[1])]
    if not pairs or not ctx.analysed(*[n for p in pairs for n in p]):
        return prev
    fn = ctx.m('CB_driver')['fn_hz']
    parts, nums, best2, best_other = [], {}, 0.0, 0.0
    for a, b in pairs:
        top = max(float(max(order_line(ctx.rows(b), d, o)[1], default=0.0))
                  for d in ('up', 'down') for o in (1.0, 2.0, 3.0))
        floor = ORDER_FLOOR * top
        r = {}
        for o in (1.0, 2.0, 3.0):
            lo, hi = fn / o / SUPER_WINDOW, fn / o * SUPER_WINDOW
            r[o] = order_ratio(ctx.rows(a), ctx.rows(b), o, lo, hi, floor)
        sh = {}
        for n in (a, b):
            res = [x for d in ('up', 'down')
                   for x in ctx.m(n)['order_resonances'][d]['resonances'] if x['order'] == 2.0]
            sh[n] = max(res, key=lambda x: x['amp_m']) if res else None
        parts.append(
            f'{a} against {b}: 2x line ratio up to {r[2.0]["ratio_in_window"]:.3f} within '
            f'fn/2 ± 20 % ({hz(fn / 2 / SUPER_WINDOW)}–{hz(fn / 2 * SUPER_WINDOW)}'
            + (f', at {hz(r[2.0]["at_hz_in_window"])}' if r[2.0]['at_hz_in_window'] else '')
            + f'), {r[2.0]["ratio_max"]:.3f} anywhere; 3x line up to '
            f'{r[3.0]["ratio_in_window"]:.3f} within fn/3 ± 20 %, 1x line up to '
            f'{r[1.0]["ratio_max"]:.3f} anywhere; the 2x resonance peak: '
            + ', '.join(f'{n} {um(x["amp_m"])} at {hz(x["fm_hz"])}' if x else f'{n} none'
                        for n, x in sh.items()))
        best2 = max(best2, r[2.0]['ratio_in_window'])
        best_other = max(best_other, r[1.0]['ratio_max'], r[3.0]['ratio_max'],
                         r[2.0]['ratio_max'])
        nums[a] = {f'order_{o:g}': r[o] for o in r}
        nums[a]['superharmonic_peaks'] = sh
    ev = (f'Order amplitudes (lines below {100 * ORDER_FLOOR:g} % of the nominal case\'s largest '
          f'left out), fn = {hz(fn)} — ' + '; '.join(parts) + f'. Holds when the 2x line rises '
          f'by ≥ ×{RISE:g} near fn/2 and nothing rises more; does not hold below ×{NO_RISE:g}.')
    v = HOLDS if best2 >= RISE and best2 >= best_other - 1e-12 else \
        NOT if best2 < NO_RISE else PARTLY
    why = f'the 2x order line rises by at most ×{best2:.3f} near fn/2.'
    return _finish(v, ev, nums, prev, crit, why)
