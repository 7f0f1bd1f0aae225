"""
The claims of Figs 3-8 (claims C1-C16): the conventional system and the clutch configurations.

The conventional system (NC) and the clutch configurations (CB, CI, CO) under no, driver and
load excitation.
"""
from __future__ import annotations

from ..sweep.summary import runs_of
from .claims_base import (HOLDS, NA, NOT, PARTLY, SAME_EDGES, SAME_PEAK, band_centre, band_s,
                          frac, hz, jump_s, lower_verdict, primary_band, rad, um)
from .measures import count_lower, grows, median_log_change, paired, steps_between


def c_softening(ctx):
    m = ctx.m('NC_none')
    b = m['primary_band_hz']
    if not b:
        return NOT, f'NC without excitation has no multi-valued band (fn = {hz(m["fn_hz"])}).', {}
    uj, dj = m.get('primary_up_edge_jump'), m.get('primary_down_edge_jump')
    iv = next(i for i in m['intervals'] if [i['lo_hz'], i['hi_hz']] == b)
    soft = m['primary_kind'] == 'softening'
    loop = uj is not None and uj['kind'] == 'up' and dj is not None and dj['kind'] == 'down'
    f0 = ctx.study.settings['f_start']
    ev = (f'Primary overlap band {band_s(b)}, below fn = {hz(m["fn_hz"])}; there the down-sweep '
          f'ODTE is the higher one (mean ln(up/down) = {iv["mean_ln_up_over_down"]:.2f}). The up '
          f'sweep jumps up at its top edge, {jump_s(uj)}; the down sweep stays on the upper '
          f'branch down to the bottom edge and jumps down, {jump_s(dj)}'
          + (f' (the band reaches the start of the sweep, {hz(f0)}: the down jump, if any, lies '
             f'below the swept range)' if dj is None and b[0] <= f0 * (1 + 1e-9) else '') + '.')
    v = HOLDS if soft and loop else PARTLY if soft or loop else NOT
    return v, ev, {'band_hz': b, 'kind': m['primary_kind'], 'up_edge_jump': uj,
                   'down_edge_jump': dj}


def c_jumps(ctx):
    m = ctx.m('NC_none')
    ju, jd = m['branches']['up']['jumps'], m['branches']['down']['jumps']
    ev = (f'{len(ju)} jump(s) on the up sweep ({", ".join(jump_s(j) for j in ju) or "none"}) and '
          f'{len(jd)} on the down sweep ({", ".join(jump_s(j) for j in jd) or "none"}).')
    return (HOLDS if ju and jd else PARTLY if ju or jd else NOT), ev, {'up': ju, 'down': jd}


def c_multiple(ctx):
    m = ctx.m('NC_none')
    iv = m['intervals']
    sep = m['branches']['down']['separation_runs_hz']
    ev = (f'{len(iv)} multi-valued interval(s): '
          f'{", ".join(band_s([i["lo_hz"], i["hi_hz"]]) for i in iv) or "none"}; contact-loss '
          f'runs on the down sweep: {", ".join(band_s(r) for r in sep) or "none"}. fn = '
          f'{hz(m["fn_hz"])}, fn/2 = {hz(m["fn_hz"] / 2)}.')
    n_res = max(len(iv), len(sep))
    return (HOLDS if n_res >= 2 else NOT), ev, {'intervals': iv, 'separation_runs_down_hz': sep}


def c_kink(ctx):
    m = ctx.m('NC_none')
    su, sd = m['branches']['up']['separation_runs_hz'], m['branches']['down']['separation_runs_hz']
    ev = (f'Teeth separate (separation fraction > 0) on the up sweep over '
          f'{", ".join(band_s(r) for r in su) or "nowhere"} and on the down sweep over '
          f'{", ".join(band_s(r) for r in sd) or "nowhere"}; the ODTE curve changes slope where '
          f'these runs begin.')
    return (HOLDS if su or sd else NOT), ev, {'up_hz': su, 'down_hz': sd}


def c_primary(ctx):
    m = ctx.m('NC_none')
    fn = m['fn_hz']
    up = m['branches']['up']
    sd = m['branches']['down']['separation_runs_hz']
    b = m['primary_band_hz']
    region = next((r for r in sd if b and r[0] <= b[1] and r[1] >= b[0]), None)
    in_region = region is not None and region[0] <= fn <= region[1]
    fn_ok = abs(fn - 2700) / 2700 <= 0.05
    ev = (f'Linear mesh-mode frequency fn = {hz(fn)} ({100 * (fn / 2700 - 1):+.1f} % from 2700). '
          f'The primary resonance (the upper branch, with contact loss, on the down sweep) spans '
          f'{band_s(region)}; the up-sweep ODTE peaks at {hz(up["peak_hz"])} '
          f'({up["peak_hz"] / fn:.2f} fn), {um(up["peak_odte_m"])}.')
    v = HOLDS if fn_ok and in_region else PARTLY if fn_ok or in_region else NOT
    return v, ev, {'fn_hz': fn, 'resonance_region_hz': region, 'up_peak_hz': up['peak_hz']}


def _same(ctx, a, b):
    ma, mb = ctx.m(a), ctx.m(b)
    pa, pb = ma['peak_odte_m'], mb['peak_odte_m']
    rel = abs(pa - pb) / pb if pb else float('inf')
    ba, bb = ma['primary_band_hz'], mb['primary_band_hz']
    edges = (max(steps_between(ba[0], bb[0], ctx.ratio), steps_between(ba[1], bb[1], ctx.ratio))
             if ba and bb else None)
    med = median_log_change(ctx.rows(a), ctx.rows(b))
    return rel, edges, med, ba, bb, pa, pb


def c_nc_exc_same(ctx):
    rel, edges, med, ba, bb, pa, pb = _same(ctx, 'NC_driver', 'NC_none')
    ev = (f'Peak ODTE {um(pa)} with driver excitation against {um(pb)} without '
          f'({100 * rel:.3g} % apart); overlap band {band_s(ba)} against {band_s(bb)} '
          f'({edges if edges is not None else "n/a"} grid steps apart at most); median '
          f'|ln ODTE ratio| over all points {med:.2g}.')
    if edges is None:
        v = NOT if (ba is None) != (bb is None) else (HOLDS if rel <= SAME_PEAK else NOT)
    else:
        v = HOLDS if rel <= SAME_PEAK and edges <= SAME_EDGES else \
            PARTLY if rel <= 4 * SAME_PEAK and edges <= 5 * SAME_EDGES else NOT
    return v, ev, {'peak_rel_diff': rel, 'edge_steps': edges, 'median_log_change': med}


def _unsteady_s(ctx, n, band=True):
    m = ctx.m(n)
    parts = []
    for d in ('up', 'down'):
        b = m['branches'][d]
        j = b['band_interior_jumps'] if band else b['interior_jumps']
        r = b['band_reversals_hz'] if band else b['reversals_hz']
        kinds = '+'.join(sorted({x['kind'] for x in j}))
        parts.append(f'{d}: {len(j)} interior jump(s){f" ({kinds})" if j else ""}, '
                     f'{len(r)} reversal(s)')
    where = f'band {band_s(m["primary_band_hz"])}' if band else 'whole sweep'
    return f'{n} ({where}) ' + '; '.join(parts)


def c_nc_unsteady(exc):
    def fn(ctx):
        n = f'NC_{exc}'
        m, m0 = ctx.m(n), ctx.m('NC_none')
        ev = (f'{_unsteady_s(ctx, n)}. Roughness (RMS 2nd difference of ln ODTE, up/down) '
              f'{m["branches"]["up"]["roughness"]:.3g}/{m["branches"]["down"]["roughness"]:.3g} '
              f'against {m0["branches"]["up"]["roughness"]:.3g}/'
              f'{m0["branches"]["down"]["roughness"]:.3g} without excitation.')
        if m['band_unsteady']:
            v = HOLDS if not m0['band_unsteady'] else PARTLY
        else:
            v = NOT
        return v, ev, {'band_unsteady': m['band_unsteady'],
                       'band_unsteady_without_excitation': m0['band_unsteady']}
    return fn


def c_nc_disp(ctx):
    parts, fwd, inc, nums = [], [], [], {}
    for exc in ('driver', 'load'):
        n = f'NC_{exc}'
        if not ctx.has(n):
            continue
        m = ctx.m(n)
        r1 = ctx.study.values(ctx.name(n))['gear1_base_radius']
        parts.append(f'{exc} excitation: θ1 − θ1,static goes from '
                     f'{rad(m["gear1_first_rad"])} at '
                     f'the first point to {rad(m["gear1_final_rad"])} at the last '
                     f'({r1 * abs(m["gear1_final_rad"]) * 1e3:.3g} mm at the base circle); '
                     f'|θ1| rises between {100 * m["gear1_growth_fraction"]:.0f} % of the points')
        fwd.append(m['gear1_final_rad'] > 0)
        inc.append(grows(m))
        nums[n] = {k: m[k] for k in ('gear1_first_rad', 'gear1_final_rad',
                                     'gear1_growth_fraction')}
    m0 = ctx.m('NC_none')
    parts.append(f'without excitation |θ1 − θ1,static| stays ≤ {rad(m0["gear1_maxabs_rad"])}')
    ev = '; '.join(parts) + '. Forward is the nominal rotation direction (positive).'
    if not fwd:
        return NA, ev, nums
    v = HOLDS if all(fwd) and all(inc) else PARTLY if any(fwd) or any(inc) else NOT
    return v, ev, nums


def c_cb_shift(ctx):
    parts, ok, nums = [], [], {}
    for exc in ('none', 'driver', 'load'):
        a, b = f'NC_{exc}', f'CB_{exc}'
        if not (ctx.has(a) and ctx.has(b)):
            continue
        ba, bb = primary_band(ctx, a), primary_band(ctx, b)
        if ba and bb:
            up = bb[0] > ba[0] and bb[1] > ba[1]
            parts.append(f'{exc}: CB {band_s(bb)} against NC {band_s(ba)} (centre ×'
                         f'{band_centre(bb) / band_centre(ba):.2f})')
        else:
            up = False
            parts.append(f'{exc}: CB {band_s(bb)} against NC {band_s(ba)}')
        ok.append(up)
        nums[exc] = {'nc_band_hz': ba, 'cb_band_hz': bb}
    fa = ctx.m('CB_driver')['fn_hz'] if ctx.has('CB_driver') else None
    ev = '; '.join(parts) + (f'. Linear mesh mode: NC {hz(ctx.m("NC_driver")["fn_hz"])}, CB '
                             f'{hz(fa)}.' if fa and ctx.has('NC_driver') else '.')
    return (HOLDS if ok and all(ok) else PARTLY if any(ok) else NOT), ev, nums


def c_cb_disp(ctx):
    parts, grow, bigger, nums = [], [], [], {}
    for exc in ('none', 'driver', 'load'):
        a, b = f'NC_{exc}', f'CB_{exc}'
        ma, mb = ctx.m(a), ctx.m(b)
        grow.append(grows(mb))
        bigger.append(mb['gear1_maxabs_rad'] > ma['gear1_maxabs_rad'])
        parts.append(f'{exc}: CB max |θ1 − θ1,static| {rad(mb["gear1_maxabs_rad"])} (mean θ1 '
                     f'{rad(mb["gear1_absolute_mean_rad"])} with the wind-up), rising between '
                     f'{100 * mb["gear1_growth_fraction"]:.0f} % of the points; NC '
                     f'{rad(ma["gear1_maxabs_rad"])}')
        nums[exc] = {'cb_maxabs_rad': mb['gear1_maxabs_rad'], 'nc_maxabs_rad':
                     ma['gear1_maxabs_rad'], 'cb_growth': mb['gear1_growth_fraction']}
    ev = '; '.join(parts) + '.'
    v = HOLDS if all(grow) and all(bigger) else PARTLY if any(grow) or any(bigger) else NOT
    return v, ev, nums


def c_cb_steady(ctx):
    parts, st = [], []
    for exc in ('none', 'driver', 'load'):
        n = f'CB_{exc}'
        if ctx.has(n):
            parts.append(_unsteady_s(ctx, n))
            st.append(not ctx.m(n)['band_unsteady'])
    nc = [f'NC_{e}' for e in ('none', 'driver', 'load') if ctx.has(f'NC_{e}')]
    nc_uns = [n for n in nc if ctx.m(n)['band_unsteady']]
    ev = '; '.join(parts) + (f'. For contrast, NC is unsteady in {len(nc_uns)} of {len(nc)} '
                             f'excitation conditions'
                             + (', so the clutch has no unsteadiness to remove here.'
                                if not nc_uns else '.')
                             if nc else '.')
    return (HOLDS if all(st) else PARTLY if any(st) else NOT), ev, {'steady': st}


def _width(b, ratio):
    return steps_between(b[0], b[1], ratio) if b else None


def c_cb_narrower(ctx):
    w0 = _width(primary_band(ctx, 'CB_none'), ctx.ratio)
    parts, ok = [f'none: {band_s(primary_band(ctx, "CB_none"))} ({w0} grid steps wide)'], []
    for exc in ('driver', 'load'):
        n = f'CB_{exc}'
        if ctx.has(n):
            w = _width(primary_band(ctx, n), ctx.ratio)
            parts.append(f'{exc}: {band_s(primary_band(ctx, n))} ({w} steps)')
            ok.append(w is not None and w0 is not None and w < w0)
    ev = '; '.join(parts) + '.'
    return (HOLDS if ok and all(ok) else PARTLY if any(ok) else NOT), ev, {'widths': parts}


def _higher_runs(ctx, a, b):
    f, va, vb = paired(ctx.rows(a), ctx.rows(b), 'up')
    return runs_of(f, va >= vb)


def _cmp(ctx, a, b):
    k, n = count_lower(ctx.rows(a), ctx.rows(b))
    hr = _higher_runs(ctx, a, b)
    s = (f'{a} below {b} at {frac(k, n)} of the points; on the up sweep {a} is not lower over '
         f'{", ".join(band_s(r) for r in hr[:5]) or "nowhere"}'
         f'{" …" if len(hr) > 5 else ""}; peak '
         f'{um(ctx.m(a)["peak_odte_m"])} against {um(ctx.m(b)["peak_odte_m"])}')
    return k, n, s


def c_cb_lower(ctx):
    k, n, s = _cmp(ctx, 'CB_driver', 'NC_driver')
    return lower_verdict([k / n]), s + '.', {'lower': k, 'points': n}


def c_cico_lower(ctx):
    parts, fr, nums = [], [], {}
    for c in ('CI', 'CO'):
        for exc in ('driver', 'load'):
            k, n, s = _cmp(ctx, f'{c}_{exc}', f'NC_{exc}')
            parts.append(s)
            fr.append(k / n)
            nums[f'{c}_{exc}'] = {'lower': k, 'points': n}
    return lower_verdict(fr), '; '.join(parts) + '.', nums


def c_cico_other_side(ctx):
    other = {'CI_load': ctx.m('CI_load')['band_unsteady'],
             'CO_driver': ctx.m('CO_driver')['band_unsteady']}
    same = {'CI_driver': ctx.m('CI_driver')['band_unsteady'],
            'CO_load': ctx.m('CO_load')['band_unsteady']}
    ev = '; '.join(_unsteady_s(ctx, n) for n in ('CI_load', 'CO_driver', 'CI_driver', 'CO_load'))
    ev += '. Other side: ' + ', '.join(f'{k} {"unsteady" if v else "steady"}'
                                       for k, v in other.items())
    ev += '; same side: ' + ', '.join(f'{k} {"unsteady" if v else "steady"}'
                                      for k, v in same.items()) + '.'
    n_other = sum(other.values())
    v = HOLDS if n_other == 2 and not any(same.values()) else PARTLY if n_other else NOT
    return v, ev, {'other_side_unsteady': other, 'same_side_unsteady': same}
