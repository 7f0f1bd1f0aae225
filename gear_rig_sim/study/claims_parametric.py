"""
The claims of Figs 9-13 (claims C18-C31): the parameter families, each against its nominal case.

The families: load inertia, backlash, clutch stiffness and clutch damping ratio.
"""
from __future__ import annotations

import math

import numpy as np

from .cases import (B_NOM_UM, HALF_BACKLASH_UM, KC_CI_CO, KC_MULTIPLES, LOAD_INERTIA_FACTORS,
                    ZETA_C, ZETA_C_NOM, backlash_case, fmt_num, inertia_case, inertia_cases,
                    kc_case, zc_case)
from .claims_base import (BARELY_EDGES, BARELY_PEAK, HOLDS, NOT, PARTLY, band_centre, band_s,
                          family_change, frac, hz, jump_s, rad, um)
from .linear import kc_dt_limit_multiple
from .measures import count_lower, max_log_change, paired, steps_between


def _monotone(xs, decreasing=True):
    pairs = list(zip(xs, xs[1:]))
    if decreasing:
        return all(b < a for a, b in pairs)
    return all(b > a for a, b in pairs)


def _inertia_series(ctx, cfg, exc, key):
    out = []
    for m in LOAD_INERTIA_FACTORS:
        n = inertia_case(cfg, exc, m)
        if ctx.has(n):
            out.append((m, key(ctx.m(n))))
    return out


def c_nc_inertia_shift(ctx):
    parts, res, nums = [], [], {}
    for exc in ('driver', 'load'):
        s = _inertia_series(ctx, 'NC', exc, lambda m: m['primary_band_hz'])
        others = dict(_inertia_series(ctx, 'NC', exc, lambda m: len(m['intervals']) - 1))
        parts.append(f'{exc}: ' + ', '.join(
            f'{fmt_num(j)}x {band_s(b)}'
            + (f' (+{others[j]} other interval(s))' if others.get(j) else '')
            for j, b in s))
        lo = [b[0] for _, b in s if b]
        hi = [b[1] for _, b in s if b]

        def falls(x):
            return len(x) >= 2 and all(q <= p for p, q in zip(x, x[1:])) and x[-1] < x[0]
        res.append((falls(lo), falls(hi)))
        nums[exc] = {'bands': s, 'lower_edge_falls': falls(lo), 'upper_edge_falls': falls(hi)}
        parts[-1] += (f' (lower edge {"falls" if falls(lo) else "does not fall"}, upper edge '
                      f'{"falls" if falls(hi) else "does not fall"} monotonically)')
    ev = ('Primary overlap band by load inertia — ' + '; '.join(parts) + '. Holds when both '
          'edges fall (never rise) from 0.1x to 10x in both excitations; partly when some do.')
    flat = [x for pair in res for x in pair]
    return (HOLDS if flat and all(flat) else PARTLY if any(flat) else NOT), ev, nums


def c_nc_inertia_disp(ctx):
    sd = _inertia_series(ctx, 'NC', 'driver', lambda m: m['gear1_maxabs_rad'])
    sl = _inertia_series(ctx, 'NC', 'load', lambda m: m['gear1_maxabs_rad'])
    d_ok = _monotone([v for _, v in sd], True)
    l_ok = _monotone([v for _, v in sl], False)
    ev = ('max |θ1 − θ1,static| by load inertia — driver excitation: ' +
          ', '.join(f'{fmt_num(j)}x {rad(v)}' for j, v in sd) + '; load excitation: ' +
          ', '.join(f'{fmt_num(j)}x {rad(v)}' for j, v in sl) + '.')
    return (HOLDS if d_ok and l_ok else PARTLY if d_ok or l_ok else NOT), ev, \
        {'driver': sd, 'load': sl}


def _centre_spread(ctx, names):
    c = [band_centre(ctx.m(n)['primary_band_hz']) for n in names if ctx.has(n)
         and ctx.m(n)['primary_band_hz']]
    return (max(c) / min(c) - 1) if len(c) >= 2 else 0.0


def c_nc_inertia_dominant(ctx):
    out, nums = [], {}
    for cfg in ('NC', 'CB'):
        names = inertia_cases(cfg, 'driver') + inertia_cases(cfg, 'load')
        med_d, _ = family_change(ctx, inertia_cases(cfg, 'driver'), f'{cfg}_driver')
        med_l, _ = family_change(ctx, inertia_cases(cfg, 'load'), f'{cfg}_load')
        spread = _centre_spread(ctx, names)
        d = [ctx.m(n)['gear1_maxabs_rad'] for n in names if ctx.has(n)]
        dr = max(d) / min(d) if d and min(d) > 0 else float('inf')
        nums[cfg] = {'median_log_change': max(med_d, med_l), 'band_centre_spread': spread,
                     'displacement_range': dr}
        out.append(f'{cfg}: ODTE changes by a median factor up to '
                   f'×{math.exp(max(med_d, med_l)):.2f}'
                   f', the band centre spreads by {100 * spread:.0f} %, max displacement ranges '
                   f'×{dr:.2f} over the inertias')
    nc, cb = nums['NC'], nums['CB']
    a = (nc['band_centre_spread'] >= 0.10
         and nc['band_centre_spread'] > 3 * cb['band_centre_spread'])
    b = nc['displacement_range'] >= 2
    ev = '; '.join(out) + ('. Verdict: NC band centre spread ≥ 10 % and > 3× CB\'s, and NC '
                           'displacement varying at least ×2.')
    return (HOLDS if a and b else PARTLY if a or b else NOT), ev, nums


def c_cb_inertia_steady(ctx):
    names = inertia_cases('CB', 'driver') + inertia_cases('CB', 'load')
    names = [n for n in names if ctx.has(n)]
    uns = [n for n in names if ctx.m(n)['band_unsteady']]
    spread = _centre_spread(ctx, names)
    bands = ', '.join(f'{n} {band_s(ctx.m(n)["primary_band_hz"])}' for n in names
                      if n.endswith(('J0.1', 'J10')) or n in ('CB_driver', 'CB_load'))
    nc_spread = _centre_spread(ctx, inertia_cases('NC', 'driver') + inertia_cases('NC', 'load'))
    ev = (f'{len(uns)} of {len(names)} CB load-inertia cases unsteady over their band '
          f'({", ".join(uns) or "none"}); band centres spread by {100 * spread:.1f} % (NC: '
          f'{100 * nc_spread:.0f} %). {bands}.')
    steady, still = not uns, spread <= 0.05
    return (HOLDS if steady and still else PARTLY if steady or still else NOT), ev, \
        {'unsteady': uns, 'centre_spread': spread}


def c_cb_j10_superharmonic(ctx):
    fn = ctx.m('CB_driver')['fn_hz']
    lo, hi = fn / 2 / 1.2, fn / 2 * 1.2
    parts, best_in, best_all, nums = [], 0.0, 0.0, {}
    for exc in ('driver', 'load'):
        a, b = inertia_case('CB', exc, 10.0), f'CB_{exc}'
        if not (ctx.has(a) and ctx.has(b)):
            continue
        r_in, r_all, f_all = 0.0, 0.0, None
        for d in ('up', 'down'):
            f, va, vb = paired(ctx.rows(a), ctx.rows(b), d)
            r = va / vb
            i = int(np.argmax(r))
            if r[i] > r_all:
                r_all, f_all = float(r[i]), float(f[i])
            sel = (f >= lo) & (f <= hi)
            if np.any(sel):
                r_in = max(r_in, float(r[sel].max()))
        parts.append(f'{exc}: largest ODTE ratio (10x / 1x) {r_in:.3f} within {hz(lo)}–{hz(hi)} '
                     f'(fn/2 = {hz(fn / 2)} ± 20 %), {r_all:.3f} anywhere (at {hz(f_all)})')
        best_in, best_all = max(best_in, r_in), max(best_all, r_all)
        nums[exc] = {'ratio_in_window': r_in, 'ratio_max': r_all, 'at_hz': f_all}
    ev = '; '.join(parts) + '.'
    v = HOLDS if best_in >= 1.5 and best_in >= best_all - 1e-12 else \
        NOT if best_in < 1.1 else PARTLY
    return v, ev, nums


def c_cb_inertia_disp(ctx):
    parts, nums = [], {}
    ok = []
    for exc in ('driver', 'load'):
        s = []
        for j in LOAD_INERTIA_FACTORS:
            n = inertia_case('CB', exc, j)
            if ctx.has(n):
                m = ctx.m(n)
                loc = m['gear1_maxabs_rad'] / max(m['gear1_median_abs_rad'], 1e-300)
                s.append((j, m['gear1_maxabs_rad'], m['gear1_maxabs_at_hz'], loc))
        parts.append(f'{exc}: ' + ', '.join(f'{fmt_num(j)}x {rad(v)} at {hz(f)} '
                                            f'(max/median ×{loc:.1f})' for j, v, f, loc in s))
        nums[exc] = s
        d = {j: (v, loc) for j, v, _, loc in s}
        if 10.0 in d and 1.0 in d:
            ok.append(d[10.0][1] >= 3 and d[10.0][0] > 2 * d[1.0][0])
    nc = ctx.m('NC_driver')['gear1_maxabs_rad']
    ev = ('max |θ1 − θ1,static| (where; peak over median) — ' + '; '.join(parts) +
          f'. For scale, NC with driver excitation reaches {rad(nc)}. Verdict: at 10x a localised '
          f'rise (max/median ≥ 3) more than twice the 1x maximum.')
    return (HOLDS if ok and all(ok) else PARTLY if any(ok) else NOT), ev, nums


def c_cb_disp_driver_vs_load(ctx):
    res, parts = [], []
    for j in LOAD_INERTIA_FACTORS:
        a, b = inertia_case('CB', 'driver', j), inertia_case('CB', 'load', j)
        if ctx.has(a) and ctx.has(b):
            va, vb = ctx.m(a)['gear1_maxabs_rad'], ctx.m(b)['gear1_maxabs_rad']
            res.append(va > vb)
            parts.append(f'{fmt_num(j)}x {rad(va)} vs {rad(vb)}')
    nc = []
    for j in LOAD_INERTIA_FACTORS:
        a, b = inertia_case('NC', 'driver', j), inertia_case('NC', 'load', j)
        if ctx.has(a) and ctx.has(b):
            nc.append(ctx.m(a)['gear1_maxabs_rad'] > ctx.m(b)['gear1_maxabs_rad'])
    ev = ('CB max |θ1 − θ1,static|, driver vs load excitation: ' + ', '.join(parts) +
          f'. Driver larger in {sum(res)} of {len(res)} inertias (NC: {sum(nc)} of {len(nc)}).')
    return (HOLDS if res and all(res) else PARTLY if any(res) else NOT), ev, \
        {'cb_driver_larger': res, 'nc_driver_larger': nc}


def _backlash_series(ctx, cfg, key):
    return [(b, key(ctx.m(backlash_case(cfg, b)))) for b in HALF_BACKLASH_UM
            if ctx.has(backlash_case(cfg, b))]


def c_nc_backlash(ctx):
    sp = _backlash_series(ctx, 'NC', lambda m: m['peak_odte_m'])
    sm = _backlash_series(ctx, 'NC', lambda m: m['branches']['down']['log_mean_odte_m'])
    tol = 0.02

    def trend(series):
        v = [x for _, x in series]
        falls = v[-1] < v[0] * (1 - tol)
        never_rises = all(b <= a * (1 + tol) for a, b in zip(v, v[1:]))
        return falls and never_rises, v[-1] >= v[0] * (1 - tol)
    (dec_p, up_p), (dec_m, up_m) = trend(sp), trend(sm)
    k, n = count_lower(ctx.rows(backlash_case('NC', B_NOM_UM)),
                       ctx.rows(backlash_case('NC', HALF_BACKLASH_UM[0])))
    same = [b for b in HALF_BACKLASH_UM[1:] if b != B_NOM_UM and ctx.has(backlash_case('NC', b))
            and max_log_change(ctx.rows(backlash_case('NC', b)),
                               ctx.rows(backlash_case('NC', B_NOM_UM))) < 1e-6]
    ev = ('Peak ODTE by half backlash b: ' +
          ', '.join(f'{fmt_num(b)} µm {um(v)}' for b, v in sp) +
          '; down-sweep geometric-mean ODTE: ' +
          ', '.join(f'{fmt_num(b)} µm {um(v)}' for b, v in sm) +
          f'. ODTE at b = {fmt_num(B_NOM_UM)} µm is below b = '
          f'{fmt_num(HALF_BACKLASH_UM[0])} µm at '
          f'{frac(k, n)} of the points.' +
          (f' b = {", ".join(fmt_num(b) for b in same)} µm give the nominal curve to within 1e-6 '
           f'at every point: with no back-side contact the gap size is only an offset of the '
           f'DTE.' if same else '') +
          ' Holds when both measures fall by more than 2 % from the smallest to the largest b '
          'without rising by more than 2 % between neighbours; does not hold when neither falls.')
    v = HOLDS if dec_p and dec_m else NOT if up_p and up_m else PARTLY
    return v, ev, {'peak': sp, 'mean_down': sm, 'nominal_lower_than_smallest': [k, n]}


def c_nc_b5(ctx):
    n = backlash_case('NC', HALF_BACKLASH_UM[0])
    m = ctx.m(n)
    bs = m['backside_max_fraction']
    hard = [iv for iv in m['intervals'] if iv['kind'] == 'hardening']
    runs = m['branches']['up']['backside_runs_hz'] + m['branches']['down']['backside_runs_hz']
    hard_bs = [iv for iv in hard if any(r[0] <= iv['hi_hz'] and r[1] >= iv['lo_hz'] for r in runs)]
    m0 = ctx.m('NC_driver')
    ev = (f'b = {fmt_num(HALF_BACKLASH_UM[0])} µm: back-side contact at {m["backside_points"]}/'
          f'{m["ok_points"]} points, up to {100 * bs:.1f} % of a window (nominal b: '
          f'{m0["backside_points"]} points); back-side runs up '
          f'{", ".join(band_s(r) for r in m["branches"]["up"]["backside_runs_hz"]) or "none"}'
          f', down '
          f'{", ".join(band_s(r) for r in m["branches"]["down"]["backside_runs_hz"]) or "none"}. '
          f'Hardening loops (up branch higher): '
          f'{", ".join(band_s([i["lo_hz"], i["hi_hz"]]) for i in hard) or "none"}; '
          f'{len(hard_bs)} of them overlap the back-side contact. Overlap band '
          f'{band_s(m["primary_band_hz"])} ({m["primary_kind"]}) against '
          f'{band_s(m0["primary_band_hz"])} at the nominal b; jumps on the down sweep: '
          f'{", ".join(jump_s(j) for j in m["branches"]["down"]["jumps"]) or "none"}.')
    v = HOLDS if bs > 0 and hard_bs else PARTLY if bs > 0 or hard else NOT
    return v, ev, {'backside_points': m['backside_points'], 'backside_max_fraction': bs,
                   'hardening_intervals': hard}


def c_cb_backlash(ctx):
    out, nums = [], {}
    for cfg in ('CB', 'NC'):
        names = [backlash_case(cfg, b) for b in HALF_BACKLASH_UM]
        med, peak = family_change(ctx, names, backlash_case(cfg, B_NOM_UM))
        b0 = ctx.m(backlash_case(cfg, B_NOM_UM))['primary_band_hz']
        edges = 0
        for n in names:
            b = ctx.m(n)['primary_band_hz'] if ctx.has(n) else None
            if b and b0:
                edges = max(edges, steps_between(b[0], b0[0], ctx.ratio),
                            steps_between(b[1], b0[1], ctx.ratio))
            elif b != b0:
                edges = 10 ** 6
        nums[cfg] = {'median_log_change': med, 'peak_change': peak, 'edge_steps': edges}
        out.append(f'{cfg}: peak ODTE changes by up to {100 * peak:.1f} %, the median point by '
                   f'×{math.exp(med):.3f}, band edges move up to '
                   f'{edges if edges < 10 ** 6 else "∞ (a band appears or vanishes)"} grid steps')
    c = nums['CB']
    ev = '; '.join(out) + '.'
    v = HOLDS if c['peak_change'] <= BARELY_PEAK and c['edge_steps'] <= BARELY_EDGES else \
        PARTLY if c['peak_change'] <= 2.5 * BARELY_PEAK else NOT
    return v, ev, nums


def c_cb_no_backside(ctx):
    n = backlash_case('CB', HALF_BACKLASH_UM[0])
    m = ctx.m(n)
    runs = m['branches']['up']['backside_runs_hz'] + m['branches']['down']['backside_runs_hz']
    nc = ctx.m(backlash_case('NC', HALF_BACKLASH_UM[0]))
    ev = (f'CB at b = {fmt_num(HALF_BACKLASH_UM[0])} µm: back-side contact at '
          f'{frac(m["backside_points"], m["ok_points"])} of the points, up to '
          f'{100 * m["backside_max_fraction"]:.1f} % of a window, over '
          f'{", ".join(band_s(r) for r in runs) or "nowhere"} '
          f'(NC: {nc["backside_points"]} points, '
          f'up to {100 * nc["backside_max_fraction"]:.1f} %).')
    return (HOLDS if m['backside_points'] == 0 else NOT), ev, \
        {'backside_points': m['backside_points'],
         'backside_max_fraction': m['backside_max_fraction']}


def _kc_line(ctx, n, mult):
    st = ctx.status(n)
    if st['status'] == 'refused':
        return f'{fmt_num(mult)}x refused ({st["reason"]})', None
    if not ctx.has(n):
        return None, None
    m = ctx.m(n)
    iv = len(m['intervals'])
    return (f'{fmt_num(mult)}x {"UNSTEADY" if m["unsteady"] else "steady"} '
            f'({sum(len(m["branches"][d]["jumps"]) for d in ("up", "down"))} jumps, '
            f'{sum(len(m["branches"][d]["reversals_hz"]) for d in ("up", "down"))} reversals, '
            f'{iv} multi-valued interval(s), peak {um(m["peak_odte_m"])}, input clutch '
            f'disengaged at {m["clutch_in_disengaged_points"]}/{m["ok_points"]} points, up to '
            f'{100 * m["clutch_in_max_disengaged_fraction"]:.0f} % of a window, '
            f'{m["clutch_in_disengage_events"]} disengagements)'), m['unsteady']


def loop_gone(ctx, n, nominal) -> bool:
    """No multi-valued interval of n overlaps the nominal case's overlap band."""
    b0 = ctx.m(nominal)['primary_band_hz']
    return bool(b0) and not any(iv['lo_hz'] <= b0[1] and iv['hi_hz'] >= b0[0]
                                for iv in ctx.m(n)['intervals'])


def _above_threshold(series):
    """
    Return True if the flags are False up to some point and True from there on.

    At least one flag must be True.
    """
    flags = [u for _, u in series]
    return any(flags) and all(flags[flags.index(True):])


def c_kc(ctx):
    parts, series = [], []
    for mult in KC_MULTIPLES:
        s, u = _kc_line(ctx, kc_case('CB', mult), mult)
        if s:
            parts.append(s)
        if u is not None:
            series.append((mult, u))
    dt = ctx.study.values(ctx.name('CB_driver'))['dt']
    limit = kc_dt_limit_multiple(dt)
    flags = [u for _, u in series]
    k_star = None
    for i in range(len(flags) + 1):
        if not any(flags[:i]) and all(flags[i:]) and any(flags):
            k_star = series[i - 1][0] if i else None
            break
    gone = [(mult, loop_gone(ctx, kc_case('CB', mult), 'CB_driver')) for mult in KC_MULTIPLES
            if ctx.has(kc_case('CB', mult))]
    flat = [fmt_num(mult) + 'x' for mult in KC_MULTIPLES
            if ctx.has(kc_case('CB', mult)) and not ctx.m(kc_case('CB', mult))['intervals']]
    unst = _above_threshold(series)
    unst_any = any(u for m, u in series if m > 1.0)
    lost = any(g for m, g in gone if m > 1.0)
    ev = ('CB, driver excitation, clutch stiffness multiples of 15e3 N m/rad (whole sweep): ' +
          '; '.join(parts) + '. The nominal overlap band '
          f'({band_s(ctx.m("CB_driver")["primary_band_hz"])}) has no loop left at: '
          f'{", ".join(fmt_num(m) + "x" for m, g in gone if g) or "none"}; no multi-valued '
          f'interval at all at: {", ".join(flat) or "none"}. Unsteady from some multiple on: '
          f'{"yes" if unst else "no"} (anywhere above 1x: {"yes" if unst_any else "no"}); the '
          f'typical loop lost somewhere above 1x: {"yes" if lost else "no"}. Holds when both '
          f'happen; partly when one does. At dt = {dt:g} s '
          f'the stability check accepts up to about {limit:.3g}x.')
    v = HOLDS if unst and lost else PARTLY if unst_any or lost else NOT
    return v, ev, {'series': series, 'steady_up_to': k_star, 'loop_gone': gone,
                   'dt_limit_multiple': limit}


def c_kc_cico(ctx):
    parts, res = [], []

    def feats(cfg):
        hi = kc_case(cfg, KC_CI_CO)
        return (ctx.m(f'{cfg}_driver')['unsteady'], ctx.m(hi)['unsteady'],
                loop_gone(ctx, hi, f'{cfg}_driver'))

    def say(cfg, f):
        return (f'{cfg}: 1x {"unsteady" if f[0] else "steady"}, {fmt_num(KC_CI_CO)}x '
                f'{"unsteady" if f[1] else "steady"} with the 1x loop '
                f'{"gone" if f[2] else "still there"}')
    cb = feats('CB')
    for cfg in ('CI', 'CO'):
        f = feats(cfg)
        m = ctx.m(kc_case(cfg, KC_CI_CO))
        side = 'in' if cfg == 'CI' else 'out'
        parts.append(say(cfg, f) + f' (clutch disengaged at '
                     f'{m[f"clutch_{side}_disengaged_points"]}/{m["ok_points"]} points)')
        res.append(f == cb)
    ev = '; '.join(parts) + f'; against {say("CB", cb)}. Similar = the same three findings.'
    return (HOLDS if all(res) else PARTLY if any(res) else NOT), ev, {'match_cb': res}


def c_zc(ctx):
    parts, ok = [], []
    m0 = ctx.m('CB_driver')
    b0 = m0['primary_band_hz']
    for z in ZETA_C:
        n = zc_case(z)
        if not ctx.has(n):
            continue
        m = ctx.m(n)
        b = m['primary_band_hz']
        pk = (m['peak_odte_m'] - m0['peak_odte_m']) / m0['peak_odte_m']
        edges = (max(steps_between(b[0], b0[0], ctx.ratio), steps_between(b[1], b0[1], ctx.ratio))
                 if b and b0 else (0 if b == b0 else 10 ** 6))
        ok.append(abs(pk) <= BARELY_PEAK and edges <= BARELY_EDGES and
                  m['unsteady'] == m0['unsteady'])
        parts.append(f'ζc = {fmt_num(z)}: peak {um(m["peak_odte_m"])} ({100 * pk:+.1f} %), band '
                     f'{band_s(b)}, {"UNSTEADY" if m["unsteady"] else "steady"}')
    ev = ('CB, driver excitation — ' + '; '.join(parts) + f'. "Little effect" means peak within '
          f'{100 * BARELY_PEAK:.0f} %, band edges within {BARELY_EDGES} grid steps and the same '
          f'steadiness as at ζc = {ZETA_C_NOM:g}: true for {sum(ok)} of {len(ok)} values.')
    return (HOLDS if all(ok) else PARTLY if sum(ok) * 2 >= len(ok) else NOT), ev, {'ok': ok}
