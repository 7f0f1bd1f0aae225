"""
Order spectrum of the DTE from one averaging window's samples.

The averaging window of a sweep point (``average_steps`` samples at ``dt``) is in general not a
whole number of periods of the response, so a plain FFT of it leaks. The treatment here:

1. **Truncate to whole periods.** The analysed span is the largest whole number ``L`` of *base
   periods* that fits in the window, the base period being ``lcm(2, Z) / fm`` (Z = gear1 teeth).
   Every mesh order that is a multiple of 0.5 and every shaft order (a multiple of ``fm / Z``)
   is then an exact multiple of the bin spacing ``1 / (L * base)``. For the default Z = 50 the
   base period is one shaft revolution, 50 / fm.
2. **Resample exactly.** ``L * base`` is rarely a whole number of steps, so the samples are
   interpolated by an interpolating spline (degree 5 by default, 7 on request) onto
   ``M = ceil(L * base / dt)`` uniform points spanning exactly ``[0, L * base)``. Measured
   error on a sinusoid sampled at dt = 1e-5 s (relative): degree 5: 6.5e-8 at 5 kHz, 7e-5 at
   15 kHz (3x mesh order at 5000 Hz), 5e-4 at 20 kHz; degree 7: 2e-10, 2e-6, 3.5e-5 (and about
   1 ms more per window). When the span is a whole number of steps no interpolation is done.
3. **Rectangular window.** On whole periods the rectangular window is exact for any response that
   is periodic with the forcing (period-1, period-n with n dividing ``L * base * fm`` mesh
   periods): every component sits on a bin and none leaks. A response that is not periodic over
   the span (quasi-periodic, chaotic, still settling) leaks with the rectangular window's
   sidelobes (-13 dB, falling 6 dB/octave); ``window='flattop'`` trades resolution (main lobe
   +-5 bins) for sidelobes below -90 dB and a scalloping error below 0.01 dB for such lines.
   ``window='hann'`` is the compromise (-31 dB, 1.42 dB worst-case scalloping).

Amplitudes are single-sided: a component ``a cos(2 pi f t + phi)`` reads ``a``; the mean reads
its value. Units follow the input (m for DTE).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.signal import get_window

#: The mesh orders reported as CSV columns (fractions of fm).
MESH_ORDERS = (0.5, 1.0, 2.0, 3.0)
WINDOWS = ('rectangular', 'hann', 'flattop')
SPLINE_DEGREE = 5


@dataclass(frozen=True)
class OrderSpectrum:
    """Single-sided amplitude spectrum of one window, with its frequency axis in Hz and orders."""

    frequency_hz: np.ndarray        # bin frequencies k / span, k = 0 .. M//2
    amplitude: np.ndarray           # single-sided amplitude at each bin (units of the signal)
    mesh_frequency_hz: float
    gear1_teeth: int
    span_s: float                   # analysed span, a whole number of base periods
    base_periods: int               # L
    samples: int                    # M, uniform points over the span
    window: str

    @property
    def resolution_hz(self) -> float:
        """Bin spacing; the rectangular window resolves lines one bin apart."""
        return 1.0 / self.span_s

    @property
    def mesh_orders(self) -> np.ndarray:
        return self.frequency_hz / self.mesh_frequency_hz

    @property
    def shaft_orders(self) -> np.ndarray:
        return self.frequency_hz * self.gear1_teeth / self.mesh_frequency_hz

    def bin_of(self, mesh_order: float) -> int:
        """Index of the bin at ``mesh_order * fm`` (exact for multiples of 0.5 and of 1/Z)."""
        k = int(round(mesh_order * self.mesh_frequency_hz * self.span_s))
        if not 0 <= k < len(self.frequency_hz):
            raise ValueError(f'mesh order {mesh_order} is beyond the Nyquist frequency '
                             f'{self.frequency_hz[-1]:.0f} Hz')
        return k

    def amplitude_at(self, mesh_order: float) -> float:
        """
        Amplitude at ``mesh_order * fm``.

        With a tapered window, the largest bin within the window's main lobe (the scalloping then
        is the window's, see the module docstring).
        """
        k = self.bin_of(mesh_order)
        if self.window == 'rectangular':
            return float(self.amplitude[k])
        half = _MAIN_LOBE_BINS[self.window]
        lo, hi = max(0, k - half), min(len(self.amplitude), k + half + 1)
        return float(self.amplitude[lo:hi].max())

    def shaft_order_amplitudes(self, max_mesh_order: float = 3.5) -> tuple[np.ndarray, np.ndarray]:
        """
        Return (shaft orders, amplitudes) of every shaft order up to ``max_mesh_order``.

        Each is on a bin, because the span is a whole number of shaft revolutions whenever it
        holds one (it cannot below fm = Z / window length; then the arrays are empty).
        """
        per_shaft = self.span_s * self.mesh_frequency_hz / self.gear1_teeth  # bins per shaft order
        if per_shaft < 1.0 - 1e-9:
            return np.empty(0), np.empty(0)
        step = int(round(per_shaft))
        kmax = min(len(self.frequency_hz) - 1,
                   int(math.floor(max_mesh_order * self.mesh_frequency_hz * self.span_s + 1e-9)))
        ks = np.arange(0, kmax + 1, step)
        return ks / per_shaft, self.amplitude[ks]


_MAIN_LOBE_BINS = {'hann': 1, 'flattop': 4}


def base_period(mesh_frequency: float, gear1_teeth: int) -> float:
    """
    Return the base period lcm(2, Z) / fm.

    The shortest span on which mesh order 0.5 and every shaft order are bins.
    """
    return math.lcm(2, int(gear1_teeth)) / mesh_frequency


def whole_period_span(n_samples: int, dt: float, mesh_frequency: float, gear1_teeth: int
                      ) -> tuple[float, int]:
    """
    (span s, L): the longest whole number of base periods within ``n_samples * dt``.

    Falls back to whole pairs of mesh periods (2 / fm, so 0.5 order stays a bin; shaft orders are
    then not resolved) when the window is shorter than one base period.
    """
    length = n_samples * dt
    for base in (base_period(mesh_frequency, gear1_teeth), 2.0 / mesh_frequency):
        n = int(math.floor(length / base * (1 + 1e-12)))
        if n >= 1:
            return n * base, n
    raise ValueError(f'a window of {length:g} s is shorter than two mesh periods at '
                     f'{mesh_frequency:g} Hz: no order can be resolved')


def resample_span(x: np.ndarray, dt: float, span: float, degree: int = SPLINE_DEGREE
                  ) -> np.ndarray:
    """``x`` (samples at i*dt) on ``M = ceil(span/dt)`` uniform points over ``[0, span)``."""
    m = int(math.ceil(span / dt * (1 - 1e-12)))
    if abs(m * dt - span) <= 1e-9 * dt:
        return np.asarray(x[:m], dtype=float)              # already whole steps: no interpolation
    # only the samples the new grid needs (plus a margin for the spline's end conditions)
    stop = min(len(x), m + degree + 2)
    t = np.arange(stop) * dt
    spline = make_interp_spline(t, np.asarray(x[:stop], dtype=float), k=degree)
    return spline(np.arange(m) * (span / m))


def order_spectrum(dte: np.ndarray, dt: float, mesh_frequency: float, gear1_teeth: int,
                   window: str = 'rectangular', degree: int = SPLINE_DEGREE) -> OrderSpectrum:
    """
    Return the single-sided amplitude spectrum of the window's DTE samples on whole base periods.

    ``dte[i]`` is taken at time ``i * dt`` (a constant time shift changes only phases).
    """
    if window not in WINDOWS:
        raise ValueError(f'window {window!r} is not one of {", ".join(WINDOWS)}')
    x = np.asarray(dte, dtype=float)
    span, n_base = whole_period_span(len(x), dt, mesh_frequency, gear1_teeth)
    u = resample_span(x, dt, span, degree)
    m = len(u)
    mean = float(u.mean())
    u = u - mean            # the static DTE is ~100x the vibration; keep it out of the taper
    if window == 'rectangular':
        w = np.ones(m)
    else:
        w = get_window(window, m, fftbins=True)   # periodic form: exact on a periodic span
    spec = np.fft.rfft(u * w) / w.sum()           # coherent gain: a line of amplitude a -> a/2
    amp = 2.0 * np.abs(spec)
    amp[0] = abs(mean)
    if m % 2 == 0:
        amp[-1] /= 2.0                            # the Nyquist bin is not doubled
    freq = np.arange(len(amp)) / span
    return OrderSpectrum(freq, amp, float(mesh_frequency), int(gear1_teeth), span, n_base, m,
                         window)


def mesh_order_amplitudes(spectrum: OrderSpectrum, orders=MESH_ORDERS) -> dict[float, float]:
    """Amplitude at each mesh order; NaN for an order above the Nyquist frequency."""
    out = {}
    for o in orders:
        try:
            out[o] = spectrum.amplitude_at(o)
        except ValueError:
            out[o] = float('nan')
    return out


def order_column(order: float) -> str:
    """CSV column name of a mesh order: 0.5 -> amp_mesh_order_0p5_m, 2 -> amp_mesh_order_2_m."""
    text = f'{order:g}'.replace('.', 'p')
    return f'amp_mesh_order_{text}_m'
