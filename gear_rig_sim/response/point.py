"""
The per-point entry point of the response analysis, and a sweep loop that calls it.

:func:`analyse_point` takes the state right after a sweep point's averaging window and the
window's DTE samples, and returns the analysis columns (:data:`ANALYSIS_COLUMNS`) plus the arrays
for the side file. It never mutates the state: the Poincare window and the Lyapunov pair run on
copies, so the sweep continues from where its averaging window ended whether the analysis ran
or not.

``gear_rig_sim.sweep.runner.run_sweep`` calls it after each averaging window when a sweep runs
with analysis; ``sweep_node`` calls it with the state the sim reports at the window's end.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..model import kernel as K
from ..model.gear_pair import GearPair
from .lyapunov import largest_lyapunov
from .poincare import (Tolerances, classify_section, forcing_period, poincare_section,
                       section_period, steps_per_period)
from .spectra import MESH_ORDERS, OrderSpectrum, mesh_order_amplitudes, order_column, \
    order_spectrum

#: The CSV columns the analysis adds, after the sweep's own, in this order.
ANALYSIS_COLUMNS = tuple(order_column(o) for o in MESH_ORDERS) + (
    'response_class', 'poincare_period', 'lyapunov_exponent_per_s')

#: The non-column entries of :func:`analyse_point`'s result (the side file's per-point arrays).
SIDE_KEYS = ('spectrum_amplitude_m', 'spectrum_resolution_hz', 'spectrum_span_s',
             'poincare_dte_m', 'poincare_dte_rate_m_per_s', 'poincare_periods_run',
             'poincare_step_s', 'lyapunov_periods')


@dataclass(frozen=True)
class AnalysisSettings:
    """
    What :func:`analyse_point` computes, and what it may cost.

    Poincare window: ``poincare_periods`` forcing periods of ``N = max(ceil(T/dt),
    min_steps_per_period)`` steps of T/N, but never more than ``max_section_steps`` steps in
    all (with driver excitation T is 50 mesh periods; the cap then shortens the window at low
    speed). The first ``poincare_discard_fraction`` of the strobes are not classified: the
    switch from the sweep's dt to T/N is itself a small perturbation (up to ~1e-4 of the orbit)
    that decays over a few periods.
    """

    poincare_periods: int = 128
    poincare_discard_fraction: float = 0.25
    min_steps_per_period: int = 1
    max_section_steps: int = 110_000            # one default sweep point's worth of steps
    window: str = 'rectangular'
    spline_degree: int = 5                      # resampling spline (spectra.py: 5 or 7)
    spectrum_max_order: float = 4.0             # mesh orders kept in the side file
    lyapunov: bool = True                       # only computed where the section is not periodic
    lyapunov_periods: int = 200
    lyapunov_discard: int = 10
    lyapunov_max_steps: int = 220_000           # both trajectories together
    lyapunov_eps: float = 1e-7
    tolerances: Tolerances = field(default_factory=Tolerances)

    def as_dict(self) -> dict:
        return asdict(self)


def nan_result(reason: str = 'undetermined') -> dict:
    """Return the analysis columns of a point that could not be analysed (a fault)."""
    out: dict[str, Any] = {c: float('nan') for c in ANALYSIS_COLUMNS}
    out['response_class'] = reason
    out['poincare_period'] = 0
    return out


def analyse_point(model: GearPair, y: np.ndarray, clock: np.ndarray, dte_window: np.ndarray,
                  settings: AnalysisSettings = AnalysisSettings()) -> dict:
    """
    Order amplitudes, response class.

    Poincare period and (for non-periodic points) the largest Lyapunov exponent of one sweep point.
    ``y`` and ``clock`` are not mutated.
    """
    fm = float(clock[K.C_FM])
    teeth = int(model.values['gear1_teeth'])
    out = nan_result()

    # --- order spectrum of the averaging window ---
    try:
        spec: OrderSpectrum | None = order_spectrum(dte_window, model.dt, fm, teeth,
                                                    settings.window, settings.spline_degree)
    except ValueError:                      # window shorter than two mesh periods
        spec = None
    if spec is not None:
        for o, a in mesh_order_amplitudes(spec, MESH_ORDERS).items():
            out[order_column(o)] = a
        kmax = min(len(spec.amplitude),
                   int(math.floor(settings.spectrum_max_order * fm * spec.span_s)) + 1)
        out['spectrum_amplitude_m'] = spec.amplitude[:kmax]
        out['spectrum_resolution_hz'] = spec.resolution_hz
        out['spectrum_span_s'] = spec.span_s
    else:
        out['spectrum_amplitude_m'] = np.empty(0)
        out['spectrum_resolution_hz'] = float('nan')
        out['spectrum_span_s'] = float('nan')

    # --- Poincare section on copies, classification ---
    period = forcing_period(model, fm)
    n = steps_per_period(period, model.dt, settings.min_steps_per_period)
    periods = max(0, min(settings.poincare_periods, settings.max_section_steps // n))
    out['poincare_step_s'] = period / n
    out['lyapunov_periods'] = 0
    if periods < 2:
        out.update({k: v for k, v in empty_side().items() if k.startswith('poincare_d')})
        out['poincare_periods_run'] = 0
        return out
    section = poincare_section(model, y, clock, periods, settings.min_steps_per_period)
    pts = section.points[:section.completed + 1]
    out['poincare_dte_m'] = pts[:, 0].copy()
    out['poincare_dte_rate_m_per_s'] = pts[:, 1].copy()
    out['poincare_periods_run'] = section.completed
    if section.completed < periods:
        out['response_class'] = 'undetermined'       # the copy faulted: nothing to classify
        return out
    keep = pts[int(settings.poincare_discard_fraction * len(pts)):]
    scale = section.orbit_scale()
    tol = settings.tolerances
    nper = section_period(keep / scale, tol)
    if nper >= 1:
        out['response_class'] = f'period-{nper}'
        out['poincare_period'] = nper
        return out
    # not periodic: the exponent decides between chaos, a torus and a slow transient. It
    # starts where the section ended, so the pair runs on the most settled state available.
    lam_T = None
    if settings.lyapunov:
        lp = min(settings.lyapunov_periods, settings.lyapunov_max_steps // (2 * n))
        if lp > settings.lyapunov_discard + 1:
            est = largest_lyapunov(model, section.y_end, section.clock_end, lp, scale,
                                   settings.lyapunov_discard, settings.lyapunov_eps,
                                   min_steps_per_period=settings.min_steps_per_period)
            out['lyapunov_exponent_per_s'] = est.exponent_per_s
            out['lyapunov_periods'] = est.periods
            lam_T = est.per_period if est.periods else None
    cls, nper = classify_section(keep, scale, lam_T, tol)
    out['response_class'] = f'period-{int(nper)}' if cls == 'period-n' else cls
    out['poincare_period'] = int(nper)
    return out


def empty_side() -> dict:
    """Return the side-file arrays of a point without analysis."""
    return {'spectrum_amplitude_m': np.empty(0), 'spectrum_resolution_hz': float('nan'),
            'spectrum_span_s': float('nan'), 'poincare_dte_m': np.empty(0),
            'poincare_dte_rate_m_per_s': np.empty(0), 'poincare_periods_run': 0,
            'poincare_step_s': float('nan'), 'lyapunov_periods': 0}


def parse_analysis_value(column: str, text: str):
    """Return a CSV cell of an analysis column back to its type (for readers of the sweep CSV)."""
    if column == 'response_class':
        return text
    if column == 'poincare_period':
        return int(text)
    return float(text)


def class_counts(rows) -> dict[str, int]:
    """How many points of each response class, for a summary."""
    out: dict[str, int] = {}
    for r in rows:
        cls = r.get('response_class')
        if cls is None:
            continue
        out[cls] = out.get(cls, 0) + 1
    return dict(sorted(out.items()))
