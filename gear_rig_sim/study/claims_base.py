"""
The vocabulary of the claims: verdicts, thresholds, number formats, the Ctx and shared helpers.

The verdict words and thresholds, the number formats of the evidence, the :class:`Ctx` a claim
reads its cases through, and helpers more than one family of claims uses.

A claim function takes a :class:`Ctx` and returns ``(verdict, evidence text, numbers)``. It names
cases by their nominal names; the Ctx maps them to another reading's cases when the claim is
re-evaluated under that reading, so one function serves every reading.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from .measures import median_log_change

if TYPE_CHECKING:
    from .study import Study

HOLDS, PARTLY, NOT, NA = 'holds', 'partly', 'does not hold', 'not assessed'

#: thresholds of the verdicts (stated in the page)
ENTIRE_RANGE = 0.95         # "over the entire frequency range": at least this fraction of points
SAME_PEAK = 0.05            # "almost the same": peak ODTE within 5 % ...
SAME_EDGES = 2              # ... and band edges within 2 grid steps
BARELY_PEAK = 0.10          # "barely / little / not much": peak within 10 % ...
BARELY_EDGES = 5            # ... and band edges within 5 grid steps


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

    def orbit(self, n: str):
        """Return the case's continuation branch (a ContinuationResult), or None."""
        return getattr(self.study, 'orbits', {}).get(self.name(n))

    def analysed(self, *names: str) -> bool:
        """Return True when every case's CSV carries the response-analysis columns."""
        return all(self.m(n).get('analysis') for n in names)


@dataclass
class Claim:
    cid: str
    where: str
    text: str
    core: tuple
    fn: Callable[[Ctx], tuple]
    short: str = ''


def primary_band(ctx, n):
    return ctx.m(n)['primary_band_hz']


def band_centre(b):
    return math.sqrt(b[0] * b[1]) if b else None


def lower_verdict(fracs):
    if all(f >= ENTIRE_RANGE for f in fracs):
        return HOLDS
    if all(f < 0.5 for f in fracs):
        return NOT
    return PARTLY


def family_change(ctx, names, nominal):
    """Largest median |ln ODTE ratio| against the nominal, and the largest peak change."""
    med, peak = 0.0, 0.0
    for n in names:
        if n == nominal or not ctx.has(n):
            continue
        med = max(med, median_log_change(ctx.rows(n), ctx.rows(nominal)))
        p0 = ctx.m(nominal)['peak_odte_m']
        peak = max(peak, abs(ctx.m(n)['peak_odte_m'] - p0) / p0)
    return med, peak
