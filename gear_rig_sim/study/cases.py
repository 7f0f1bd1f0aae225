"""
The case catalogue of the paper study: every up-and-down sweep the verdicts read, by name.

A case is a set of model overrides on Table 1 (``model_defaults``). The values swept (inertia
factors, backlashes, clutch stiffness multiples, damping ratios) are the constants below; the
paper does not state its own. The paper's Fig. 11 labels b, the HALF backlash; the ``backlash``
parameter is the total 2b, so b = 5 um is ``backlash=1e-5``.

Case names are built by the ``*_case`` helpers, never spelled out elsewhere, so that a nominal
value maps onto the base case (``kc_case('CB', 1.0) == 'CB_driver'``) and the claims, figures and
page all agree on which CSV a number comes from.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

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


def fmt_num(x: float) -> str:
    """Format a case value as it appears in case names and labels: 2.0 -> '2', 0.5 -> '0.5'."""
    return str(int(x)) if float(x).is_integer() else f'{x:g}'


@dataclass
class Case:
    """One sweep of the study: its name (the CSV's stem), model overrides, family and a note."""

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
    return f'{cfg}_{exc}' if m == 1.0 else f'{cfg}_{exc}_J{fmt_num(m)}'


def backlash_case(cfg: str, b_um: float) -> str:
    return f'{cfg}_driver' if b_um == B_NOM_UM else f'{cfg}_driver_b{fmt_num(b_um)}um'


def kc_case(cfg: str, m: float) -> str:
    return f'{cfg}_driver' if m == 1.0 else f'{cfg}_driver_kc{fmt_num(m)}'


def zc_case(z: float) -> str:
    return 'CB_driver' if z == ZETA_C_NOM else f'CB_driver_zc{fmt_num(z)}'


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
                                  f'b = {fmt_num(b)} um (backlash = 2b)'))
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


def inertia_cases(cfg: str, exc: str) -> list[str]:
    """Return the load-inertia case names of one configuration and excitation, smallest first."""
    return [inertia_case(cfg, exc, m) for m in LOAD_INERTIA_FACTORS]
