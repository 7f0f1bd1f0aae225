"""``paper_study``: the paper's parametric study (sections 3 and 4) regenerated from offline sweeps,
with a claim-by-claim verdict.

    paper_study                                  # the paper's settings, every case, all cores
    paper_study --doc docs/paper_reproduction.md # ... and write the verdict page there too
    paper_study --quick                          # coarse grid, short windows: a look in seconds
    paper_study --only fig11,fig12 --jobs 2      # just the cases those figures need
    paper_study --report-only                    # re-analyse the CSVs already in --out

Every case is an up-and-down sweep (``sweep.run_many`` over ``sweep.SweepSpec``, in parallel).
Into ``--out`` (default ``runs/paper_study/``) go one CSV per case (``sweep.write_csv``), one PNG
per figure, ``results.json`` (every number a verdict uses) and ``paper_reproduction.md`` (the
verdicts). The analysis reads the CSVs back, so every quoted number comes from the files written.

The case values (inertia factors, backlashes, clutch stiffness multiples, damping ratios) are the
module constants below; the paper does not state its own. The paper's Fig. 11 labels b, the HALF
backlash; the ``backlash`` parameter is the total 2b, so b = 5 um is ``backlash=1e-5``.

Exit codes: 0 done (refused or faulted cases are results, reported in the page); 2 bad input.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..cli.batch_sweep import _number
from ..common.files import atomic_write as _atomic_write
from ..sweep.summary import BAND_TOLERANCE, JUMP_RATIO, branch, find_jumps, runs_of, summarize
from ..model.gear_pair import GearPair, linear_system, stable_dt_limit
from ..model.params import ParameterError, model_defaults
from ..sweep.grid import sweep_plan
from ..sweep.results import read_csv, write_csv
from ..sweep.runner import SweepSpec, run_many

PROG = 'paper_study'
DEFAULT_OUT = os.path.join('runs', 'paper_study')
DOC_NAME = 'paper_reproduction.md'

#: the paper's sweep (section 3): 1000-5000 Hz, constant ratio, 1e5 steps discarded, 1e4 averaged
PAPER = dict(f_start=1000.0, f_stop=5000.0, ratio=1.01, settle_steps=100_000, average_steps=10_000)
#: --quick: the features of interest lie in 1200-4500 Hz
QUICK = dict(f_start=1200.0, f_stop=4500.0, ratio=1.05, settle_steps=5000, average_steps=2000)

I_NOM = 7.875e-3                      # every inertia of Table 1, kg m^2
# Figs 9, 10: "one-tenth to ten times"; the decade ends and nominal keep the whole study
# (57 cases with 0.5x and 2x as well) inside its 4-minute budget on two cores.
LOAD_INERTIA_FACTORS = (0.1, 1.0, 10.0)
HALF_BACKLASH_UM = (5.0, 20.0, 50.0, 200.0)               # Fig 11: b (half backlash); 200 nominal
KC_MULTIPLES = (0.1, 0.5, 1.0, 2.0, 10.0, 100.0, 1000.0, 5e4)  # Fig 12, x 15e3 N m/rad
KC_CI_CO = 1000.0                     # Fig 12 "similar under CI and CO": checked at this multiple
ZETA_C = (0.0, 0.02, 0.07, 0.2, 0.5)                      # Fig 13; 0.07 nominal
KC_NOM = 15e3
ZETA_C_NOM = 0.07
B_NOM_UM = 200.0

HOLDS, PARTLY, NOT, NA = 'holds', 'partly', 'does not hold', 'not assessed'

#: a reversal: a point whose ODTE is this factor above (or below) both neighbours
REVERSAL_RATIO = 1.1
#: thresholds of the verdicts (stated in the page)
ENTIRE_RANGE = 0.95         # "over the entire frequency range": at least this fraction of points
SAME_PEAK = 0.05            # "almost the same": peak ODTE within 5 % ...
SAME_EDGES = 2              # ... and band edges within 2 grid steps
BARELY_PEAK = 0.10          # "barely / little / not much": peak within 10 % ...
BARELY_EDGES = 5            # ... and band edges within 5 grid steps


def _fmt_num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f'{x:g}'


# ------------------------------------------------------------------------------------- cases

@dataclass
class Case:
    name: str
    values: dict
    group: str
    note: str = ''


@dataclass(frozen=True)
class Reading:
    """Another reading of a modelling choice: nominal case -> the case run under this reading."""
    key: str
    title: str
    what: str
    subs: dict
    unaffected: Callable[[dict], bool]


def _alt_name(base: str, key: str) -> str:
    return f'{base}__{key}'


def _base_cases() -> list[Case]:
    out = []
    for cfg in ('NC', 'CB'):
        for exc in ('none', 'driver', 'load'):
            out.append(Case(f'{cfg}_{exc}', {'clutch_config': cfg, 'excitation': exc}, 'base'))
    for cfg in ('CI', 'CO'):
        for exc in ('driver', 'load'):
            out.append(Case(f'{cfg}_{exc}', {'clutch_config': cfg, 'excitation': exc}, 'base'))
    return out


def inertia_case(cfg: str, exc: str, m: float) -> str:
    return f'{cfg}_{exc}' if m == 1.0 else f'{cfg}_{exc}_J{_fmt_num(m)}'


def backlash_case(cfg: str, b_um: float) -> str:
    return f'{cfg}_driver' if b_um == B_NOM_UM else f'{cfg}_driver_b{_fmt_num(b_um)}um'


def kc_case(cfg: str, m: float) -> str:
    return f'{cfg}_driver' if m == 1.0 else f'{cfg}_driver_kc{_fmt_num(m)}'


def zc_case(z: float) -> str:
    return 'CB_driver' if z == ZETA_C_NOM else f'CB_driver_zc{_fmt_num(z)}'


ALT_BASES = ('NC_none', 'NC_driver', 'CB_driver')
READINGS = (
    Reading('gapoff', 'no mesh damping inside the backlash',
            '`mesh_damping_in_backlash=false`: the mesh damping acts only with the teeth in '
            'contact (the default follows eq. (1) as printed, with c acting inside the gap too)',
            {b: _alt_name(b, 'gapoff') for b in ALT_BASES}, lambda v: False),
    Reading('ksr1.5', 'stiffness ratio 1.5',
            '`mesh_stiffness_ratio=1.5`: double-contact stiffness 1.5x the single-contact one '
            '(default 2); the paper gives no amplitude for its rectangular wave',
            {b: _alt_name(b, 'ksr1.5') for b in ALT_BASES}, lambda v: False),
    Reading('ksr3', 'stiffness ratio 3',
            '`mesh_stiffness_ratio=3`', {b: _alt_name(b, 'ksr3') for b in ALT_BASES},
            lambda v: False),
    Reading('clamp', 'clutch torque clamped at 0',
            '`clutch_torque_clamp=true`: an engaged clutch cannot transmit a negative torque '
            '(eq. (2) as printed lets the damping term pull); no effect without clutches',
            {'CB_driver': _alt_name('CB_driver', 'clamp'),
             kc_case('CB', 1000.0): _alt_name(kc_case('CB', 1000.0), 'clamp')},
            lambda v: v.get('clutch_config', 'NC') == 'NC'),
    Reading('amp6um', 'excitation = resulting gear vibration',
            'the 3 um is the resulting vibration of the gears, not the free-inertia displacement '
            'of the excited body. In NC the excited chain is a free rigid body far below the '
            'mesh mode, so the gears move by Theta*J_exc/(J1+J2) = Theta/2: `excitation_amplitude'
            '=6e-6` gives 3 um of gear vibration. With a clutch the ratio depends on frequency '
            '(see the note below), so clutch cases keep the default reading',
            {'NC_driver': _alt_name('NC_driver', 'amp6um'),
             'NC_load': _alt_name('NC_load', 'amp6um')},
            lambda v: v.get('excitation', 'none') == 'none' or v.get('clutch_config') != 'NC'),
)
READING_VALUES = {'gapoff': {'mesh_damping_in_backlash': False},
                  'ksr1.5': {'mesh_stiffness_ratio': 1.5}, 'ksr3': {'mesh_stiffness_ratio': 3.0},
                  'clamp': {'clutch_torque_clamp': True}, 'amp6um': {'excitation_amplitude': 6e-6}}


def build_cases() -> list[Case]:
    """Every case of the study, in run order; names are unique."""
    cases = _base_cases()
    for cfg in ('NC', 'CB'):
        for exc in ('driver', 'load'):
            for m in LOAD_INERTIA_FACTORS:
                if m != 1.0:
                    cases.append(Case(inertia_case(cfg, exc, m),
                                      {'clutch_config': cfg, 'excitation': exc,
                                       'load_inertia': I_NOM * m}, 'inertia'))
    for cfg in ('NC', 'CB'):
        for b in HALF_BACKLASH_UM:
            if b != B_NOM_UM:
                cases.append(Case(backlash_case(cfg, b),
                                  {'clutch_config': cfg, 'excitation': 'driver',
                                   'backlash': 2.0 * b * 1e-6}, 'backlash',
                                  f'b = {_fmt_num(b)} um (backlash = 2b)'))
    for m in KC_MULTIPLES:
        if m != 1.0:
            cases.append(Case(kc_case('CB', m), {'clutch_config': 'CB', 'excitation': 'driver',
                                                 'clutch_stiffness': KC_NOM * m}, 'kc'))
    for cfg in ('CI', 'CO'):
        cases.append(Case(kc_case(cfg, KC_CI_CO), {'clutch_config': cfg, 'excitation': 'driver',
                                                   'clutch_stiffness': KC_NOM * KC_CI_CO}, 'kc'))
    for z in ZETA_C:
        if z != ZETA_C_NOM:
            cases.append(Case(zc_case(z), {'clutch_config': 'CB', 'excitation': 'driver',
                                           'clutch_damping_ratio': z}, 'zc'))
    by = {c.name: c for c in cases}
    for rd in READINGS:
        for base, alt in rd.subs.items():
            cases.append(Case(alt, {**by[base].values, **READING_VALUES[rd.key]}, 'alt',
                              rd.title))
    names = [c.name for c in cases]
    assert len(names) == len(set(names)), 'duplicate case names'
    return cases


def _j(cfg, exc):
    return [inertia_case(cfg, exc, m) for m in LOAD_INERTIA_FACTORS]


FIGURES: dict[str, tuple[str, list[str]]] = {
    'fig03': ('NC, no excitation', ['NC_none']),
    'fig04': ('NC, driver excitation', ['NC_none', 'NC_driver']),
    'fig05': ('NC gear displacement by excitation', ['NC_none', 'NC_driver', 'NC_load']),
    'fig06': ('CB by excitation: ODTE and gear displacement',
              ['CB_none', 'CB_driver', 'CB_load', 'NC_none', 'NC_driver', 'NC_load']),
    'fig07': ('NC against CB, driver excitation', ['NC_driver', 'CB_driver']),
    'fig08': ('CI and CO, driver and load excitation',
              ['NC_driver', 'NC_load', 'CI_driver', 'CI_load', 'CO_driver', 'CO_load']),
    'fig09': ('NC, load inertia', _j('NC', 'driver') + _j('NC', 'load')),
    'fig10': ('CB, load inertia', _j('CB', 'driver') + _j('CB', 'load') + _j('NC', 'driver')
              + _j('NC', 'load')),
    'fig11': ('backlash, NC and CB, driver excitation',
              [backlash_case(c, b) for c in ('NC', 'CB') for b in HALF_BACKLASH_UM]),
    'fig12': ('clutch stiffness, CB (and CI, CO), driver excitation',
              [kc_case('CB', m) for m in KC_MULTIPLES] + ['CI_driver', 'CO_driver',
                                                          kc_case('CI', KC_CI_CO),
                                                          kc_case('CO', KC_CI_CO)]),
    'fig13': ('clutch damping ratio, CB, driver excitation', [zc_case(z) for z in ZETA_C]),
    'alt': ('other readings of modelling choices',
            sorted({n for rd in READINGS for kv in rd.subs.items() for n in kv}
                   | {'NC_none', 'NC_driver', 'NC_load', 'CB_driver', 'CB_none', 'CB_load'})),
}


def figure_key(text: str) -> str:
    t = text.strip().lower()
    if t == 'alt':
        return t
    t = t.removeprefix('fig').removeprefix('ure').strip()
    if t.isdigit() and f'fig{int(t):02d}' in FIGURES:
        return f'fig{int(t):02d}'
    raise ParameterError('only', f'{text!r} is not one of {", ".join(FIGURES)} (or 3..13)')


# ---------------------------------------------------------------------------------- analysis

def _key(f: float) -> float:
    return round(float(f), 6)


def paired(rows_a, rows_b, direction, key='odte_m'):
    """(freqs, a, b) on the frequencies both have, in increasing frequency."""
    fa, va = branch(rows_a, direction, key)
    fb, vb = branch(rows_b, direction, key)
    mb = {_key(f): v for f, v in zip(fb, vb)}
    trip = sorted((float(f), float(v), float(mb[_key(f)])) for f, v in zip(fa, va)
                  if _key(f) in mb)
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
    """Contiguous frequency runs where the branches differ (relative > tolerance).

    Runs separated by at most ``gap`` agreeing grid points are merged. Each interval gives its
    edges, points, the hysteresis area sum|ln(up/down)| and the mean ln(up/down) (> 0: the up
    branch is higher, a hardening loop; < 0: the down branch is higher, softening).
    """
    fd, vd = branch(rows, 'down')
    dmap = {_key(x): v for x, v in zip(fd, vd)}
    fu, vu = branch(rows, 'up')
    pts = sorted((float(x), float(v), float(dmap[_key(x)])) for x, v in zip(fu, vu)
                 if _key(x) in dmap)
    diff = []
    for x, u, d in pts:
        lo = min(u, d)
        diff.append(lo > 0 and abs(u - d) / lo > tolerance)
    out = []
    i, n = 0, len(pts)
    while i < n:
        if not diff[i]:
            i += 1
            continue
        j = i
        while True:
            k = j + 1
            while k < n and not diff[k] and k - j - 1 < gap:
                k += 1
            if k < n and diff[k]:
                j = k
            else:
                break
        sel = [pts[t] for t in range(i, j + 1) if diff[t]]
        lr = [math.log(u / d) for _, u, d in sel]
        out.append({'lo_hz': pts[i][0], 'hi_hz': pts[j][0], 'points': len(sel),
                    'area': float(sum(abs(x) for x in lr)),
                    'mean_ln_up_over_down': float(np.mean(lr)),
                    'kind': 'hardening' if np.mean(lr) > 0 else 'softening'})
        i = j + 1
    return out


def reversals(freqs, vals, lo=None, hi=None) -> list[float]:
    """Frequencies of interior points (in sweep order) that stand REVERSAL_RATIO above or below
    both neighbours; restricted to [lo, hi] when given (all three points inside)."""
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
    """Jumps of the same kind on consecutive grid steps as one (a transition spread over two
    points is one jump)."""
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


def mesh_mode_frequency(values: dict) -> float:
    """Frequency (Hz) of the linearised mode (teeth and clutches engaged) that stores the largest
    fraction of its strain energy in the mesh: the mesh mode, whatever the clutch stiffness."""
    m, k, _ = linear_system(values)
    r1, r2 = values['gear1_base_radius'], values['gear2_base_radius']
    s = 1.0 / np.sqrt(np.diag(m))                  # M is diagonal
    w2, q = np.linalg.eigh(k * s[:, None] * s[None, :])
    best = (-1.0, 0.0)
    for i in range(len(w2)):
        if w2[i] <= 1e-9 * w2.max():
            continue                               # the rigid-body mode
        phi = q[:, i] * s
        share = values['mesh_stiffness'] * (r1 * phi[0] - r2 * phi[1]) ** 2 / (phi @ k @ phi)
        if share > best[0]:
            best = (share, math.sqrt(w2[i]) / (2 * math.pi))
    return best[1]


def _log_dist(f, lo, hi) -> float:
    if lo <= f <= hi:
        return 0.0
    return min(abs(math.log(f / lo)), abs(math.log(f / hi)))


def pick_primary(intervals, fn) -> dict | None:
    """The overlap band of the primary resonance: of the intervals that end below 1.05 fn (a
    softening loop lies below the linear mesh-mode frequency fn), the highest; without one, the
    interval nearest fn in log frequency."""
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
            m[f'clutch_{side}_disengage_events'] = int(col(f'clutch_{side}_disengage_events').sum())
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
    """'Increases with time': |displacement| rises at >= 60 % of the steps between points and
    ends at least twice where it started."""
    return (m.get(f'{g}_growth_fraction', 0) >= 0.6
            and abs(m.get(f'{g}_final_rad', 0)) >= 2 * abs(m.get(f'{g}_first_rad', 0)))


def median_log_change(rows_a, rows_b) -> float:
    """Median over both branches' points of |ln(ODTE_a / ODTE_b)|."""
    vals = []
    for d in ('up', 'down'):
        _, a, b = paired(rows_a, rows_b, d)
        good = (a > 0) & (b > 0)
        vals += list(np.abs(np.log(a[good] / b[good])))
    return float(np.median(vals)) if vals else float('nan')


def max_log_change(rows_a, rows_b) -> float:
    """Largest |ln(ODTE_a / ODTE_b)| over both branches' common points."""
    vals = [0.0]
    for d in ('up', 'down'):
        _, a, b = paired(rows_a, rows_b, d)
        good = (a > 0) & (b > 0)
        vals += list(np.abs(np.log(a[good] / b[good])))
    return float(max(vals))


def steps_between(f1, f2, ratio) -> int:
    return int(round(abs(math.log(f1 / f2)) / math.log(ratio)))


def kc_dt_limit_multiple(dt: float) -> float:
    """Largest clutch stiffness multiple (CB) for which dt passes the stability check."""
    v = model_defaults()
    v['clutch_config'] = 'CB'
    v['dt'] = dt

    def ok(mult):
        v['clutch_stiffness'] = KC_NOM * mult
        return stable_dt_limit(v)[0] >= dt

    lo, hi = 1.0, 1e7
    if not ok(lo):
        return 0.0
    for _ in range(50):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def excitation_transfer(cfg: str, side: str, f_lo: float, f_hi: float, n: int = 41) -> dict:
    """|gear-1 vibration| / Theta of the linearised system (teeth, clutches engaged) under the
    model's excitation (prescribed driver with an input clutch, else a torque ripple J Theta w^2),
    over shaft frequencies f_lo..f_hi Hz."""
    v = model_defaults()
    v['clutch_config'] = cfg
    mm, kk, cc = linear_system(v)
    cin, cout = cfg in ('CI', 'CB'), cfg in ('CO', 'CB')
    kc, ccl = v['clutch_stiffness'], 2 * v['clutch_damping_ratio'] * math.sqrt(
        v['clutch_stiffness'] * v['driver_inertia'])
    out = []
    for f in np.geomspace(f_lo, f_hi, n):
        w = 2 * math.pi * f
        rhs = np.zeros(len(mm), dtype=complex)
        if side == 'driver':
            if cin:
                rhs[0] = kc + 1j * w * ccl
            else:
                rhs[0] = mm[0, 0] * w * w
        else:
            idx = 2 if cout else 1
            rhs[idx] = mm[idx, idx] * w * w
        q = np.linalg.solve(kk - w * w * mm + 1j * w * cc, rhs)
        out.append(abs(q[0]))
    return {'f_lo_hz': f_lo, 'f_hi_hz': f_hi, 'min': float(min(out)), 'max': float(max(out))}


# ------------------------------------------------------------------------------------ claims

def um(v: float) -> str:
    return f'{v * 1e6:.3f} µm'


def hz(f: float) -> str:
    return f'{f:.0f} Hz'


def frac(k: int, n: int) -> str:
    return f'{k}/{n} ({100.0 * k / n:.1f} %)' if n else 'n/a'


def band_s(b) -> str:
    return f'{b[0]:.0f}–{b[1]:.0f} Hz' if b else 'none'


def jump_s(j) -> str:
    return f'{j["from_hz"]:.0f}→{j["to_hz"]:.0f} Hz (×{j["ratio"]:.2f})' if j else 'none'


def rad(v: float) -> str:
    return f'{v:.3g} rad'


class Ctx:
    """The results a claim reads, with an optional substitution of cases (another reading)."""

    def __init__(self, study: 'Study', subs: dict | None = None, available=None):
        self.study = study
        self.subs = subs or {}
        self.available = available
        self.ratio = study.settings['ratio']

    def name(self, n: str) -> str:
        return self.subs.get(n, n)

    def has(self, n: str) -> bool:
        if self.available is not None and n not in self.available:
            return False
        c = self.study.results.get(self.name(n))
        return c is not None and c['status'] != 'refused' and bool(c['rows'])

    def m(self, n: str) -> dict:
        return self.study.results[self.name(n)]['metrics']

    def rows(self, n: str) -> list[dict]:
        return self.study.results[self.name(n)]['rows']

    def status(self, n: str) -> dict:
        return self.study.results.get(self.name(n), {'status': 'not run'})


@dataclass
class Claim:
    cid: str
    where: str
    text: str
    core: tuple
    fn: Callable[[Ctx], tuple]
    short: str = ''


def _band(ctx, n):
    return ctx.m(n)['primary_band_hz']


def _centre(b):
    return math.sqrt(b[0] * b[1]) if b else None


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
        nums[n] = {k: m[k] for k in ('gear1_first_rad', 'gear1_final_rad', 'gear1_growth_fraction')}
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
        ba, bb = _band(ctx, a), _band(ctx, b)
        if ba and bb:
            up = bb[0] > ba[0] and bb[1] > ba[1]
            parts.append(f'{exc}: CB {band_s(bb)} against NC {band_s(ba)} (centre ×'
                         f'{_centre(bb) / _centre(ba):.2f})')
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
                             f'excitation conditions' + (', so the clutch has no unsteadiness '
                                                          'to remove here.' if not nc_uns else '.')
                             if nc else '.')
    return (HOLDS if all(st) else PARTLY if any(st) else NOT), ev, {'steady': st}


def _width(b, ratio):
    return steps_between(b[0], b[1], ratio) if b else None


def c_cb_narrower(ctx):
    w0 = _width(_band(ctx, 'CB_none'), ctx.ratio)
    parts, ok = [f'none: {band_s(_band(ctx, "CB_none"))} ({w0} grid steps wide)'], []
    for exc in ('driver', 'load'):
        n = f'CB_{exc}'
        if ctx.has(n):
            w = _width(_band(ctx, n), ctx.ratio)
            parts.append(f'{exc}: {band_s(_band(ctx, n))} ({w} steps)')
            ok.append(w is not None and w0 is not None and w < w0)
    ev = '; '.join(parts) + '.'
    return (HOLDS if ok and all(ok) else PARTLY if any(ok) else NOT), ev, {'widths': parts}


def _lower_verdict(fracs):
    if all(f >= ENTIRE_RANGE for f in fracs):
        return HOLDS
    if all(f < 0.5 for f in fracs):
        return NOT
    return PARTLY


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
    return _lower_verdict([k / n]), s + '.', {'lower': k, 'points': n}


def c_cico_lower(ctx):
    parts, fr, nums = [], [], {}
    for c in ('CI', 'CO'):
        for exc in ('driver', 'load'):
            k, n, s = _cmp(ctx, f'{c}_{exc}', f'NC_{exc}')
            parts.append(s)
            fr.append(k / n)
            nums[f'{c}_{exc}'] = {'lower': k, 'points': n}
    return _lower_verdict(fr), '; '.join(parts) + '.', nums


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


def c_not_assessed(reason):
    def fn(ctx):
        return NA, reason, {}
    return fn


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
            f'{_fmt_num(j)}x {band_s(b)}' + (f' (+{others[j]} other interval(s))'
                                              if others.get(j) else '') for j, b in s))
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
          ', '.join(f'{_fmt_num(j)}x {rad(v)}' for j, v in sd) + '; load excitation: ' +
          ', '.join(f'{_fmt_num(j)}x {rad(v)}' for j, v in sl) + '.')
    return (HOLDS if d_ok and l_ok else PARTLY if d_ok or l_ok else NOT), ev, \
        {'driver': sd, 'load': sl}


def _family_change(ctx, names, nominal):
    """Largest median |ln ODTE ratio| against the nominal, and the largest peak change."""
    med, peak = 0.0, 0.0
    for n in names:
        if n == nominal or not ctx.has(n):
            continue
        med = max(med, median_log_change(ctx.rows(n), ctx.rows(nominal)))
        p0 = ctx.m(nominal)['peak_odte_m']
        peak = max(peak, abs(ctx.m(n)['peak_odte_m'] - p0) / p0)
    return med, peak


def _centre_spread(ctx, names):
    c = [_centre(ctx.m(n)['primary_band_hz']) for n in names if ctx.has(n)
         and ctx.m(n)['primary_band_hz']]
    return (max(c) / min(c) - 1) if len(c) >= 2 else 0.0


def c_nc_inertia_dominant(ctx):
    out, nums = [], {}
    for cfg in ('NC', 'CB'):
        names = _j(cfg, 'driver') + _j(cfg, 'load')
        med_d, _ = _family_change(ctx, _j(cfg, 'driver'), f'{cfg}_driver')
        med_l, _ = _family_change(ctx, _j(cfg, 'load'), f'{cfg}_load')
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
    a = nc['band_centre_spread'] >= 0.10 and nc['band_centre_spread'] > 3 * cb['band_centre_spread']
    b = nc['displacement_range'] >= 2
    ev = '; '.join(out) + ('. Verdict: NC band centre spread ≥ 10 % and > 3× CB\'s, and NC '
                           'displacement varying at least ×2.')
    return (HOLDS if a and b else PARTLY if a or b else NOT), ev, nums


def c_cb_inertia_steady(ctx):
    names = _j('CB', 'driver') + _j('CB', 'load')
    names = [n for n in names if ctx.has(n)]
    uns = [n for n in names if ctx.m(n)['band_unsteady']]
    spread = _centre_spread(ctx, names)
    bands = ', '.join(f'{n} {band_s(ctx.m(n)["primary_band_hz"])}' for n in names
                      if n.endswith(('J0.1', 'J10')) or n in ('CB_driver', 'CB_load'))
    nc_spread = _centre_spread(ctx, _j('NC', 'driver') + _j('NC', 'load'))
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
        parts.append(f'{exc}: ' + ', '.join(f'{_fmt_num(j)}x {rad(v)} at {hz(f)} '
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
            parts.append(f'{_fmt_num(j)}x {rad(va)} vs {rad(vb)}')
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
          ', '.join(f'{_fmt_num(b)} µm {um(v)}' for b, v in sp) +
          '; down-sweep geometric-mean ODTE: ' +
          ', '.join(f'{_fmt_num(b)} µm {um(v)}' for b, v in sm) +
          f'. ODTE at b = {_fmt_num(B_NOM_UM)} µm is below b = '
          f'{_fmt_num(HALF_BACKLASH_UM[0])} µm at '
          f'{frac(k, n)} of the points.' +
          (f' b = {", ".join(_fmt_num(b) for b in same)} µm give the nominal curve to within 1e-6 '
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
    ev = (f'b = {_fmt_num(HALF_BACKLASH_UM[0])} µm: back-side contact at {m["backside_points"]}/'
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
        med, peak = _family_change(ctx, names, backlash_case(cfg, B_NOM_UM))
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
    ev = (f'CB at b = {_fmt_num(HALF_BACKLASH_UM[0])} µm: back-side contact at '
          f'{frac(m["backside_points"], m["ok_points"])} of the points, up to '
          f'{100 * m["backside_max_fraction"]:.1f} % of a window, over '
          f'{", ".join(band_s(r) for r in runs) or "nowhere"} (NC: {nc["backside_points"]} points, '
          f'up to {100 * nc["backside_max_fraction"]:.1f} %).')
    return (HOLDS if m['backside_points'] == 0 else NOT), ev, \
        {'backside_points': m['backside_points'],
         'backside_max_fraction': m['backside_max_fraction']}


def _kc_line(ctx, n, mult):
    st = ctx.status(n)
    if st['status'] == 'refused':
        return f'{_fmt_num(mult)}x refused ({st["reason"]})', None
    if not ctx.has(n):
        return None, None
    m = ctx.m(n)
    iv = len(m['intervals'])
    return (f'{_fmt_num(mult)}x {"UNSTEADY" if m["unsteady"] else "steady"} '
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
    """True if the flags are False up to some point and True from there on (at least one True)."""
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
    limit = kc_dt_limit_multiple(ctx.study.values(ctx.name('CB_driver'))['dt'])
    flags = [u for _, u in series]
    k_star = None
    for i in range(len(flags) + 1):
        if not any(flags[:i]) and all(flags[i:]) and any(flags):
            k_star = series[i - 1][0] if i else None
            break
    gone = [(mult, loop_gone(ctx, kc_case('CB', mult), 'CB_driver')) for mult in KC_MULTIPLES
            if ctx.has(kc_case('CB', mult))]
    flat = [_fmt_num(mult) + 'x' for mult in KC_MULTIPLES if ctx.has(kc_case('CB', mult))
             and not ctx.m(kc_case('CB', mult))['intervals']]
    unst = _above_threshold(series)
    unst_any = any(u for m, u in series if m > 1.0)
    lost = any(g for m, g in gone if m > 1.0)
    ev = ('CB, driver excitation, clutch stiffness multiples of 15e3 N m/rad (whole sweep): ' +
          '; '.join(parts) + '. The nominal overlap band '
          f'({band_s(ctx.m("CB_driver")["primary_band_hz"])}) has no loop left at: '
          f'{", ".join(_fmt_num(m) + "x" for m, g in gone if g) or "none"}; no multi-valued '
          f'interval at all at: {", ".join(flat) or "none"}. Unsteady from some multiple on: '
          f'{"yes" if unst else "no"} (anywhere above 1x: {"yes" if unst_any else "no"}); the '
          f'typical loop lost somewhere above 1x: {"yes" if lost else "no"}. Holds when both '
          f'happen; partly when one does. At dt = {ctx.study.values(ctx.name("CB_driver"))["dt"]:g} s '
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
        return (f'{cfg}: 1x {"unsteady" if f[0] else "steady"}, {_fmt_num(KC_CI_CO)}x '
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
        parts.append(f'ζc = {_fmt_num(z)}: peak {um(m["peak_odte_m"])} ({100 * pk:+.1f} %), band '
                     f'{band_s(b)}, {"UNSTEADY" if m["unsteady"] else "steady"}')
    ev = ('CB, driver excitation — ' + '; '.join(parts) + f'. "Little effect" means peak within '
          f'{100 * BARELY_PEAK:.0f} %, band edges within {BARELY_EDGES} grid steps and the same '
          f'steadiness as at ζc = {ZETA_C_NOM:g}: true for {sum(ok)} of {len(ok)} values.')
    return (HOLDS if all(ok) else PARTLY if sum(ok) * 2 >= len(ok) else NOT), ev, {'ok': ok}


def c_clutch_nonlinear(ctx):
    parts, ok = [], []
    for n in ('CB_driver', 'CI_driver', 'CO_driver'):
        if not ctx.has(n):
            continue
        m = ctx.m(n)
        nj = sum(len(m['branches'][d]['jumps']) for d in ('up', 'down'))
        ok.append(m['primary_kind'] == 'softening' and nj > 0)
        parts.append(f'{n}: primary band {band_s(m["primary_band_hz"])}, '
                     f'{m["primary_kind"] or "no loop"}, {nj} jumps')
    return (HOLDS if all(ok) else PARTLY if any(ok) else NOT), '; '.join(parts) + '.', {'ok': ok}


def c_clutch_lower(ctx):
    parts, fr, nums = [], [], {}
    pairs = [('CB_none', 'NC_none')] + [(f'{c}_{e}', f'NC_{e}') for c in ('CB', 'CI', 'CO')
                                        for e in ('driver', 'load')]
    for a, b in pairs:
        if ctx.has(a) and ctx.has(b):
            k, n = count_lower(ctx.rows(a), ctx.rows(b))
            fr.append(k / n)
            nums[a] = [k, n]
            parts.append(f'{a} < {b} at {frac(k, n)}')
    return _lower_verdict(fr), '; '.join(parts) + '.', nums


def c_mitigate(ctx):
    fams = {
        'excitation': ({'NC': ['NC_none', 'NC_driver', 'NC_load'],
                        'CB': ['CB_none', 'CB_driver', 'CB_load']}, '_none'),
        'load inertia': ({'NC': _j('NC', 'driver'), 'CB': _j('CB', 'driver')}, '_driver'),
        'backlash': ({'NC': [backlash_case('NC', b) for b in HALF_BACKLASH_UM],
                      'CB': [backlash_case('CB', b) for b in HALF_BACKLASH_UM]}, '_driver'),
    }
    parts, better, ties, nums = [], [], [], {}
    for fam, (sets, nom) in fams.items():
        s = {}
        for cfg, names in sets.items():
            s[cfg] = _family_change(ctx, names, f'{cfg}{nom}')
        (nm, npk), (cm, cpk) = s['NC'], s['CB']
        tie = max(nm, npk, cm, cpk) < 0.01
        good = (not tie and cm <= nm + 1e-3 and cpk <= npk + 0.01
                and (nm - cm > 0.01 or npk - cpk > 0.01))
        better.append(good)
        ties.append(tie)
        nums[fam] = {'NC': s['NC'], 'CB': s['CB'], 'cb_better': good, 'tie': tie}
        parts.append(f'{fam}: NC median ×{math.exp(nm):.3f} (peak {100 * npk:.1f} %), CB '
                     f'×{math.exp(cm):.3f} (peak {100 * cpk:.1f} %)'
                     + (' — neither changes by 1 %' if tie else ' — CB less' if good else
                        ' — CB not less'))
    ev = ('Largest change of ODTE against the nominal case within each family (median over '
          'points of |ln ratio|, as a factor; largest peak-ODTE change in brackets) — ' +
          '; '.join(parts) + f'. CB changes clearly less (by more than 1 %) in {sum(better)} of '
          f'{len(better)} families; {sum(ties)} tie(s), where NC has no effect for the clutch '
          f'to mitigate (that part of the claim is not supported).')
    v = HOLDS if all(better) else NOT if not any(better) else PARTLY
    return v, ev, nums


def c_cb_best(ctx):
    parts, fr, nums = [], [], {}
    for e in ('driver', 'load'):
        for c in ('CI', 'CO'):
            k, n = count_lower(ctx.rows(f'CB_{e}'), ctx.rows(f'{c}_{e}'))
            fr.append(k / n)
            nums[f'{c}_{e}'] = [k, n]
            parts.append(f'CB_{e} < {c}_{e} at {frac(k, n)} '
                         f'(peaks {um(ctx.m(f"CB_{e}")["peak_odte_m"])}'
                         f' vs {um(ctx.m(f"{c}_{e}")["peak_odte_m"])})')
    return _lower_verdict(fr), '; '.join(parts) + '.', nums


def c_alias(cid):
    def fn(ctx):
        v, ev, nums = CLAIM_BY_ID[cid].fn(ctx)
        return v, f'Same evidence as {cid}: {ev}', nums
    return fn


_KC_ALL = tuple(kc_case('CB', m) for m in KC_MULTIPLES)
CLAIMS = [
    Claim('C1', 'Fig 3', 'NC without excitation: a distinct softening nonlinearity; the peak bends '
          'to the left.', ('NC_none',), c_softening, 'NC softening, peak bent left'),
    Claim('C2', 'Fig 3', 'NC without excitation shows jump phenomena.', ('NC_none',), c_jumps,
          'NC jump phenomena'),
    Claim('C3', 'Fig 3', 'NC without excitation shows multiple resonances.', ('NC_none',),
          c_multiple, 'NC multiple resonances'),
    Claim('C4', 'Fig 3', 'NC without excitation shows a kink (onset of contact loss).',
          ('NC_none',), c_kink, 'NC kink at contact loss'),
    Claim('C5', 'Fig 3 / sec 3', 'Primary resonance at fm ≈ fn ≈ 2700 Hz; the calculated '
          'natural frequency is around 2700 Hz.', ('NC_none',), c_primary,
          'primary resonance ≈ 2700 Hz'),
    Claim('C6', 'Fig 4', 'NC with driver excitation: magnitude and overlap frequency range almost '
          'the same as without excitation.', ('NC_none', 'NC_driver'), c_nc_exc_same,
          'NC driver ≈ NC none'),
    Claim('C7', 'Fig 4', 'NC with driver excitation: unsteady responses with repeated jumps over '
          'the overlap range, in both sweep directions, due to the excitation.',
          ('NC_none', 'NC_driver'), c_nc_unsteady('driver'), 'NC driver exc. unsteady'),
    Claim('C8', 'Fig 4', 'The same trends with excitation at the output shaft (NC, load '
          'excitation unsteady).', ('NC_none', 'NC_load'), c_nc_unsteady('load'),
          'NC load exc. unsteady'),
    Claim('C9', 'Fig 5', 'NC: the gear keeps a forward displacement that increases with time; the '
          'total displacement is very small.', ('NC_none', 'NC_driver'), c_nc_disp,
          'NC displacement forward, growing'),
    Claim('C10', 'Fig 6', 'CB: the overlap range shifts to a higher frequency (the clutches '
          'separate the driver and load inertia).', ('NC_driver', 'CB_driver'), c_cb_shift,
          'CB band shifted up'),
    Claim('C11', 'Fig 6', 'CB: the gear displacement keeps increasing with time and is greater '
          'than in NC.', ('NC_none', 'NC_driver', 'NC_load', 'CB_none', 'CB_driver', 'CB_load'),
          c_cb_disp, 'CB displacement growing, > NC'),
    Claim('C12', 'Fig 6', 'CB: steady DTE over the overlap range, without repeated jumps, in every '
          'excitation condition (the clutch mitigates the excitation).', ('CB_driver',),
          c_cb_steady, 'CB steady, no repeated jumps'),
    Claim('C13', 'Fig 6', 'CB: the overlap range is narrower with excitation than without.',
          ('CB_none', 'CB_driver'), c_cb_narrower, 'CB band narrower with excitation'),
    Claim('C14', 'Fig 7', 'With driver excitation the ODTE is lower with CB than with NC over the '
          'entire frequency range.', ('NC_driver', 'CB_driver'), c_cb_lower,
          'CB ODTE < NC everywhere'),
    Claim('C15', 'Fig 8', 'A clutch at only one shaft (CI or CO) reduces the ODTE.',
          ('NC_driver', 'NC_load', 'CI_driver', 'CI_load', 'CO_driver', 'CO_load'), c_cico_lower,
          'CI/CO reduce ODTE'),
    Claim('C16', 'Fig 8', 'CI and CO are unsteady over the overlap range when the excitation is '
          'on the other side of the installed clutch.',
          ('CI_driver', 'CI_load', 'CO_driver', 'CO_load'), c_cico_other_side,
          'CI/CO unsteady, other-side excitation'),
    Claim('C17', 'Fig 8', 'The clutch dynamics dominate the gear installed near the clutch.',
          ('CI_driver',), c_not_assessed(
              'The mesh ties the two gears to within DTE/r (µm against mrad of clutch wind-up), '
              'so neither ODTE nor the two mean gear angles in the CSV separate "the gear near the '
              'clutch" from the other; no measure was defined for it.'),
          'clutch dominates near gear'),
    Claim('C18', 'Fig 9', 'NC: as the load inertia increases, the overlap band shifts to lower '
          'frequencies.', ('NC_driver',) + tuple(_j('NC', 'driver')), c_nc_inertia_shift,
          'NC band falls with load inertia'),
    Claim('C19', 'Fig 9', 'NC: the gear displacement increases as the load inertia decreases '
          'under driver excitation, and the reverse under load excitation.',
          tuple(_j('NC', 'driver') + _j('NC', 'load')), c_nc_inertia_disp,
          'NC displacement vs inertia trends'),
    Claim('C20', 'Fig 9', 'NC: DTE and displacement depend dominantly on the load inertia.',
          tuple(_j('NC', 'driver') + _j('NC', 'load') + _j('CB', 'driver') + _j('CB', 'load')),
          c_nc_inertia_dominant, 'NC dominated by load inertia'),
    Claim('C21', 'Fig 10', 'CB: no unsteady behaviour over the overlap range, and the range does '
          'not shift much with the load inertia.', tuple(_j('CB', 'driver') + _j('CB', 'load')),
          c_cb_inertia_steady, 'CB steady, band fixed vs inertia'),
    Claim('C22', 'Fig 10', 'CB: at a load inertia ratio of ten the ODTE increases dominantly at '
          'the 2nd superharmonic frequency.', ('CB_driver', inertia_case('CB', 'driver', 10.0)),
          c_cb_j10_superharmonic, 'CB 10x inertia: superharmonic rise'),
    Claim('C23', 'Fig 10', 'CB: the gear displacement increases considerably in specific '
          'frequency ranges, especially at a high load ratio.',
          tuple(_j('CB', 'driver') + _j('CB', 'load')) + ('NC_driver',), c_cb_inertia_disp,
          'CB displacement rises at high inertia'),
    Claim('C24', 'Fig 10', 'CB, contrary to NC: the displacement increases more under driver than '
          'under load excitation.', tuple(_j('CB', 'driver') + _j('CB', 'load')),
          c_cb_disp_driver_vs_load, 'CB displacement: driver > load'),
    Claim('C25', 'Fig 11', 'NC: the ODTE decreases with the backlash.',
          tuple(backlash_case('NC', b) for b in HALF_BACKLASH_UM), c_nc_backlash,
          'NC ODTE falls with backlash'),
    Claim('C26', 'Fig 11', 'NC at b = 5 µm: a hardening nonlinearity from double-side contact.',
          (backlash_case('NC', 5.0), 'NC_driver'), c_nc_b5, 'NC b=5 µm hardening, double contact'),
    Claim('C27', 'Fig 11', 'CB: the DTE is barely affected by the backlash.',
          tuple(backlash_case(c, b) for c in ('NC', 'CB') for b in HALF_BACKLASH_UM), c_cb_backlash,
          'CB barely affected by backlash'),
    Claim('C28', 'Fig 11', 'CB: no double-side contact even at a very small backlash.',
          (backlash_case('CB', 5.0), backlash_case('NC', 5.0)), c_cb_no_backside,
          'CB no double-side contact at b=5 µm'),
    Claim('C29', 'Fig 12', 'CB: above a specific clutch stiffness the response loses its typical '
          'nonlinear behaviour and becomes very unsteady (impulsive clutch torque); keep the '
          'stiffness below it.', ('CB_driver', kc_case('CB', 1000.0)), c_kc,
          'CB unsteady above a clutch stiffness'),
    Claim('C30', 'Fig 12', 'The clutch-stiffness trends are similar under CI and CO.',
          ('CI_driver', 'CO_driver', 'CB_driver', kc_case('CI', KC_CI_CO),
           kc_case('CO', KC_CI_CO), kc_case('CB', KC_CI_CO)), c_kc_cico,
          'Kc trends same in CI, CO'),
    Claim('C31', 'Fig 13', 'CB: no dominant difference among clutch damping ratios; the DTE '
          'depends little on the clutch damping.',
          ('CB_driver',) + tuple(zc_case(z) for z in ZETA_C),
          c_zc, 'clutch damping: little effect'),
    Claim('C32', 'Sec 4', 'With a one-way clutch the gear system shows the typical nonlinear '
          'behaviour (softening, jumps) of the system without.', ('CB_driver', 'CI_driver',
                                                                  'CO_driver'),
          c_clutch_nonlinear, 'clutch systems soften and jump too'),
    Claim('C33', 'Sec 4 / abstract', 'With a one-way clutch the ODTE is reduced over the entire '
          'frequency range.', ('NC_driver', 'CB_driver'), c_clutch_lower,
          'clutch ODTE < NC everywhere'),
    Claim('C34', 'Sec 4', 'The one-way clutch mitigates the effects of external excitation and of '
          'parameter variations better than the conventional system.',
          ('NC_none', 'NC_driver', 'NC_load', 'CB_none', 'CB_driver', 'CB_load')
          + tuple(_j('NC', 'driver') + _j('CB', 'driver'))
          + tuple(backlash_case(c, b) for c in ('NC', 'CB') for b in HALF_BACKLASH_UM),
          c_mitigate, 'clutch less sensitive to exc./params'),
    Claim('C35', 'Sec 4', 'Clutches on both shafts (CB) are more effective than one at the input '
          'or output only.', ('CB_driver', 'CB_load', 'CI_driver', 'CI_load', 'CO_driver',
                              'CO_load'), c_cb_best, 'CB better than CI/CO'),
    Claim('C36', 'Sec 4', 'The clutch stiffness has a great effect and must be kept below a '
          'specific value for a steady response.', ('CB_driver', kc_case('CB', 1000.0)),
          c_alias('C29'), 'keep Kc below a value'),
    Claim('C37', 'Sec 4', 'The clutch damping has little effect.',
          ('CB_driver',) + tuple(zc_case(z) for z in ZETA_C), c_alias('C31'),
          'clutch damping: little effect'),
]
CLAIM_BY_ID = {c.cid: c for c in CLAIMS}


# ------------------------------------------------------------------------------------- study

class Study:
    """The cases' rows (read back from their CSVs) and metrics."""

    def __init__(self, cases: list[Case], settings: dict, out: Path):
        self.cases = {c.name: c for c in cases}
        self.settings = settings
        self.out = out
        self.results: dict[str, dict] = {}

    def values(self, name: str) -> dict:
        v = model_defaults()
        v.update(self.cases[name].values)
        return v

    def load(self, status: dict) -> None:
        for name, case in self.cases.items():
            st = status.get(name, {'status': 'not run'})
            entry = {'status': st['status'], 'reason': st.get('reason', ''), 'rows': [],
                     'metrics': None, 'csv': st.get('csv')}
            if st['status'] in ('ok', 'fault'):
                rows = read_csv(self.out / st['csv'])
                entry['rows'] = rows
                entry['metrics'] = analyse_case(rows, self.values(name), self.settings)
            self.results[name] = entry

    def evaluate(self) -> list[dict]:
        out = []
        for cl in CLAIMS:
            ctx = Ctx(self)
            rec = {'id': cl.cid, 'where': cl.where, 'claim': cl.text, 'short': cl.short,
                   'core': list(cl.core), 'alternatives': []}
            if not all(ctx.has(n) for n in cl.core):
                missing = [n for n in cl.core if not ctx.has(n)]
                rec.update(verdict='not run', evidence=f'needs {", ".join(missing)}', numbers={})
                out.append(rec)
                continue
            v, ev, nums = cl.fn(ctx)
            rec.update(verdict=v, evidence=ev, numbers=nums)
            if v != NA:
                for rd in READINGS:
                    avail = set(rd.subs) | {n for n in self.cases
                                            if rd.unaffected(self.cases[n].values)}
                    if not any(n in rd.subs for n in cl.core) or not set(cl.core) <= avail:
                        continue
                    actx = Ctx(self, rd.subs, avail)
                    if not all(actx.has(n) for n in cl.core):
                        continue
                    av, aev, anums = cl.fn(actx)
                    rec['alternatives'].append({'reading': rd.key, 'title': rd.title,
                                                'verdict': av, 'evidence': aev, 'numbers': anums})
            out.append(rec)
        return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ('inf' if x > 0 else '-inf')
    return x


# ------------------------------------------------------------------------------------- plots

UP_STYLE = dict(ls='-', lw=1.1)
DOWN_STYLE = dict(ls='--', lw=1.1)


def _plot_branches(ax, rows, label, color, key='odte_m', scale=1e6, jumps=True, alpha=1.0):
    for d, style in (('up', UP_STYLE), ('down', DOWN_STYLE)):
        f, v = branch(rows, d, key)
        if not len(f):
            continue
        ax.plot(f, v * scale, color=color, alpha=alpha,
                label=label if d == 'up' else None, **style)
        if jumps and key == 'odte_m':
            for j in find_jumps(f, v):
                ax.plot(j['to_hz'], j['odte_after_m'] * scale, marker='^' if j['kind'] == 'up'
                        else 'v', color=color, ms=5, ls='none', alpha=alpha)


def _freq_axis(ax):
    from matplotlib.ticker import FuncFormatter
    ax.set_xscale('log')
    ax.set_xlabel('mesh frequency fm [Hz]')
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f'{x:.0f}'))
    ax.xaxis.set_minor_formatter(FuncFormatter(
        lambda x, _: f'{x:.0f}' if round(x) in (1500, 2000, 3000, 4000) else ''))


def _odte_axes(ax, title):
    _freq_axis(ax)
    ax.set_yscale('log')
    ax.set_ylabel('ODTE [µm]')
    ax.set_title(title, fontsize=9)
    ax.grid(True, which='both', alpha=0.25)


def _legend(ax, extra_note=True):
    from matplotlib.lines import Line2D
    h, lab = ax.get_legend_handles_labels()
    if extra_note:
        h += [Line2D([], [], color='k', **UP_STYLE), Line2D([], [], color='k', **DOWN_STYLE),
              Line2D([], [], color='k', marker='^', ls='none', ms=5),
              Line2D([], [], color='k', marker='v', ls='none', ms=5)]
        lab += ['up sweep', 'down sweep', 'jump up', 'jump down']
    ax.legend(h, lab, fontsize=6.5, ncol=2, loc='best')


def _disp_axes(ax, title, gear='gear1'):
    ax.set_yscale('symlog', linthresh=1e-6)
    ax.set_xlabel('sweep time [s] (up sweep, then down)')
    ax.set_ylabel(f'θ{gear[-1]} − θ{gear[-1]},static [rad]')
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.25)


def _plot_disp(ax, study, name, color, label, gear='gear1'):
    rows = [r for r in study.results[name]['rows'] if r.get('status', 'ok') == 'ok']
    if not rows:
        return
    s = study.settings
    t = (np.array([r['point'] for r in rows]) + 1) * (s['settle_steps'] + s['average_steps']) * \
        study.values(name)['dt']
    rel = np.array([r[f'{gear}_displacement_rad'] for r in rows]) - \
        study.results[name]['metrics'][f'{gear}_static_rad']
    ax.plot(t, rel, color=color, lw=1.1, label=label)


def _colors(n):
    import matplotlib
    cmap = matplotlib.colormaps['tab10']
    return [cmap(i % 10) for i in range(n)]


def _have(study, name):
    r = study.results.get(name)
    return r is not None and bool(r['rows'])


def _odte_panel(ax, study, names, labels, title, ref=None):
    if ref and _have(study, ref[0]):
        _plot_branches(ax, study.results[ref[0]]['rows'], ref[1], '0.6', jumps=False, alpha=0.8)
    for name, lab, c in zip(names, labels, _colors(len(names))):
        if _have(study, name):
            _plot_branches(ax, study.results[name]['rows'], lab, c)
        elif name in study.results and study.results[name]['status'] == 'refused':
            ax.plot([], [], color=c, ls=':', label=f'{lab}: refused (dt)')
    _odte_axes(ax, title)
    _legend(ax)


def _dte_panel(ax, study, name, title):
    rows = study.results[name]['rows']
    for d, style in (('up', UP_STYLE), ('down', DOWN_STYLE)):
        for key, c in (('dte_max_m', 'C3'), ('dte_mean_m', 'k'), ('dte_min_m', 'C0')):
            f, v = branch(rows, d, key)
            ax.plot(f, v * 1e6, color=c, label=key.split('_')[1] if d == 'up' else None, **style)
    b = study.values(name)['backlash'] / 2
    ax.axhline(b * 1e6, color='0.5', lw=0.8, ls=':')
    ax.axhline(-b * 1e6, color='0.5', lw=0.8, ls=':')
    _freq_axis(ax)
    ax.set_ylabel('DTE [µm] (max, mean, min; dotted ±b)')
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.25)
    ax.legend(fontsize=7)


def make_figures(study: Study, figs: list[str]) -> dict[str, str]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out = {}
    sfx = (f'{study.settings["f_start"]:.0f}–{study.settings["f_stop"]:.0f} Hz, ratio '
           f'{study.settings["ratio"]:g}, {study.settings["settle_steps"]}+'
           f'{study.settings["average_steps"]} steps')

    def save(fig, key, title):
        fig.suptitle(f'{key.replace("fig", "Fig. ").replace("Fig. 0", "Fig. ")}: {title}  [{sfx}]',
                     fontsize=10)
        fig.tight_layout(rect=(0, 0, 1, 1 - 0.4 / fig.get_figheight()))
        path = study.out / f'{key}.png'
        fig.savefig(path, dpi=110)
        plt.close(fig)
        out[key] = path.name

    for key in figs:
        title, names = FIGURES[key]
        if not any(_have(study, n) for n in names):
            continue
        if key in ('fig03', 'fig04'):
            n = 'NC_none' if key == 'fig03' else 'NC_driver'
            fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
            _odte_panel(ax[0], study, [n], [n], '(a) ODTE',
                        ref=('NC_none', 'NC_none') if key == 'fig04' else None)
            _dte_panel(ax[1], study, n, f'(b) DTE, {n}')
            save(fig, key, title)
        elif key in ('fig05', 'fig06'):
            cfg = 'NC' if key == 'fig05' else 'CB'
            fig, ax = plt.subplots(1, 3 if key == 'fig06' else 2, figsize=(15 if key == 'fig06'
                                                                         else 11, 4.2))
            names = [f'{cfg}_{e}' for e in ('none', 'driver', 'load')]
            i = 0
            if key == 'fig06':
                _odte_panel(ax[0], study, names, names, '(a) ODTE, CB')
                i = 1
            for g, a in (('gear1', ax[i]), ('gear2', ax[i + 1])):
                for n, c in zip(names, _colors(3)):
                    if _have(study, n):
                        _plot_disp(a, study, n, c, n, g)
                    if key == 'fig06' and _have(study, f'NC_{n[3:]}'):
                        _plot_disp(a, study, f'NC_{n[3:]}', c, f'NC_{n[3:]}', g)
                        a.lines[-1].set_ls(':')
                _disp_axes(a, f'({"abc"[i + (g == "gear2")]}) {g} displacement', g)
                a.legend(fontsize=7)
            save(fig, key, title)
        elif key == 'fig07':
            fig, ax = plt.subplots(figsize=(7, 4.5))
            _odte_panel(ax, study, ['NC_driver', 'CB_driver'], ['NC', 'CB'], 'driver excitation')
            save(fig, key, title)
        elif key == 'fig08':
            fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
            for a, c, t in ((ax[0], 'CI', '(a) clutch at the driving shaft (CI)'),
                            (ax[1], 'CO', '(b) clutch at the driven shaft (CO)')):
                _odte_panel(a, study, [f'{c}_driver', f'{c}_load'],
                            [f'{c} driver exc.', f'{c} load exc.'], t,
                            ref=('NC_driver', 'NC driver exc.'))
            save(fig, key, title)
        elif key in ('fig09', 'fig10'):
            cfg = 'NC' if key == 'fig09' else 'CB'
            fig, ax = plt.subplots(2, 2, figsize=(12, 8))
            labs = [f'Io = {_fmt_num(m)}x' for m in LOAD_INERTIA_FACTORS]
            for col, exc in enumerate(('driver', 'load')):
                names = _j(cfg, exc)
                _odte_panel(ax[0, col], study, names, labs, f'({"ab"[col]}) ODTE, {cfg}, {exc} '
                            'excitation')
                for n, lab, c in zip(names, labs, _colors(len(names))):
                    if _have(study, n):
                        _plot_disp(ax[1, col], study, n, c, lab)
                _disp_axes(ax[1, col], f'({"cd"[col]}) gear 1 displacement, {exc} excitation')
                ax[1, col].legend(fontsize=7)
            save(fig, key, title)
        elif key == 'fig11':
            fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
            for a, cfg in zip(ax, ('NC', 'CB')):
                names = [backlash_case(cfg, b) for b in HALF_BACKLASH_UM]
                labs = []
                for b, n in zip(HALF_BACKLASH_UM, names):
                    bs = study.results.get(n, {}).get('metrics') or {}
                    labs.append(f'b = {_fmt_num(b)} µm '
                                f'(back-side pts {bs.get("backside_points", "-")})')
                _odte_panel(a, study, names, labs, f'({"ab"[cfg == "CB"]}) {cfg}, driver '
                            'excitation; b = half backlash')
            save(fig, key, title)
        elif key == 'fig12':
            fig, ax = plt.subplots(1, 3, figsize=(17, 4.8))
            names = [kc_case('CB', m) for m in KC_MULTIPLES]
            labs = [f'Kc = {_fmt_num(m)}x' for m in KC_MULTIPLES]
            _odte_panel(ax[0], study, names, labs, '(a) CB ODTE, clutch stiffness x 15e3 N m/rad')
            for n, lab, c in zip(names, labs, _colors(len(names))):
                if _have(study, n):
                    for d, style in (('up', UP_STYLE), ('down', DOWN_STYLE)):
                        f, v = branch(study.results[n]['rows'], d, 'clutch_in_disengaged_fraction')
                        ax[1].plot(f, v, color=c, label=lab if d == 'up' else None, **style)
            _freq_axis(ax[1])
            ax[1].set_ylabel('input clutch disengaged fraction [-]')
            ax[1].set_title('(b) CB input clutch: fraction of each window disengaged', fontsize=9)
            ax[1].grid(True, alpha=0.25)
            ax[1].legend(fontsize=7)
            _odte_panel(ax[2], study, ['CI_driver', kc_case('CI', KC_CI_CO), 'CO_driver',
                                       kc_case('CO', KC_CI_CO)],
                        ['CI 1x', f'CI {_fmt_num(KC_CI_CO)}x', 'CO 1x',
                         f'CO {_fmt_num(KC_CI_CO)}x'],
                        '(c) CI and CO, driver excitation')
            save(fig, key, title)
        elif key == 'fig13':
            fig, ax = plt.subplots(figsize=(7.5, 4.8))
            _odte_panel(ax, study, [zc_case(z) for z in ZETA_C],
                        [f'ζc = {_fmt_num(z)}' for z in ZETA_C], 'CB, driver excitation')
            save(fig, key, title)
        elif key == 'alt':
            ncol = max(len(rd.subs) for rd in READINGS)
            fig, ax = plt.subplots(len(READINGS), ncol, figsize=(5.4 * ncol, 3.6 * len(READINGS)),
                                   squeeze=False)
            for i, rd in enumerate(READINGS):
                for j in range(ncol):
                    a = ax[i, j]
                    if j >= len(rd.subs):
                        a.axis('off')
                        continue
                    base, alt = list(rd.subs.items())[j]
                    _odte_panel(a, study, [base, alt], [f'{base} (default)', rd.title],
                                f'{base}: {rd.title}')
            save(fig, key, title)
    return out


# ----------------------------------------------------------------------------------- report

def _md_escape(s: str) -> str:
    return s.replace('|', '\\|')


def render_markdown(study: Study, claims: list[dict], info: dict) -> str:
    s = study.settings
    paper = all(s[k] == v for k, v in PAPER.items())
    L = []
    L.append('# The paper\'s claims, tested on the rig')
    L.append('')
    L.append('<!-- GENERATED by `paper_study` from the CSVs it wrote; do not edit by hand. -->')
    L.append('')
    L.append('Generated by `' + ' '.join(info['command']) + '` '
             f'(`paper_study` in `gear_rig_sim/paper_study.py`) on {info["date"]}. The study '
             'reproduces the parametric study of sections 3 and 4 of the one-way-clutch spur gear '
             'paper with the model of [model.md](model.md) and gives, for every written claim of '
             'those sections, a verdict with the numbers that decide it.')
    L.append('')
    L.append(f'* **Sweep settings**: {s["f_start"]:g}–{s["f_stop"]:g} Hz mesh frequency, ratio '
             f'{s["ratio"]:g}, up then down, {s["settle_steps"]} steps discarded and '
             f'{s["average_steps"]} averaged per point, dt = {model_defaults()["dt"]:g} s — '
             + ('**the paper\'s settings**.' if paper else '**REDUCED settings, not the paper\'s: '
                'the numbers below are not the study\'s result**.'))
    t = info.get('timing', {})
    st = info['status_counts']
    L.append(f'* **Cases**: {st.get("ok", 0)} run, {st.get("fault", 0)} stopped by a numerical '
             f'fault, {st.get("refused", 0)} refused by the parameter check; '
             f'{sum(v for k, v in st.items() if k not in ("ok", "fault", "refused"))} not run.')
    if t:
        L.append(f'* **Wall time**: {t["sweeps_wall_s"]:.1f} s for the sweeps '
                 f'({t["cases_run"]} cases on {t["jobs"]} processes, {t["cpu_count"]} cores; load '
                 f'average {t["loadavg_before"]:.2f} before the run), {t["total_wall_s"]:.1f} s in '
                 'all up to writing this page.')
    L.append('* Files: one CSV per case, one PNG per figure and `results.json` in '
             f'`{info["out"]}`.')
    L.append('')
    counts = {}
    for c in claims:
        counts[c['verdict']] = counts.get(c['verdict'], 0) + 1
    L.append('## Verdicts')
    L.append('')
    L.append('Of ' + str(len(claims)) + ' claims: ' + ', '.join(
        f'**{counts.get(k, 0)} {k}**' for k in (HOLDS, PARTLY, NOT, NA)
        if counts.get(k)) + (f', {counts["not run"]} not run' if counts.get('not run') else '')
        + '.')
    L.append('')
    L.append('| # | where | claim | verdict | other readings |')
    L.append('|---|---|---|---|---|')
    for c in claims:
        alts = ', '.join(f'{a["reading"]}: {a["verdict"]}' for a in c['alternatives']
                         if a['verdict'] != c['verdict'])
        same = [a['reading'] for a in c['alternatives'] if a['verdict'] == c['verdict']]
        if same:
            alts = (alts + '; ' if alts else '') + 'same under ' + ', '.join(same)
        L.append(f'| {c["id"]} | {c["where"]} | {_md_escape(c["short"])} | **{c["verdict"]}** | '
                 f'{alts or "–"} |')
    L.append('')
    L.append('## How it is measured')
    L.append('')
    L.append(f'* **ODTE** is eq. (8), the RMS of the per-step DTE difference over the averaging '
             f'window (`odte_m` in the CSV). It scales with dt and with frequency.')
    L.append(f'* **Jump**: neighbouring points of one sweep direction whose ODTE differs by more '
             f'than ×{JUMP_RATIO:g} (`analysis.find_jumps`).')
    L.append(f'* **Multi-valued intervals**: contiguous runs of grid frequencies where the up and '
             f'down ODTE differ by more than {100 * BAND_TOLERANCE:.0f} % of the smaller, runs one '
             'agreeing point apart merged. The **overlap band** of a case is the interval of '
             'its primary resonance: of the intervals that end below 1.05 fn, the highest '
             '(a softening loop lies below fn), else the interval nearest fn; fn is the '
             'frequency of the linearised mode (teeth and clutches engaged) with the largest '
             'share of its strain energy in the mesh. All intervals are in `results.json`. An '
             'interval is *softening* when the down sweep is the higher one in it (mean '
             'ln(up/down) < 0), *hardening* otherwise.')
    L.append(f'* **Unsteady / repeated jumps**: a steady hysteresis loop jumps only at its edges, '
             f'once per sweep direction, with one end of the jump outside the interval (jumps of '
             f'one kind on consecutive grid steps count as one). An *interior jump* has both ends '
             f'inside. A sweep direction is *unsteady over the band* when, inside the overlap '
             f'band, it has interior jumps of both kinds (up and back down, or down and back up: '
             f'a repeated jump), or at least two *reversals*: points whose ODTE is '
             f'×{REVERSAL_RATIO:g} above, or ÷{REVERSAL_RATIO:g} below, both neighbours. A single '
             f'interior jump is a nested loop and not counted. *Unsteady over the whole sweep* '
             f'(used for the clutch stiffness and damping) applies the jump test in every '
             f'multi-valued interval and counts reversals over the whole sweep. A case is '
             f'unsteady when either direction is. The point-to-point roughness (RMS of the second '
             f'difference of ln ODTE) is quoted beside it.')
    L.append(f'* **"Over the entire range" / "lower"**: the fraction of grid points, both sweep '
             f'directions, where one case\'s ODTE is below the other\'s at the same frequency and '
             f'direction; holds at ≥ {100 * ENTIRE_RANGE:.0f} %, does not hold below 50 % in '
             f'every comparison, partly otherwise.')
    L.append(f'* **"Almost the same"**: peak ODTE within {100 * SAME_PEAK:.0f} % and overlap-band '
             f'edges within {SAME_EDGES} grid steps. **"Barely / little / not much"**: peak within '
             f'{100 * BARELY_PEAK:.0f} % and edges within {BARELY_EDGES} grid steps (band centres '
             f'within 5 % for the load inertia).')
    L.append('* **Gear displacement**: the window mean of θ1 (`gear1_displacement_rad`) minus its '
             'static-equilibrium value (0 without an input clutch, −Ti/Kc = −0.01 rad with '
             'one). *Increasing with time*: |θ1 − θ1,static| rises between at least 60 % of '
             'consecutive points and ends at least twice where it started. Forward = positive, '
             'the nominal rotation.')
    L.append('* **Back-side (double-side) contact**: `backside_contact_fraction` > 0 (DTE < −b). '
             '**Clutch disengagement**: `clutch_*_disengaged_fraction` > 0; counts are points, '
             'events are engaged-to-disengaged transitions summed over the windows.')
    L.append(f'* **Backlash**: the paper\'s Fig. 11 labels b, the half backlash. The rig\'s '
             f'`backlash` parameter is the total 2b, so b = '
             f'{", ".join(_fmt_num(b) for b in HALF_BACKLASH_UM)} µm '
             f'are `backlash` = {", ".join(f"{2 * b:g}e-6" for b in HALF_BACKLASH_UM)} m '
             f'(b = {_fmt_num(B_NOM_UM)} µm is Table 1).')
    L.append('')
    L.append('Cases (values chosen here; the paper does not list its own): load inertia '
             + ', '.join(f'{_fmt_num(m)}x' for m in LOAD_INERTIA_FACTORS) + ' of 7.875e-3 kg m² '
             '(Figs 9, 10: driver and load excitation, NC and CB); clutch stiffness '
             + ', '.join(f'{_fmt_num(m)}x' for m in KC_MULTIPLES) + ' of 15e3 N m/rad (Fig 12, CB; '
             f'CI and CO at 1x and {_fmt_num(KC_CI_CO)}x); clutch damping ratio '
             + ', '.join(_fmt_num(z) for z in ZETA_C) + ' (Fig 13). Figs 7–13 use driver '
             'excitation unless stated. Excitation amplitude 3 µm at the base circle '
             '(Θ = 4.26e-5 rad) at the shaft frequency fm/50.')
    L.append('')
    L.append('## The claims')
    L.append('')
    for c in claims:
        L.append(f'### {c["id"]} ({c["where"]}): {c["verdict"]}')
        L.append('')
        L.append(f'*Paper:* {c["claim"]}')
        L.append('')
        L.append(f'*Rig:* {c["evidence"]}')
        L.append('')
        for a in c['alternatives']:
            L.append(f'* *Other reading — {a["title"]}* (`{a["reading"]}`): **{a["verdict"]}**. '
                     f'{a["evidence"]}')
        if c['alternatives']:
            L.append('')
    L.append('## Other readings of the modelling choices')
    L.append('')
    for rd in READINGS:
        changed = [f'{c["id"]} {c["verdict"]} → {a["verdict"]}' for c in claims
                   for a in c['alternatives'] if a['reading'] == rd.key
                   and a['verdict'] != c['verdict']]
        tested = sum(1 for c in claims for a in c['alternatives'] if a['reading'] == rd.key)
        L.append(f'* **{rd.title}** — {rd.what}. Cases: '
                 + ', '.join(f'`{v}`' for v in rd.subs.values()) + f'. Re-evaluated {tested} '
                 f'claims; verdicts that change: {", ".join(changed) or "none"}.')
    tr = info.get('transfer', {})
    if tr:
        L.append('* **The excitation reading with clutches, not run.** Under the rig\'s excitation '
                 'the linearised gear-1 vibration per unit Θ, over the shaft frequencies '
                 f'{tr["NC_driver"]["f_lo_hz"]:g}–{tr["NC_driver"]["f_hi_hz"]:g} Hz of the '
                 'sweep, is '
                 + '; '.join(f'{k.replace("_", " ")} {v["min"]:.3f}–{v["max"]:.3f}'
                             for k, v in tr.items()) + '. In NC it is constant (the inertia '
                 'ratio), so one amplitude expresses "3 µm of resulting vibration" and the '
                 '`amp6um` reading runs it. With a clutch it varies with frequency (the clutch '
                 'modes sit at 119–287 Hz, near the excitation frequencies), so no single '
                 '`excitation_amplitude` expresses it and the clutch cases are not re-run; the '
                 '2x NC change above bounds how much such a rescaling can matter.')
    L.append('')
    L.append('## Cases')
    L.append('')
    L.append('| case | overrides | status | overlap band | jumps up/down | peak ODTE up / down | '
             'back-side pts | clutch disengaged pts (in/out) | max \\|θ1 − θ1,static\\| |')
    L.append('|---|---|---|---|---|---|---|---|---|')
    for name, r in study.results.items():
        ov = ', '.join(f'{k}={v:g}' if isinstance(v, float) else f'{k}={v}'
                       for k, v in study.cases[name].values.items())
        m = r['metrics']
        if not m:
            L.append(f'| `{name}` | {ov} | {r["status"]}: {_md_escape(r["reason"])} | | | | | | |')
            continue
        b = m['branches']
        stat = r['status'] + (f' ({len(m["faults"])} fault)' if m['faults'] else '')
        L.append(f'| `{name}` | {ov} | {stat} | {band_s(m["primary_band_hz"])} | '
                 f'{len(b["up"]["jumps"])}/{len(b["down"]["jumps"])} | '
                 f'{um(b["up"].get("peak_odte_m", float("nan")))} at '
                 f'{hz(b["up"].get("peak_hz", float("nan")))}'
                 f' / {um(b["down"].get("peak_odte_m", float("nan")))} at '
                 f'{hz(b["down"].get("peak_hz", float("nan")))} | {m["backside_points"]} | '
                 f'{m["clutch_in_disengaged_points"]}/{m["clutch_out_disengaged_points"]} | '
                 f'{rad(m["gear1_maxabs_rad"])} |')
    L.append('')
    L.append('## What the model does that the paper does not describe')
    L.append('')
    for line in observations(study):
        L.append(f'* {line}')
    L.append('')
    return '\n'.join(L)


def observations(study: Study) -> list[str]:
    """Facts across the cases that bear on how to read the verdicts (computed, not typed)."""
    out = []
    R = {n: r for n, r in study.results.items() if r['metrics']}

    def has(*ns):
        return all(n in R for n in ns)
    # excitation effect on ODTE
    worst = 0.0
    pairs = []
    for cfg in ('NC', 'CB'):
        for exc in ('driver', 'load'):
            a, b = f'{cfg}_{exc}', f'{cfg}_none'
            if has(a, b):
                for d in ('up', 'down'):
                    _, x, y = paired(R[a]['rows'], R[b]['rows'], d)
                    if len(x):
                        worst = max(worst, float(np.max(np.abs(x / y - 1))))
                pairs.append(a)
    if pairs:
        out.append(f'The 3 µm excitation hardly reaches the DTE: across {", ".join(pairs)} the '
                   f'ODTE differs from the unexcited case of the same configuration by at most '
                   f'{100 * worst:.3g} % at any point. The excitation runs at the shaft frequency '
                   f'fm/50 ({study.settings["f_start"] / 50:g}–'
                   f'{study.settings["f_stop"] / 50:g} Hz),'
                   f' far below the mesh mode, and its torque is below 0.3 N m against Ti = 150 '
                   f'N m; the clutch wind-up Ti/Kc = 0.01 rad is 235 times Θ.')
    kc_ok = [n for n in R if R[n]['metrics']['clutch_in_disengaged_points'] +
             R[n]['metrics']['clutch_out_disengaged_points'] > 0]
    clutched = [n for n in R if study.values(n)['clutch_config'] != 'NC']
    if clutched:
        never = [n for n in clutched if n not in kc_ok]
        out.append(f'Of {len(clutched)} cases with clutches, {len(never)} never disengage a clutch '
                   f'at any point; those that do are '
                   + (', '.join(f'{n} ({R[n]["metrics"]["clutch_in_disengaged_points"]}/'
                                f'{R[n]["metrics"]["clutch_out_disengaged_points"]} points)'
                                for n in kc_ok) or 'none')
                   + '. Without disengagement a one-way clutch is a linear spring: CB and CI/CO '
                   'then differ from NC only by decoupling the driver and load inertias.')
    drift = [(n, R[n]['metrics']['gear1_final_rad']) for n in ('NC_driver', 'NC_load', 'CO_driver',
                                                                'CO_load') if n in R]
    if drift:
        out.append('The gear "displacement" with excitation in NC (and CO, whose gears and driver '
                   'form a free chain) is a rigid-body drift, not a vibration: the excitation '
                   'ripple starts from rest, so the chain picks up a mean speed '
                   '−Θpω·J/(J1+J2) '
                   'that changes at every speed step. Final θ1 − θ1,static: ' +
                   ', '.join(f'{n} {rad(v)}' for n, v in drift) + '. Its sign follows from the '
                   'sin phase of the ripple and its size from the sweep length, not from the gear '
                   'dynamics. Neither the initial state nor a speed step puts the chain on the '
                   'excitation\'s periodic velocity; doing so would remove the drift.')
    same_b = [f'{cfg}_driver at b = {_fmt_num(b)} µm' for cfg in ('NC', 'CB')
              for b in HALF_BACKLASH_UM if b != B_NOM_UM and backlash_case(cfg, b) in R
              and f'{cfg}_driver' in R
              and R[backlash_case(cfg, b)]['metrics']['backside_points'] == 0
              and max_log_change(R[backlash_case(cfg, b)]['rows'],
                                 R[f'{cfg}_driver']['rows']) < 1e-6]
    if same_b:
        out.append('Without back-side contact the gap size does not change the dynamics (the '
                   'backlash only offsets the DTE): ' + ', '.join(same_b) + ' reproduce the '
                   'nominal b = 200 µm curve to within 1e-6 in ln ODTE at every point.')
    if has('CB_driver') and any(zc_case(z) in R for z in ZETA_C if z != ZETA_C_NOM):
        v = study.values('CB_driver')
        cc = 2 * ZETA_C_NOM * math.sqrt(v['clutch_stiffness'] * v['driver_inertia'])
        w = 2 * math.pi * R['CB_driver']['metrics']['fn_hz']
        out.append(f'Eq. (6) sizes the clutch damping on Kc and Ii: Cc = {cc:.3g} N m s/rad at '
                   f'ζc = {ZETA_C_NOM:g}, whose impedance at the CB mesh mode '
                   f'({hz(w / 2 / math.pi)}) is Cc·ω = {cc * w:.3g} N m/rad, '
                   f'{cc * w / v["clutch_stiffness"]:.1f} '
                   f'times Kc. At mesh frequencies the clutch damper, not its spring, couples the '
                   f'gears to the driver and load, which is why ζc moves the CB resonance.')
    return out


# ------------------------------------------------------------------------------------ driver

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Regenerate the paper\'s parametric study (Figs 3-13) from offline up/down '
                    'sweeps and write a claim-by-claim verdict page.',
        epilog='figures for --only: ' + ', '.join(f'{k} ({v[0]})' for k, v in FIGURES.items()))
    ap.add_argument('--quick', action='store_true',
                    help=f'reduced settings: {QUICK["f_start"]:g}-{QUICK["f_stop"]:g} Hz, ratio '
                         f'{QUICK["ratio"]:g}, settle {QUICK["settle_steps"]}, average '
                         f'{QUICK["average_steps"]} (the options below override it)')
    ap.add_argument('--ratio', metavar='R', help=f'grid ratio (default {PAPER["ratio"]:g})')
    ap.add_argument('--f-start', metavar='HZ',
                    help=f'first mesh frequency (default {PAPER["f_start"]:g})')
    ap.add_argument('--f-stop', metavar='HZ',
                    help=f'last mesh frequency (default {PAPER["f_stop"]:g})')
    ap.add_argument('--settle-steps', metavar='N', help=f'default {PAPER["settle_steps"]}')
    ap.add_argument('--average-steps', metavar='N', help=f'default {PAPER["average_steps"]}')
    ap.add_argument('--jobs', metavar='N', help='processes (default: one per core)')
    ap.add_argument('--out', metavar='DIR', default=DEFAULT_OUT, help=f'default {DEFAULT_OUT}/')
    ap.add_argument('--only', metavar='FIG', action='append', default=[],
                    help='only the cases of these figures (fig03..fig13, 3..13, alt; comma '
                         'separated or repeated)')
    ap.add_argument('--doc', metavar='FILE.md',
                    help=f'also write the verdict page here (it always goes to DIR/{DOC_NAME})')
    ap.add_argument('--report-only', action='store_true',
                    help='run nothing: re-analyse the CSVs listed in DIR/results.json and rewrite '
                         'the figures, results.json and the page')
    return ap


class _UsageError(Exception):
    pass


def _settings(args) -> dict:
    s = dict(QUICK if args.quick else PAPER)
    for opt, key, kind in (('ratio', 'ratio', float), ('f_start', 'f_start', float),
                           ('f_stop', 'f_stop', float), ('settle_steps', 'settle_steps', int),
                           ('average_steps', 'average_steps', int)):
        raw = getattr(args, opt)
        if raw is not None:
            s[key] = _number(key, raw, kind)
    return s


def _selected_cases(only: list[str]) -> tuple[list[Case], list[str]]:
    cases = build_cases()
    if not only:
        return cases, list(FIGURES)
    figs = []
    for item in only:
        for part in filter(None, (p.strip() for p in item.split(','))):
            k = figure_key(part)
            if k not in figs:
                figs.append(k)
    need = {n for f in figs for n in FIGURES[f][1]}
    return [c for c in cases if c.name in need], figs


def run(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    err = sys.stderr
    t_all = time.monotonic()
    ap = build_parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0) if exc.code in (0, None) else 2
    try:
        out = Path(args.out)
        jobs = None
        if args.jobs is not None:
            jobs = _number('jobs', args.jobs, int)
            if jobs < 1:
                raise ParameterError('jobs', f'{jobs} must be >= 1')
        if args.report_only:
            prev = json.loads((out / 'results.json').read_text())
            settings = prev['settings']
            figs = prev['figures_requested']
            names = set(prev['cases'])
            cases = [c for c in build_cases() if c.name in names]
            status = {n: prev['cases'][n] for n in names}
            timing = prev.get('timing', {})
            command = prev.get('command', [PROG])
        else:
            settings = _settings(args)
            cases, figs = _selected_cases(args.only)
            sweep_plan(settings['f_start'], settings['f_stop'], settings['ratio'], 'updown')
            SweepSpec(**settings).check()
            if out.exists() and not out.is_dir():
                raise ParameterError('out', f'{str(out)!r} is not a directory')
            if args.doc and not Path(args.doc).resolve().parent.is_dir():
                raise ParameterError('doc', f'directory of {args.doc!r} does not exist')
            command = [PROG, *argv]
    except ParameterError as exc:
        err.write(f'{PROG}: error: {exc.name}: {exc.reason}\n')
        return 2
    except FileNotFoundError as exc:
        err.write(f'{PROG}: error: report-only: {exc.filename} not found (run the study first)\n')
        return 2

    out.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        status: dict[str, dict] = {}
        specs, runnable = [], []
        for c in cases:
            spec = SweepSpec(values=dict(c.values), label=c.name, **settings)
            try:
                spec.check()
            except ParameterError as exc:
                status[c.name] = {'status': 'refused', 'reason': f'{exc.name}: {exc.reason}'}
                continue
            specs.append(spec)
            runnable.append(c)
        n_proc = min(jobs or os.cpu_count() or 1, max(len(specs), 1))
        load = os.getloadavg()[0]
        n_pts = len(sweep_plan(settings['f_start'], settings['f_stop'], settings['ratio'],
                               'updown'))
        err.write(f'{PROG}: {len(specs)} up/down sweeps of {n_pts}'
                  f' points on {n_proc} processes'
                  f'{f" ({len(cases) - len(specs)} refused)" if len(specs) < len(cases) else ""}\n')
        t0 = time.monotonic()
        results = run_many(specs, jobs=n_proc) if specs else []
        sweeps_wall = time.monotonic() - t0
        for c, rows in zip(runnable, results):
            path = out / f'{c.name}.csv'
            _atomic_write(path, lambda p, rows=rows: write_csv(rows, p))
            faults = [r['status'] for r in rows if r.get('status', 'ok') != 'ok']
            status[c.name] = {'status': 'fault' if faults else 'ok', 'csv': path.name,
                              'reason': faults[0] if faults else ''}
        timing = {'sweeps_wall_s': sweeps_wall, 'cases_run': len(specs), 'jobs': n_proc,
                  'cpu_count': os.cpu_count(), 'loadavg_before': load}

    study = Study(cases, settings, out)
    study.load(status)
    claims = study.evaluate()
    pngs = make_figures(study, figs)
    f_lo, f_hi = settings['f_start'] / 50, settings['f_stop'] / 50
    transfer = {f'{cfg}_{side}': excitation_transfer(cfg, side, f_lo, f_hi)
                for cfg, side in (('NC', 'driver'), ('NC', 'load'), ('CB', 'driver'),
                                  ('CB', 'load'))}
    if not args.report_only:
        timing['total_wall_s'] = time.monotonic() - t_all
    counts: dict[str, int] = {}
    for r in study.results.values():
        counts[r['status']] = counts.get(r['status'], 0) + 1
    info = {'command': command, 'date': _dt.date.today().isoformat(), 'timing': timing,
            'status_counts': counts, 'out': str(out), 'transfer': transfer}
    doc = render_markdown(study, claims, info)
    results = {
        'settings': settings, 'paper_settings': all(settings[k] == v for k, v in PAPER.items()),
        'command': command, 'figures_requested': figs, 'figures': pngs, 'timing': timing,
        'cases': {n: {'status': r['status'], 'reason': r['reason'], 'csv': r['csv'],
                      'overrides': study.cases[n].values, 'group': study.cases[n].group,
                      'metrics': r['metrics']} for n, r in study.results.items()},
        'claims': claims, 'excitation_transfer': transfer,
        'definitions': {'jump_ratio': JUMP_RATIO, 'band_tolerance': BAND_TOLERANCE,
                        'reversal_ratio': REVERSAL_RATIO, 'entire_range': ENTIRE_RANGE,
                        'same_peak': SAME_PEAK, 'same_edges_steps': SAME_EDGES,
                        'barely_peak': BARELY_PEAK, 'barely_edges_steps': BARELY_EDGES},
    }

    def dump(p):
        with open(p, 'w') as fh:
            json.dump(_jsonable(results), fh, indent=1)
            fh.write('\n')
    _atomic_write(out / 'results.json', dump)

    def write_doc(p):
        with open(p, 'w') as fh:
            fh.write(doc)
    _atomic_write(out / DOC_NAME, write_doc)
    if args.doc:
        _atomic_write(Path(args.doc), write_doc)
    v = {}
    for c in claims:
        v[c['verdict']] = v.get(c['verdict'], 0) + 1
    n_csv = sum(1 for r in study.results.values() if r['csv'])
    err.write(f'{PROG}: wrote {len(pngs)} figures, {n_csv}'
              f' CSVs, results.json and {DOC_NAME} to {out}'
              f'{f" and {args.doc}" if args.doc else ""}; verdicts: '
              + ', '.join(f'{k} {n}' for k, n in v.items())
              + (f'; sweeps {timing["sweeps_wall_s"]:.1f} s, total {timing["total_wall_s"]:.1f} s'
                 if timing else '') + '\n')
    for n, r in study.results.items():
        if r['status'] in ('refused', 'fault'):
            err.write(f'{PROG}: {n}: {r["status"]}: {r["reason"]}\n')
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run(argv)


if __name__ == '__main__':
    sys.exit(main())
