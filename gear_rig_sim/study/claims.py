"""
The claim table: every written claim of sections 3 and 4, its cases and its deciding function.

Each claim comes with the cases it needs and the function that decides it. Figs 3-8 are in
:mod:`.claims_configs`, Figs 9-13 in :mod:`.claims_parametric`; the section-4 conclusions, which
draw on both, are here.
"""
from __future__ import annotations

import math

from .cases import HALF_BACKLASH_UM, KC_CI_CO, ZETA_C, backlash_case, inertia_case, \
    inertia_cases, kc_case, zc_case
from .claims_base import HOLDS, NA, NOT, PARTLY, Claim, band_s, family_change, frac, \
    lower_verdict, um
from .claims_configs import (c_cb_disp, c_cb_lower, c_cb_narrower, c_cb_shift, c_cico_lower,
                             c_jumps, c_kink, c_nc_disp, c_nc_exc_same, c_softening)
from .claims_parametric import (c_cb_backlash, c_cb_disp_driver_vs_load, c_cb_inertia_disp,
                                c_cb_no_backside, c_kc_cico, c_nc_b5, c_nc_backlash,
                                c_nc_inertia_disp, c_nc_inertia_dominant, c_nc_inertia_shift,
                                c_zc)
from .claims_response import (c_cb_inertia_steady_classes, c_cb_j10_superharmonic_orders,
                              c_cb_steady_classes, c_cico_other_side_classes, c_kc_classes,
                              c_multiple_orders, c_nc_unsteady_classes, c_primary_orbit)
from .measures import count_lower


def c_not_assessed(reason):
    def fn(ctx):
        return NA, reason, {}
    return fn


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
    return lower_verdict(fr), '; '.join(parts) + '.', nums


def c_mitigate(ctx):
    fams = {
        'excitation': ({'NC': ['NC_none', 'NC_driver', 'NC_load'],
                        'CB': ['CB_none', 'CB_driver', 'CB_load']}, '_none'),
        'load inertia': ({'NC': inertia_cases('NC', 'driver'),
                          'CB': inertia_cases('CB', 'driver')}, '_driver'),
        'backlash': ({'NC': [backlash_case('NC', b) for b in HALF_BACKLASH_UM],
                      'CB': [backlash_case('CB', b) for b in HALF_BACKLASH_UM]}, '_driver'),
    }
    parts, better, ties, nums = [], [], [], {}
    for fam, (sets, nom) in fams.items():
        s = {}
        for cfg, names in sets.items():
            s[cfg] = family_change(ctx, names, f'{cfg}{nom}')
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
    return lower_verdict(fr), '; '.join(parts) + '.', nums


def c_alias(cid):
    def fn(ctx):
        v, ev, nums = CLAIM_BY_ID[cid].fn(ctx)
        return v, f'Same evidence as {cid}: {ev}', nums
    return fn


CLAIMS = [
    Claim('C1', 'Fig 3', 'NC without excitation: a distinct softening nonlinearity; the peak '
          'bends to the left.', ('NC_none',), c_softening, 'NC softening, peak bent left'),
    Claim('C2', 'Fig 3', 'NC without excitation shows jump phenomena.', ('NC_none',), c_jumps,
          'NC jump phenomena'),
    Claim('C3', 'Fig 3', 'NC without excitation shows multiple resonances.', ('NC_none',),
          c_multiple_orders, 'NC multiple resonances'),
    Claim('C4', 'Fig 3', 'NC without excitation shows a kink (onset of contact loss).',
          ('NC_none',), c_kink, 'NC kink at contact loss'),
    Claim('C5', 'Fig 3 / sec 3', 'Primary resonance at fm ≈ fn ≈ 2700 Hz; the calculated '
          'natural frequency is around 2700 Hz.', ('NC_none',), c_primary_orbit,
          'primary resonance ≈ 2700 Hz'),
    Claim('C6', 'Fig 4', 'NC with driver excitation: magnitude and overlap frequency range almost '
          'the same as without excitation.', ('NC_none', 'NC_driver'), c_nc_exc_same,
          'NC driver ≈ NC none'),
    Claim('C7', 'Fig 4', 'NC with driver excitation: unsteady responses with repeated jumps over '
          'the overlap range, in both sweep directions, due to the excitation.',
          ('NC_none', 'NC_driver'), c_nc_unsteady_classes('driver'), 'NC driver exc. unsteady'),
    Claim('C8', 'Fig 4', 'The same trends with excitation at the output shaft (NC, load '
          'excitation unsteady).', ('NC_none', 'NC_load'), c_nc_unsteady_classes('load'),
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
    Claim('C12', 'Fig 6', 'CB: steady DTE over the overlap range, without repeated jumps, in '
          'every excitation condition (the clutch mitigates the excitation).', ('CB_driver',),
          c_cb_steady_classes, 'CB steady, no repeated jumps'),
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
          ('CI_driver', 'CI_load', 'CO_driver', 'CO_load'), c_cico_other_side_classes,
          'CI/CO unsteady, other-side excitation'),
    Claim('C17', 'Fig 8', 'The clutch dynamics dominate the gear installed near the clutch.',
          ('CI_driver',), c_not_assessed(
              'The mesh ties the two gears to within DTE/r (µm against mrad of clutch wind-up), '
              'so neither ODTE nor the two mean gear angles in the CSV separate "the gear near '
              'the clutch" from the other; no measure was defined for it.'),
          'clutch dominates near gear'),
    Claim('C18', 'Fig 9', 'NC: as the load inertia increases, the overlap band shifts to lower '
          'frequencies.', ('NC_driver',) + tuple(inertia_cases('NC', 'driver')),
          c_nc_inertia_shift, 'NC band falls with load inertia'),
    Claim('C19', 'Fig 9', 'NC: the gear displacement increases as the load inertia decreases '
          'under driver excitation, and the reverse under load excitation.',
          tuple(inertia_cases('NC', 'driver') + inertia_cases('NC', 'load')), c_nc_inertia_disp,
          'NC displacement vs inertia trends'),
    Claim('C20', 'Fig 9', 'NC: DTE and displacement depend dominantly on the load inertia.',
          tuple(inertia_cases('NC', 'driver') + inertia_cases('NC', 'load')
                + inertia_cases('CB', 'driver') + inertia_cases('CB', 'load')),
          c_nc_inertia_dominant, 'NC dominated by load inertia'),
    Claim('C21', 'Fig 10', 'CB: no unsteady behaviour over the overlap range, and the range does '
          'not shift much with the load inertia.',
          tuple(inertia_cases('CB', 'driver') + inertia_cases('CB', 'load')),
          c_cb_inertia_steady_classes,
          'CB steady, band fixed vs inertia'),
    Claim('C22', 'Fig 10', 'CB: at a load inertia ratio of ten the ODTE increases dominantly at '
          'the 2nd superharmonic frequency.', ('CB_driver', inertia_case('CB', 'driver', 10.0)),
          c_cb_j10_superharmonic_orders, 'CB 10x inertia: superharmonic rise'),
    Claim('C23', 'Fig 10', 'CB: the gear displacement increases considerably in specific '
          'frequency ranges, especially at a high load ratio.',
          tuple(inertia_cases('CB', 'driver') + inertia_cases('CB', 'load')) + ('NC_driver',),
          c_cb_inertia_disp, 'CB displacement rises at high inertia'),
    Claim('C24', 'Fig 10', 'CB, contrary to NC: the displacement increases more under driver than '
          'under load excitation.',
          tuple(inertia_cases('CB', 'driver') + inertia_cases('CB', 'load')),
          c_cb_disp_driver_vs_load, 'CB displacement: driver > load'),
    Claim('C25', 'Fig 11', 'NC: the ODTE decreases with the backlash.',
          tuple(backlash_case('NC', b) for b in HALF_BACKLASH_UM), c_nc_backlash,
          'NC ODTE falls with backlash'),
    Claim('C26', 'Fig 11', 'NC at b = 5 µm: a hardening nonlinearity from double-side contact.',
          (backlash_case('NC', 5.0), 'NC_driver'), c_nc_b5, 'NC b=5 µm hardening, double contact'),
    Claim('C27', 'Fig 11', 'CB: the DTE is barely affected by the backlash.',
          tuple(backlash_case(c, b) for c in ('NC', 'CB') for b in HALF_BACKLASH_UM),
          c_cb_backlash, 'CB barely affected by backlash'),
    Claim('C28', 'Fig 11', 'CB: no double-side contact even at a very small backlash.',
          (backlash_case('CB', 5.0), backlash_case('NC', 5.0)), c_cb_no_backside,
          'CB no double-side contact at b=5 µm'),
    Claim('C29', 'Fig 12', 'CB: above a specific clutch stiffness the response loses its typical '
          'nonlinear behaviour and becomes very unsteady (impulsive clutch torque); keep the '
          'stiffness below it.', ('CB_driver', kc_case('CB', 1000.0)), c_kc_classes,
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
          + tuple(inertia_cases('NC', 'driver') + inertia_cases('CB', 'driver'))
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
