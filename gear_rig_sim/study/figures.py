"""
The figures of the paper study, one PNG per figure key (fig03..fig13 and ``alt``).

:data:`FIGURES` is the table: each key maps to a :class:`FigureSpec` with its title, the cases it
plots (which is also what ``--only`` runs) and the function that draws it. A figure none of whose
cases has rows is skipped. Matplotlib is imported only when a figure is drawn, so the rest of the
study (and ``--help``) does not need it.
"""
from __future__ import annotations

from functools import partial
from typing import TYPE_CHECKING, Callable, NamedTuple

import numpy as np

from ..model.params import ParameterError
from ..sweep.summary import branch, find_jumps
from .cases import (HALF_BACKLASH_UM, KC_CI_CO, KC_MULTIPLES, LOAD_INERTIA_FACTORS, READINGS,
                    ZETA_C, backlash_case, fmt_num, inertia_cases, kc_case, zc_case)

if TYPE_CHECKING:
    from .study import Study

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


def _subplots(*args, **kwargs):
    import matplotlib.pyplot as plt
    return plt.subplots(*args, **kwargs)


# ------------------------------------------------------------------------------ one per figure

def _odte_and_dte(study, case, ref=None):
    """Draw (a) the ODTE of one case, over a reference case in grey; (b) its DTE max, mean, min."""
    fig, ax = _subplots(1, 2, figsize=(11, 4.2))
    _odte_panel(ax[0], study, [case], [case], '(a) ODTE', ref=ref)
    _dte_panel(ax[1], study, case, f'(b) DTE, {case}')
    return fig


def _displacements(study, cfg, with_odte=False):
    """
    Draw the gear 1 and gear 2 displacement over the sweep time, by excitation.

    With with_odte (CB): an ODTE panel first and the NC case of each excitation dotted for
    contrast.
    """
    fig, ax = _subplots(1, 3 if with_odte else 2, figsize=(15 if with_odte else 11, 4.2))
    names = [f'{cfg}_{e}' for e in ('none', 'driver', 'load')]
    i = 0
    if with_odte:
        _odte_panel(ax[0], study, names, names, f'(a) ODTE, {cfg}')
        i = 1
    for g, a in (('gear1', ax[i]), ('gear2', ax[i + 1])):
        for n, c in zip(names, _colors(3)):
            if _have(study, n):
                _plot_disp(a, study, n, c, n, g)
            if with_odte and _have(study, f'NC_{n[3:]}'):
                _plot_disp(a, study, f'NC_{n[3:]}', c, f'NC_{n[3:]}', g)
                a.lines[-1].set_ls(':')
        _disp_axes(a, f'({"abc"[i + (g == "gear2")]}) {g} displacement', g)
        a.legend(fontsize=7)
    return fig


def _nc_against_cb(study):
    fig, ax = _subplots(figsize=(7, 4.5))
    _odte_panel(ax, study, ['NC_driver', 'CB_driver'], ['NC', 'CB'], 'driver excitation')
    return fig


def _one_clutch(study):
    fig, ax = _subplots(1, 2, figsize=(12, 4.5))
    for a, c, t in ((ax[0], 'CI', '(a) clutch at the driving shaft (CI)'),
                    (ax[1], 'CO', '(b) clutch at the driven shaft (CO)')):
        _odte_panel(a, study, [f'{c}_driver', f'{c}_load'],
                    [f'{c} driver exc.', f'{c} load exc.'], t,
                    ref=('NC_driver', 'NC driver exc.'))
    return fig


def _load_inertia(study, cfg):
    """ODTE (top) and gear-1 displacement (bottom) by load inertia, driver and load excitation."""
    fig, ax = _subplots(2, 2, figsize=(12, 8))
    labs = [f'Io = {fmt_num(m)}x' for m in LOAD_INERTIA_FACTORS]
    for col, exc in enumerate(('driver', 'load')):
        names = inertia_cases(cfg, exc)
        _odte_panel(ax[0, col], study, names, labs, f'({"ab"[col]}) ODTE, {cfg}, {exc} '
                    'excitation')
        for n, lab, c in zip(names, labs, _colors(len(names))):
            if _have(study, n):
                _plot_disp(ax[1, col], study, n, c, lab)
        _disp_axes(ax[1, col], f'({"cd"[col]}) gear 1 displacement, {exc} excitation')
        ax[1, col].legend(fontsize=7)
    return fig


def _backlash(study):
    fig, ax = _subplots(1, 2, figsize=(12, 4.5))
    for a, cfg in zip(ax, ('NC', 'CB')):
        names = [backlash_case(cfg, b) for b in HALF_BACKLASH_UM]
        labs = []
        for b, n in zip(HALF_BACKLASH_UM, names):
            bs = study.results.get(n, {}).get('metrics') or {}
            labs.append(f'b = {fmt_num(b)} µm '
                        f'(back-side pts {bs.get("backside_points", "-")})')
        _odte_panel(a, study, names, labs, f'({"ab"[cfg == "CB"]}) {cfg}, driver '
                    'excitation; b = half backlash')
    return fig


def _clutch_stiffness(study):
    """
    Draw the clutch stiffness figure: CB ODTE, input clutch disengagement, CI and CO.

    (a) CB ODTE by clutch stiffness, (b) how much of each window the input clutch is
    disengaged, (c) CI and CO at 1x and the high multiple.
    """
    fig, ax = _subplots(1, 3, figsize=(17, 4.8))
    names = [kc_case('CB', m) for m in KC_MULTIPLES]
    labs = [f'Kc = {fmt_num(m)}x' for m in KC_MULTIPLES]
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
                ['CI 1x', f'CI {fmt_num(KC_CI_CO)}x', 'CO 1x',
                 f'CO {fmt_num(KC_CI_CO)}x'],
                '(c) CI and CO, driver excitation')
    return fig


def _clutch_damping(study):
    fig, ax = _subplots(figsize=(7.5, 4.8))
    _odte_panel(ax, study, [zc_case(z) for z in ZETA_C],
                [f'ζc = {fmt_num(z)}' for z in ZETA_C], 'CB, driver excitation')
    return fig


def _readings(study):
    """One row per reading: each of its nominal cases against the case run under the reading."""
    ncol = max(len(rd.subs) for rd in READINGS)
    fig, ax = _subplots(len(READINGS), ncol, figsize=(5.4 * ncol, 3.6 * len(READINGS)),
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
    return fig


# ------------------------------------------------------------------------------------ the table

class FigureSpec(NamedTuple):
    """
    A figure: its title, the cases it plots and the function that draws it.

    The cases are also what ``--only`` runs for the figure; the function draws it from the
    study and returns the matplotlib figure.
    """

    title: str
    cases: list[str]
    draw: Callable[['Study'], object]


FIGURES: dict[str, FigureSpec] = {
    'fig03': FigureSpec('NC, no excitation', ['NC_none'],
                        partial(_odte_and_dte, case='NC_none')),
    'fig04': FigureSpec('NC, driver excitation', ['NC_none', 'NC_driver'],
                        partial(_odte_and_dte, case='NC_driver', ref=('NC_none', 'NC_none'))),
    'fig05': FigureSpec('NC gear displacement by excitation', ['NC_none', 'NC_driver', 'NC_load'],
                        partial(_displacements, cfg='NC')),
    'fig06': FigureSpec('CB by excitation: ODTE and gear displacement',
                        ['CB_none', 'CB_driver', 'CB_load', 'NC_none', 'NC_driver', 'NC_load'],
                        partial(_displacements, cfg='CB', with_odte=True)),
    'fig07': FigureSpec('NC against CB, driver excitation', ['NC_driver', 'CB_driver'],
                        _nc_against_cb),
    'fig08': FigureSpec('CI and CO, driver and load excitation',
                        ['NC_driver', 'NC_load', 'CI_driver', 'CI_load', 'CO_driver', 'CO_load'],
                        _one_clutch),
    'fig09': FigureSpec('NC, load inertia',
                        inertia_cases('NC', 'driver') + inertia_cases('NC', 'load'),
                        partial(_load_inertia, cfg='NC')),
    'fig10': FigureSpec('CB, load inertia',
                        inertia_cases('CB', 'driver') + inertia_cases('CB', 'load')
                        + inertia_cases('NC', 'driver') + inertia_cases('NC', 'load'),
                        partial(_load_inertia, cfg='CB')),
    'fig11': FigureSpec('backlash, NC and CB, driver excitation',
                        [backlash_case(c, b) for c in ('NC', 'CB') for b in HALF_BACKLASH_UM],
                        _backlash),
    'fig12': FigureSpec('clutch stiffness, CB (and CI, CO), driver excitation',
                        [kc_case('CB', m) for m in KC_MULTIPLES]
                        + ['CI_driver', 'CO_driver', kc_case('CI', KC_CI_CO),
                           kc_case('CO', KC_CI_CO)],
                        _clutch_stiffness),
    'fig13': FigureSpec('clutch damping ratio, CB, driver excitation',
                        [zc_case(z) for z in ZETA_C], _clutch_damping),
    'alt': FigureSpec('other readings of modelling choices',
                      # every reading's cases with their nominal ones, and the base cases
                      sorted({n for rd in READINGS for kv in rd.subs.items() for n in kv}
                             | {'NC_none', 'NC_driver', 'NC_load', 'CB_driver', 'CB_none',
                                'CB_load'}),
                      _readings),
}


def figure_key(text: str) -> str:
    t = text.strip().lower()
    if t == 'alt':
        return t
    t = t.removeprefix('fig').removeprefix('ure').strip()
    if t.isdigit() and f'fig{int(t):02d}' in FIGURES:
        return f'fig{int(t):02d}'
    raise ParameterError('only', f'{text!r} is not one of {", ".join(FIGURES)} (or 3..13)')


def make_figures(study: Study, figs: list[str]) -> dict[str, str]:
    """Draw the figures ``figs`` into ``study.out``; returns figure key -> PNG file name."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out = {}
    sfx = (f'{study.settings["f_start"]:.0f}–{study.settings["f_stop"]:.0f} Hz, ratio '
           f'{study.settings["ratio"]:g}, {study.settings["settle_steps"]}+'
           f'{study.settings["average_steps"]} steps')
    for key in figs:
        spec = FIGURES[key]
        if not any(_have(study, n) for n in spec.cases):
            continue
        fig = spec.draw(study)
        fig.suptitle(f'{key.replace("fig", "Fig. ").replace("Fig. 0", "Fig. ")}: {spec.title}  '
                     f'[{sfx}]', fontsize=10)
        fig.tight_layout(rect=(0, 0, 1, 1 - 0.4 / fig.get_figheight()))
        path = study.out / f'{key}.png'
        fig.savefig(path, dpi=110)
        plt.close(fig)
        out[key] = path.name
    return out


def make_orbit_figures(study: Study) -> dict[str, str]:
    """
    Draw the response diagrams of the traced branches over the case's sweep points.

    ``orbits.output.plot``: stable solid, unstable dashed, special points marked, over the case's
    up and down sweep points. Return figure key -> PNG file name.
    """
    from ..orbits import output as orbit_output
    from .orbit_cases import ORBIT_FIGURES

    out = {}
    for key, (case, title) in ORBIT_FIGURES.items():
        res = study.orbits.get(case)
        if res is None:
            continue
        rows = study.results.get(case, {}).get('rows') or None
        path = study.out / f'{key}.png'
        f = [r[res.column] for r in res.rows]
        # the stop reason's text is on the page; the title keeps to what fits above the plot
        reach = f' (branch {min(f):.0f}–{max(f):.0f} Hz)' if f else ''
        orbit_output.plot(res, path, sweep_rows=rows, title=title + reach)
        out[key] = path.name
    return out
