"""Tests of gear_rig_sim.response: each measure on a case whose answer is known independently."""
import math

from dataclasses import replace

import numpy as np
import pytest

from gear_rig_sim.model import kernel as K
from gear_rig_sim.model.gear_pair import GearPair, linear_system
from gear_rig_sim.model.rig import Rig
from gear_rig_sim.sweep.results import CSV_COLUMNS, write_csv
from gear_rig_sim.sweep.runner import SweepSpec, run_sweep
from gear_rig_sim.response.lyapunov import largest_lyapunov
from gear_rig_sim.response.point import (ANALYSIS_COLUMNS, SIDE_KEYS, AnalysisSettings,
                                         analyse_point)
from gear_rig_sim.response.poincare import (classify_section, forcing_period, poincare_section,
                                            steps_per_period)
from gear_rig_sim.response.spectra import order_spectrum

DT = 1e-5
N_WINDOW = 10_000

# the rig cases the tests rest on (found by a scan of short runs; see docs/analysis.md)
PERIOD2 = ({}, 5220.0)            # NC defaults, no excitation: just past the flip at 5200-5220 Hz
CHAOS = (dict(input_torque=20.0, excitation='driver', excitation_order=50), 2700.0)
LINEAR = (dict(mesh_stiffness_harmonics=0, excitation='driver', excitation_order=50), 1500.0)


def settled(values, fm, settle=100_000):
    """Return a point as the sweep leaves it: model, rig after settle + window, and the window."""
    model = GearPair.from_values(values)
    rig = Rig(model, fm)
    rig.run(settle)
    window = np.empty(N_WINDOW)
    stats = rig.measure(N_WINDOW, dte_out=window)
    return model, rig, window, stats


# --- order spectrum ------------------------------------------------------------------------

def synthetic(fm, teeth=50, n=N_WINDOW):
    t = np.arange(n) * DT
    parts = {0.5: 3e-7, 1.0: 1e-6, 2.0: 2e-7, 3.0: 1e-7, 7 / teeth: 5e-8}
    x = 2e-4 + sum(a * np.cos(2 * np.pi * o * fm * t + 0.7 * o) for o, a in parts.items())
    return x, parts


@pytest.mark.parametrize('fm', [1000.0, 1234.5, 2718.28, 4999.9])
@pytest.mark.parametrize('window', ['rectangular', 'hann', 'flattop'])
def test_spectrum_recovers_known_amplitudes_off_the_raw_bins(fm, window):
    # 0.1 s gives 10 Hz bins: none of these lines (except at 1000 Hz) is on a raw FFT bin
    x, parts = synthetic(fm)
    s = order_spectrum(x, DT, fm, 50, window, degree=7)
    assert s.span_s <= N_WINDOW * DT
    assert s.span_s * fm / 50 == pytest.approx(s.base_periods)      # whole revolutions
    for o, a in parts.items():
        assert s.amplitude_at(o) == pytest.approx(a, rel=2e-6, abs=1e-15)
    assert s.amplitude[0] == pytest.approx(2e-4, rel=1e-9)
    orders, amps = s.shaft_order_amplitudes()
    assert amps[np.argmin(abs(orders - 7))] == pytest.approx(5e-8, rel=2e-6)
    # everything else is leakage: far below the smallest line for the rectangular window
    if window == 'rectangular':
        mask = np.ones(len(s.amplitude), bool)
        mask[[0] + [s.bin_of(o) for o in parts]] = False
        assert s.amplitude[mask].max() < 1e-12


def test_default_degree_5_error_bound():
    # the default (cheaper) spline: within 1e-4 up to 3x mesh order at 5000 Hz
    x, parts = synthetic(4999.9)
    s = order_spectrum(x, DT, 4999.9, 50)
    for o, a in parts.items():
        assert s.amplitude_at(o) == pytest.approx(a, rel=1e-4)


def test_raw_window_would_leak():
    # the same signal without truncation to whole periods: the 1x line reads 10s of % low
    fm = 1234.5
    x, _ = synthetic(fm)
    raw = 2 * np.abs(np.fft.rfft(x - x.mean())) / len(x)
    f = np.fft.rfftfreq(len(x), DT)
    assert raw[np.argmin(abs(f - fm))] < 0.9e-6
    assert order_spectrum(x, DT, fm, 50).amplitude_at(1.0) == pytest.approx(1e-6, rel=1e-6)


def test_flattop_bounds_an_incommensurate_line():
    # a line that is no order at all (golden ratio times fm) is read within flat-top's scalloping
    fm = 1500.0
    t = np.arange(N_WINDOW) * DT
    f_line = fm * (1 + 5 ** 0.5) / 2
    x = 1e-6 * np.cos(2 * np.pi * f_line * t)
    s = order_spectrum(x, DT, fm, 50, 'flattop')
    k = int(round(f_line * s.span_s))
    assert s.amplitude[k - 4:k + 5].max() == pytest.approx(1e-6, rel=2e-3)


def test_linear_frf_predicts_mesh_order_one():
    # constant stiffness, teeth always in contact, driver ripple at order 50 = the mesh frequency:
    # the DTE at 1x follows from the linear FRF of gear_pair.linear_system
    values, fm = LINEAR
    model, rig, window, stats = settled(values, fm)
    assert stats.dte_min_m > model.half_backlash          # never leaves the drive flank
    v = model.values
    m, k, c = linear_system(v)
    w = 2 * np.pi * fm
    theta = v['excitation_amplitude'] / v['gear1_base_radius']
    force = np.array([m[0, 0] * theta * w * w, 0.0])     # the ripple torque's amplitude
    q = np.linalg.solve(k - w * w * m + 1j * w * c, force)
    dte_amp = abs(v['gear1_base_radius'] * q[0] - v['gear2_base_radius'] * q[1])
    s = order_spectrum(window, DT, fm, 50)
    assert s.amplitude_at(1.0) == pytest.approx(dte_amp, rel=1e-4)
    # and a direct least-squares fit of cos/sin at fm over the same whole periods agrees
    n = s.samples
    t = np.arange(len(window)) * DT
    use = t < s.span_s
    a = np.column_stack([np.ones(use.sum()), np.cos(w * t[use]), np.sin(w * t[use])])
    coef = np.linalg.lstsq(a, window[use], rcond=None)[0]
    assert math.hypot(coef[1], coef[2]) == pytest.approx(s.amplitude_at(1.0), rel=1e-5)
    assert n == math.ceil(s.span_s / DT - 1e-9)


# --- Poincare section and classification ---------------------------------------------------

def test_forcing_period_and_exact_strobe():
    assert forcing_period(GearPair.from_values({}), 2000.0) == pytest.approx(1 / 2000)
    exc = GearPair.from_values(dict(excitation='driver', excitation_order=1))
    assert forcing_period(exc, 2000.0) == pytest.approx(50 / 2000)
    exc10 = GearPair.from_values(dict(excitation='driver', excitation_order=10))
    assert forcing_period(exc10, 2000.0) == pytest.approx(5 / 2000)     # 50 / gcd(50, 10)
    n = steps_per_period(1 / 1500.0, DT)
    assert n == 67 and (1 / 1500.0) / n <= DT
    # the copy is aligned to forcing phase 0 and stays there after every period (mod 1 cycle)
    model = GearPair.from_values({})
    rig = Rig(model, 1500.0)
    rig.run(1234)
    y0, c0 = rig.y.copy(), rig.clock.copy()
    s = poincare_section(model, rig.y, rig.clock, 10)
    assert np.array_equal(rig.y, y0) and np.array_equal(rig.clock, c0)      # not mutated
    ph = s.clock_end[K.C_PHASE] % 1.0
    assert min(ph, 1 - ph) < 1e-11
    unaligned = poincare_section(model, rig.y, rig.clock, 10, align=False)
    ph = (unaligned.clock_end[K.C_PHASE] - c0[K.C_PHASE]) % 1.0
    assert min(ph, 1 - ph) < 1e-11


def test_period_one_in_the_linear_regime():
    model, rig, window, stats = settled({}, 2000.0)
    assert stats.separation_fraction == 0.0 and stats.dte_min_m > model.half_backlash
    out = analyse_point(model, rig.y, rig.clock, window)
    assert out['response_class'] == 'period-1' and out['poincare_period'] == 1
    assert math.isnan(out['lyapunov_exponent_per_s'])
    assert out['amp_mesh_order_0p5_m'] < 1e-15 < out['amp_mesh_order_1_m']
    # the linear forced case too
    model, rig, window, _ = settled(*LINEAR)
    assert analyse_point(model, rig.y, rig.clock, window)['response_class'] == 'period-1'


def independent_strobe(model, y, clock, period, count, steps=None):
    """DTE every ``period`` seconds straight from the kernel (step period/steps), for checks."""
    steps = steps or steps_per_period(period, DT)
    p = model.p.copy()
    p[K.P_DT] = period / steps
    y, clock = y.copy(), clock.copy()
    acc = np.zeros(K.A_SIZE)
    out = []
    for _ in range(count):
        K.advance(y, clock, p, steps, np.empty(0), acc)
        out.append(model.p[K.P_R1] * y[0] - model.p[K.P_R2] * y[1])
    return np.array(out)


def test_period_two_after_the_flip():
    # NC without excitation just past the principal parametric resonance's period doubling
    # (period-1 at 5200 Hz, period-2 at 5220 Hz)
    values, fm = PERIOD2
    below = settled(values, 5200.0)
    assert analyse_point(below[0], below[1].y, below[1].clock, below[2])['response_class'] \
        == 'period-1'
    # close to the flip the approach to the period-2 orbit is slow: settle 3 s (at 1 s the
    # 2T-strobe still drifts by 1 % of the orbit, though the section already reads period-2)
    model, rig, window, _ = settled(values, fm, settle=300_000)
    out = analyse_point(model, rig.y, rig.clock, window)
    assert out['response_class'] == 'period-2' and out['poincare_period'] == 2
    # independently: the T-strobe alternates between two points, the 2T-strobe is constant
    t = 1.0 / fm
    x1 = independent_strobe(model, rig.y, rig.clock, t, 80)[40:]
    x2 = independent_strobe(model, rig.y, rig.clock, 2 * t, 40)[20:]
    orbit = np.ptp(window)
    # (1e-5: the strobes' own step T/N differs from dt, a ~1e-7 change of the discrete orbit)
    assert np.ptp(x2) < 1e-5 * orbit
    assert abs(x1[1::2] - x1[0::2]).min() > 0.5 * orbit
    assert np.ptp(x1[0::2]) < 1e-5 * orbit and np.ptp(x1[1::2]) < 1e-5 * orbit
    # and the spectrum has a half-order line (none at all in a period-1 response)
    assert out['amp_mesh_order_0p5_m'] > 0.1 * out['amp_mesh_order_1_m']


def test_quasi_periodic_from_two_incommensurate_frequencies():
    fm = 2000.0
    golden = (1 + 5 ** 0.5) / 2
    k = np.arange(120)
    t = k / fm                              # strobed once per forcing period
    w1, w2 = 2 * np.pi * fm, 2 * np.pi * fm * golden
    x = 1e-6 * np.cos(w1 * t) + 4e-7 * np.cos(w2 * t + 0.3)
    v = -1e-6 * w1 * np.sin(w1 * t) - 4e-7 * w2 * np.sin(w2 * t + 0.3)
    pts = np.column_stack([x, v])
    assert classify_section(pts) == ('quasi-periodic', 0)
    assert classify_section(pts, lyapunov_per_period=0.0) == ('quasi-periodic', 0)
    # the same signal with a commensurate second frequency (3/2 fm) is period-2
    x = 1e-6 * np.cos(w1 * t) + 4e-7 * np.cos(1.5 * w1 * t + 0.3)
    v = -1e-6 * w1 * np.sin(w1 * t) - 4e-7 * 1.5 * w1 * np.sin(1.5 * w1 * t + 0.3)
    assert classify_section(np.column_stack([x, v])) == ('period-n', 2)


def logistic(r, n=160, x0=0.3, skip=500):
    x = x0
    for _ in range(skip):
        x = r * x * (1 - x)
    out = []
    for _ in range(n):
        x = r * x * (1 - x)
        out.append(x)
    return np.array(out)[:, None]


def test_classifier_on_the_logistic_map():
    # a known chaotic map (r = 4, exponent ln 2) and its period-doubling cascade
    assert classify_section(logistic(4.0))[0] == 'chaotic'
    assert classify_section(logistic(3.2)) == ('period-n', 2)
    assert classify_section(logistic(3.5)) == ('period-n', 4)
    assert classify_section(logistic(2.8)) == ('period-1', 1)


def test_chaotic_gear_rattle_has_a_converging_positive_exponent():
    values, fm = CHAOS
    model, rig, window, stats = settled(values, fm)
    assert stats.separation_fraction > 0.1            # the teeth rattle through the backlash
    out = analyse_point(model, rig.y, rig.clock, window)
    assert out['response_class'] == 'chaotic' and out['poincare_period'] == 0
    lam = out['lyapunov_exponent_per_s']
    assert lam > 0
    scale = poincare_section(model, rig.y, rig.clock, 32).orbit_scale()
    est = [largest_lyapunov(model, rig.y, rig.clock, p, scale).exponent_per_s
           for p in (200, 400, 800)]
    assert min(est) > 0.8 * max(est) > 0                   # converging as the window grows
    assert est[-1] * forcing_period(model, fm) > 0.2      # a clearly positive rate per period
    # a 100x larger perturbation measures the same (linearised) growth
    big = largest_lyapunov(model, rig.y, rig.clock, 400, scale, eps=1e-5).exponent_per_s
    assert big == pytest.approx(est[1], rel=0.02)


# --- the per-point entry point and the sweep --------------------------------------------

def test_analyse_point_keys_and_no_mutation():
    model, rig, window, _ = settled({}, 2000.0, settle=20_000)
    y0, c0, w0 = rig.y.copy(), rig.clock.copy(), window.copy()
    out = analyse_point(model, rig.y, rig.clock, window)
    assert set(out) == set(ANALYSIS_COLUMNS) | set(SIDE_KEYS)
    assert np.array_equal(rig.y, y0) and np.array_equal(rig.clock, c0)
    assert np.array_equal(window, w0)
    assert ANALYSIS_COLUMNS == ('amp_mesh_order_0p5_m', 'amp_mesh_order_1_m',
                                'amp_mesh_order_2_m', 'amp_mesh_order_3_m', 'response_class',
                                'poincare_period', 'lyapunov_exponent_per_s')


def test_excitation_cost_is_capped():
    # driver excitation at order 1: T is 50 mesh periods, 5000 steps at 1000 Hz
    settings = AnalysisSettings(max_section_steps=40_000)
    model, rig, window, _ = settled(dict(excitation='driver'), 1000.0, settle=10_000)
    out = analyse_point(model, rig.y, rig.clock, window, settings)
    assert out['poincare_periods_run'] == 8


@pytest.mark.parametrize('values', [{}, dict(clutch_config='CB', excitation='driver')])
def test_sweep_columns_byte_identical_with_analysis(values, tmp_path):
    spec = SweepSpec(dict(values), 1000.0, 5000.0, 1.5, 'updown', 20_000, 10_000)
    plain = run_sweep(spec)
    side = []
    rows = run_sweep(replace(spec, analysis=AnalysisSettings(max_section_steps=20_000)), side=side)
    assert len(rows) == len(plain) == len(side)
    write_csv(plain, tmp_path / 'plain.csv')
    write_csv(rows, tmp_path / 'analysed.csv')
    assert (tmp_path / 'plain.csv').read_bytes() == (tmp_path / 'analysed.csv').read_bytes()
    for a, b in zip(plain, rows):
        assert all(repr(a[k]) == repr(b[k]) for k in CSV_COLUMNS)
        assert list(b)[-len(ANALYSIS_COLUMNS):] == list(ANALYSIS_COLUMNS)


def test_side_file_round_trip_and_figures(tmp_path):
    from gear_rig_sim.response.figures import bifurcation_png, poincare_png, waterfall_png
    from gear_rig_sim.response.sidefile import read_side_file, write_side_file
    import matplotlib.image as mpimg
    spec = SweepSpec({}, 1000.0, 5000.0, 1.2, 'updown', 10_000, 10_000)
    settings = AnalysisSettings()
    side = []
    rows = run_sweep(replace(spec, analysis=settings), side=side)
    path = write_side_file(tmp_path / 'sweep.npz', rows, side, settings, 50, DT)
    sf = read_side_file(path)
    assert len(sf) == len(rows)
    for i in (0, len(rows) - 1):
        f, a = sf.spectrum(i)
        assert np.allclose(a, side[i]['spectrum_amplitude_m'], rtol=1e-6, atol=0)
        assert f[1] == pytest.approx(side[i]['spectrum_resolution_hz'])
        amp1 = a[int(round(rows[i]['mesh_frequency_hz'] / f[1]))]
        assert amp1 == pytest.approx(rows[i]['amp_mesh_order_1_m'], rel=1e-6)
        assert np.array_equal(sf.section(i)[0], side[i]['poincare_dte_m'])
    assert sf.settings['poincare_periods'] == settings.poincare_periods
    assert list(sf['response_class']) == [r['response_class'] for r in rows]
    for png in (waterfall_png(rows, sf, tmp_path / 'w.png'),
                poincare_png(None, sf, 3, tmp_path / 'p.png'),
                bifurcation_png(rows, sf, tmp_path / 'b.png')):
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        img = mpimg.imread(png)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
