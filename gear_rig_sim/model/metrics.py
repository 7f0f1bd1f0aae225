"""
Window statistics of the DTE and the clutches, from the kernel's accumulator or from samples.

ODTE is eq. (8) of the paper, ``sqrt(mean((DTE[i+1] - DTE[i])^2))`` over the N steps of a window,
the first difference taken against the DTE at the window's start. Being a per-step difference it
scales with dt and with the mesh frequency; the RMS of DTE about its mean is reported beside it.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from . import kernel as K


@dataclass(frozen=True)
class WindowStats:
    steps: int
    odte_m: float
    dte_rms_m: float
    dte_mean_m: float
    dte_min_m: float
    dte_max_m: float
    backside_contact_fraction: float
    separation_fraction: float
    clutch_in_disengaged_fraction: float
    clutch_out_disengaged_fraction: float
    clutch_in_disengage_events: int
    clutch_out_disengage_events: int
    gear1_displacement_rad: float
    gear2_displacement_rad: float

    def as_dict(self) -> dict:
        return asdict(self)


STAT_FIELDS = tuple(f.name for f in fields(WindowStats))


def new_accumulator() -> np.ndarray:
    return np.zeros(K.A_SIZE)


def from_accumulator(acc: np.ndarray) -> WindowStats:
    n = acc[K.A_N]
    if n < 1:
        raise ValueError('empty window: no steps accumulated')
    mean_x = acc[K.A_SUM_DTE] / n
    var = max(acc[K.A_SUM_DTE2] / n - mean_x * mean_x, 0.0)
    return WindowStats(
        steps=int(n),
        odte_m=math.sqrt(acc[K.A_SUM_DDTE2] / n),
        dte_rms_m=math.sqrt(var),
        dte_mean_m=acc[K.A_REF] + mean_x,
        dte_min_m=float(acc[K.A_MIN]),
        dte_max_m=float(acc[K.A_MAX]),
        backside_contact_fraction=acc[K.A_BACKSIDE] / n,
        separation_fraction=acc[K.A_SEPARATED] / n,
        clutch_in_disengaged_fraction=acc[K.A_IN_DISENGAGED] / n,
        clutch_out_disengaged_fraction=acc[K.A_OUT_DISENGAGED] / n,
        clutch_in_disengage_events=int(acc[K.A_IN_EVENTS]),
        clutch_out_disengage_events=int(acc[K.A_OUT_EVENTS]),
        gear1_displacement_rad=acc[K.A_SUM_THETA1] / n,
        gear2_displacement_rad=acc[K.A_SUM_THETA2] / n,
    )


def accumulate_samples(dte: np.ndarray, dte_before: float, half_backlash: float,
                       acc: np.ndarray | None = None) -> np.ndarray:
    """
    Return the DTE part of the kernel's accumulator rebuilt from full-rate samples, bit for bit.

    ``kernel.advance`` adds each step's terms to running sums in step order; ``np.cumsum`` adds
    in the same order from the same start (0.0), so the sums and hence ``from_accumulator``'s
    ODTE, RMS and mean equal the kernel's exactly (``np.mean`` would sum pairwise and differ in
    the last bits). ``dte_before`` is the DTE at the
    window's start, the kernel's ``A_REF`` and first ``A_LAST_DTE``. Only the DTE entries are
    filled: the clutch counters and theta sums come from elsewhere (the dte_batch header).
    """
    dte = np.asarray(dte, dtype=float)
    if dte.size == 0:
        raise ValueError('empty window: no DTE samples')
    if acc is None:
        acc = new_accumulator()
    d = np.diff(dte, prepend=dte_before)
    x = dte - dte_before
    acc[K.A_N] = float(dte.size)
    acc[K.A_SUM_DDTE2] = np.cumsum(d * d)[-1]
    acc[K.A_SUM_DTE] = np.cumsum(x)[-1]
    acc[K.A_SUM_DTE2] = np.cumsum(x * x)[-1]
    acc[K.A_MIN] = dte.min()
    acc[K.A_MAX] = dte.max()
    backside = dte < -half_backlash
    acc[K.A_BACKSIDE] = float(np.count_nonzero(backside))
    acc[K.A_SEPARATED] = float(np.count_nonzero(~backside & (dte <= half_backlash)))
    acc[K.A_LAST_DTE] = dte[-1]
    acc[K.A_REF] = dte_before
    return acc
