"""
Figures of a sweep's response analysis, from the sweep rows and the side file (matplotlib Agg).

* :func:`waterfall_png`: DTE frequency against mesh frequency, colour = amplitude in dB re 1 um,
  up and down sweeps side by side, with the 0.5x, 1x, 2x and 3x mesh-order lines.
* :func:`poincare_png`: the Poincare section (DTE against DTE rate) of one point.
* :func:`bifurcation_png`: the section's DTE values against mesh frequency, both directions: one
  dot per mesh frequency for period-1, n dots for period-n, a band for quasi-periodic and chaos.

``rows`` may be None: the side file carries the direction, frequency and class of every point.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .sidefile import SideFile  # noqa: E402

ORDER_LINES = (0.5, 1.0, 2.0, 3.0)
DB_REF_M = 1e-6           # 0 dB = 1 um
DB_RANGE = 100.0          # colour scale spans the top 100 dB


def _directions(rows, side: SideFile):
    if rows is None:
        return [str(d) for d in side['direction']]
    if len(rows) != len(side):
        raise ValueError(f'{len(rows)} rows for a side file of {len(side)} points')
    return [r['direction'] for r in rows]


def _edges(centres: np.ndarray) -> np.ndarray:
    """Cell edges around sorted centres (geometric mid-points: the sweep grid is geometric)."""
    c = np.asarray(centres, float)
    if len(c) == 1:
        return np.array([c[0] * 0.99, c[0] * 1.01])
    mid = np.sqrt(c[1:] * c[:-1])
    return np.concatenate([[c[0] ** 2 / mid[0]], mid, [c[-1] ** 2 / mid[-1]]])


def waterfall_png(rows, side: SideFile, path, max_order: float = 3.5, freq_cells: int = 400
                  ) -> Path:
    """
    Write the waterfall of the up and down sweeps. Each point's spectrum is binned onto.

    ``freq_cells`` DTE-frequency cells (the largest amplitude in a cell is shown).
    """
    dirs = _directions(rows, side)
    fm_all = side['mesh_frequency_hz']
    f_top = max_order * float(np.nanmax(fm_all))
    y_edges = np.linspace(0.0, f_top, freq_cells + 1)
    panels = [d for d in ('up', 'down') if d in dirs]
    fig, axes = plt.subplots(1, max(1, len(panels)), figsize=(6 * max(1, len(panels)), 4.5),
                             squeeze=False, sharey=True)
    mappable = None
    for ax, d in zip(axes[0], panels):
        idx = [i for i, di in enumerate(dirs) if di == d and side['spectrum_bins'][i] > 0]
        idx.sort(key=lambda i: fm_all[i])
        if not idx:
            continue
        z = np.full((freq_cells, len(idx)), np.nan)
        for col, i in enumerate(idx):
            f, a = side.spectrum(i)
            cell = np.clip(np.searchsorted(y_edges, f, side='right') - 1, 0, freq_cells - 1)
            keep = (f <= f_top) & (f > 0) & np.isfinite(a)
            cz = np.zeros(freq_cells)
            np.maximum.at(cz, cell[keep], a[keep])
            z[:, col] = np.where(cz > 0, cz, np.nan)
        db = 20.0 * np.log10(z / DB_REF_M)
        top = float(np.nanmax(db))
        x = fm_all[idx]
        mappable = ax.pcolormesh(_edges(x), y_edges, db, shading='flat', cmap='viridis',
                                 vmin=top - DB_RANGE, vmax=top)
        for o in ORDER_LINES:
            ax.plot(x, o * x, color='w', lw=0.6, ls='--', alpha=0.8)
            ax.annotate(f'{o:g}x', (x[-1], min(o * x[-1], f_top)), color='w', fontsize=7,
                        ha='right', va='bottom')
        ax.set_xlim(x.min(), x.max())
        ax.set_ylim(0, f_top)
        ax.set_title(f'{d} sweep')
        ax.set_xlabel('mesh frequency [Hz]')
    axes[0][0].set_ylabel('DTE frequency [Hz]')
    if mappable is not None:
        fig.colorbar(mappable, ax=axes[0].tolist(), label='DTE amplitude [dB re 1 um]')
    return _save(fig, path)


def poincare_png(rows, side: SideFile, index: int, path) -> Path:
    """Write the Poincare section of point ``index`` (classified strobes dark, discarded light)."""
    dirs = _directions(rows, side)
    dte, rate = side.section(index)
    start = int(side.settings['poincare_discard_fraction'] * len(dte))
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    ax.plot(dte[:start] * 1e6, rate[:start], '.', color='0.75', ms=3, label='discarded')
    ax.plot(dte[start:] * 1e6, rate[start:], '.', color='C3', ms=4, label='classified')
    fm = side['mesh_frequency_hz'][index]
    cls = side['response_class'][index]
    lam = side['lyapunov_exponent_per_s'][index]
    title = f'{dirs[index]} {fm:.1f} Hz: {cls}'
    if np.isfinite(lam):
        title += f', lambda = {lam:.3g} /s'
    ax.set_title(title, fontsize=9)
    ax.set_xlabel('DTE [um]')
    ax.set_ylabel('DTE rate [m/s]')
    ax.legend(fontsize=7)
    return _save(fig, path)


def bifurcation_png(rows, side: SideFile, path) -> Path:
    """Write the bifurcation-style diagram: classified section DTE values against fm."""
    dirs = _directions(rows, side)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for d, colour, mk in (('up', 'C0', '.'), ('down', 'C1', 'x')):
        xs, ys = [], []
        for i, di in enumerate(dirs):
            if di != d:
                continue
            dte, _ = side.section(i, classified_only=True)
            xs.append(np.full(len(dte), side['mesh_frequency_hz'][i]))
            ys.append(dte)
        if xs:
            ax.plot(np.concatenate(xs), np.concatenate(ys) * 1e6, mk, color=colour, ms=1.5,
                    label=f'{d} sweep', alpha=0.7)
    ax.set_xlabel('mesh frequency [Hz]')
    ax.set_ylabel('DTE at the Poincare section [um]')
    ax.legend(fontsize=8, markerscale=5)
    return _save(fig, path)


def _save(fig, path) -> Path:
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches='tight')
    plt.close(fig)
    return path


def write_figures(rows, side: SideFile, path_for) -> list[Path]:
    """
    Return the waterfall.

    The bifurcation-style diagram and the Poincare section of the point of largest ODTE;
    ``path_for(kind)`` names each file (kind: waterfall, bifurcation, poincare).
    """
    out = [waterfall_png(rows, side, path_for('waterfall')),
           bifurcation_png(rows, side, path_for('bifurcation'))]
    ok = [i for i, r in enumerate(rows) if r.get('status', 'ok') == 'ok']
    if ok:
        peak = max(ok, key=lambda i: rows[i]['odte_m'])
        out.append(poincare_png(rows, side, peak, path_for('poincare')))
    return out
