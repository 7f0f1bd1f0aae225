"""The physics core against analytic limits, an independent reference and scipy's solver."""
import math

import numpy as np
import pytest

from gear_rig_sim.model import GearPair, ParameterError
from gear_rig_sim.model import kernel as K
from gear_rig_sim.model.gear_pair import stiffness_harmonics, stiffness_wave
from gear_rig_sim.model.metrics import from_accumulator, new_accumulator
from gear_rig_sim.model.gear_pair import validate
from gear_rig_sim.model.rig import Rig
from gear_rig_sim.sweep.runner import SweepSpec, run_sweep
from gear_rig_sim.sweep.grid import frequency_grid

from reference_model import Reference, dp5_step, dte_stats

LINEAR = dict(mesh_stiffness_harmonics=0, backlash=0.0)


def nc_natural_frequency(v):
    inv_me = v['gear1_base_radius'] ** 2 / (v['gear1_inertia'] + v['driver_inertia']) + \
        v['gear2_base_radius'] ** 2 / (v['gear2_inertia'] + v['load_inertia'])
    return math.sqrt(v['mesh_stiffness'] * inv_me) / (2 * math.pi)


def test_nc_natural_frequency_is_the_papers_2700_hz():
    g = GearPair.from_values()
    fn = nc_natural_frequency(g.values)
    assert fn == pytest.approx(2700, rel=0.02)          # "around 2700 Hz" (section 3)
    assert g.natural_frequencies()[-1] == pytest.approx(fn, rel=1e-9)
    assert g.natural_frequencies()[0] == pytest.approx(0.0, abs=1e-6)   # free rigid-body mode


def _free_vibration_peak(values, seconds=0.2):
    """Frequency (Hz) of the largest spectral peak of DTE above 1 kHz, after a velocity kick."""
    g = GearPair.from_values(values)
    rig = Rig(g, 1000.0)
    rig.y[3] += 0.05                                  # small kick: teeth and clutches stay engaged
    n = int(seconds / g.dt)
    dte = np.empty(n)
    acc = new_accumulator()
    K.init_accumulator(rig.y, rig.clock, g.p, acc)
    rig.run(n, dte_out=dte, acc=acc)
    st = from_accumulator(acc)
    assert st.separation_fraction == 0 and st.clutch_in_disengaged_fraction == 0
    x = (dte - dte.mean()) * np.hanning(n)
    spec = np.abs(np.fft.rfft(x))
    f = np.fft.rfftfreq(n, g.dt)
    sel = f > 1000
    i = np.argmax(spec * sel)
    # parabolic interpolation of the peak on a log spectrum
    a, b, c = np.log(spec[i - 1:i + 2])
    return f[i] + 0.5 * (a - c) / (a - 2 * b + c) * (f[1] - f[0])


@pytest.mark.parametrize('config', ['NC', 'CB'])
def test_simulated_free_vibration_matches_linear_eigenvalue(config):
    values = dict(LINEAR, clutch_config=config, mesh_damping_ratio=0.0, clutch_damping_ratio=0.0)
    g = GearPair.from_values(values)
    expected = g.natural_frequencies()[-1]
    if config == 'CB':
        # the clutches ground the gears: the mesh mode moves up towards
        # sqrt(k0 (r1^2/I1 + r2^2/I2))
        v = g.values
        bare = math.sqrt(v['mesh_stiffness']
                         * (v['gear1_base_radius'] ** 2 / v['gear1_inertia']
                            + v['gear2_base_radius'] ** 2 / v['gear2_inertia']))
        assert expected == pytest.approx(bare / (2 * math.pi), rel=0.01)
        assert expected > 1.3 * nc_natural_frequency(v)
    assert _free_vibration_peak(values) == pytest.approx(expected, rel=0.002)


def _linear_nc_response(values, f):
    """Analytic steady DTE amplitude of the linear NC pair under a driver torque ripple at f."""
    v = GearPair.from_values(values).values
    inv_me = v['gear1_base_radius'] ** 2 / (v['gear1_inertia'] + v['driver_inertia']) + \
        v['gear2_base_radius'] ** 2 / (v['gear2_inertia'] + v['load_inertia'])
    from gear_rig_sim.model.gear_pair import mesh_damping
    wn2 = v['mesh_stiffness'] * inv_me
    w = 2 * math.pi * f
    ce = mesh_damping(v) * inv_me
    return v['excitation_amplitude'] * w * w / math.hypot(wn2 - w * w, ce * w)


@pytest.mark.slow
def test_linear_forced_response_matches_analytic_frf_and_peak():
    # excitation order = teeth puts the excitation at the mesh frequency
    values = dict(LINEAR, excitation='driver', excitation_order=50, mesh_damping_ratio=0.05)
    fn = nc_natural_frequency(GearPair.from_values(values).values)
    for ratio in (0.5, 0.9, 1.0, 1.1, 2.0):
        f = ratio * fn
        rows = run_sweep(SweepSpec(values, f, f, 1.01, 'up', settle_steps=20000,
                                   average_steps=20000))
        simulated = rows[0]['dte_rms_m'] * math.sqrt(2)
        assert simulated == pytest.approx(_linear_nc_response(values, f), rel=0.01), ratio
    grid = fn * np.linspace(0.97, 1.03, 13)
    rms = [run_sweep(SweepSpec(values, f, f, 1.01, 'up', 20000, 10000))[0]['dte_rms_m']
           for f in grid]
    fine = np.linspace(grid[0], grid[-1], 2001)
    predicted_peak = fine[np.argmax([_linear_nc_response(values, f) for f in fine])]
    assert abs(grid[int(np.argmax(rms))] - predicted_peak) <= grid[1] - grid[0]


def test_static_deflection_under_input_torque():
    for config in ('NC', 'CB'):
        g = GearPair.from_values(mesh_stiffness_harmonics=0, clutch_config=config)
        rig = Rig(g, 1000.0)
        v = g.values
        r = v['gear1_base_radius']
        # start with the teeth just touching and no clutch wind-up, at rest
        rig.y[:] = 0.0
        rig.y[1] = -g.half_backlash / r
        rig.y[2] = rig.y[1]
        rig.run(300_000)
        st = rig.measure(10_000)
        assert st.dte_mean_m - g.half_backlash == pytest.approx(
            v['input_torque'] / (r * v['mesh_stiffness']), rel=1e-3)
        assert st.dte_rms_m < 1e-9
        if config == 'CB':
            theta_i = 0.0
            assert theta_i - rig.y[0] == pytest.approx(v['input_torque'] / v['clutch_stiffness'],
                                                       rel=1e-3)
            assert rig.y[1] - rig.y[2] == pytest.approx(v['input_torque'] / v['clutch_stiffness'],
                                                        rel=1e-3)


def _energy(g, y):
    v = g.values
    r1, r2 = v['gear1_base_radius'], v['gear2_base_radius']
    j1 = v['gear1_inertia'] + v['driver_inertia']
    j2 = v['gear2_inertia'] + v['load_inertia']
    beta = r1 * y[0] - r2 * y[1] - g.half_backlash
    assert beta > 0
    to = r2 / r1 * v['input_torque']
    return (0.5 * j1 * y[3] ** 2 + 0.5 * j2 * y[4] ** 2 + 0.5 * v['mesh_stiffness'] * beta ** 2
            - v['input_torque'] * y[0] + to * y[1])


@pytest.mark.parametrize('integrator,order', [('dp5', 5), ('rk4', 4)])
def test_energy_is_conserved_to_the_integrators_order(integrator, order):
    errors = []
    for dt in (2e-5, 1e-5):
        g = GearPair.from_values(mesh_stiffness_harmonics=0, mesh_damping_ratio=0.0,
                                 integrator=integrator, dt=dt)
        rig = Rig(g, 1000.0)
        rig.y[3] = 0.2                         # a kick that keeps the teeth in contact
        e0 = _energy(g, rig.y)
        vibration = 0.5 * (g.values['gear1_inertia'] + g.values['driver_inertia']) * 0.2 ** 2
        rig.run(int(round(0.02 / dt)))
        errors.append(abs(_energy(g, rig.y) - e0) / vibration)
    # error relative to the vibration energy, after 0.02 s (54 periods of the mesh mode)
    assert errors[1] < {'dp5': 1e-4, 'rk4': 1e-3}[integrator]
    assert errors[0] / errors[1] > 2 ** order * 0.7


def test_halving_dt_keeps_odte_per_step_and_rms():
    out = []
    for dt in (1e-5, 5e-6):
        scale = int(round(1e-5 / dt))
        rows = run_sweep(SweepSpec(dict(excitation='driver', dt=dt), 3500, 3500, 1.01, 'up',
                                   settle_steps=50_000 * scale, average_steps=10_000 * scale))
        out.append(rows[0])
    # ODTE is a per-step difference: it halves with dt; the RMS of DTE does not change
    assert out[1]['odte_m'] * 2 == pytest.approx(out[0]['odte_m'], rel=0.01)
    assert out[1]['dte_rms_m'] == pytest.approx(out[0]['dte_rms_m'], rel=0.005)


def test_backlash_and_clutch_edges():
    g = GearPair.from_values(clutch_config='CB', mesh_damping_in_backlash=False)
    b = g.half_backlash
    r = g.values['gear1_base_radius']
    out = np.zeros(K.O_SIZE)
    clock = g.new_clock(1000.0)

    def obs(dte, w1=0.0, q1=-0.001, qo_lag=0.001):
        y = np.zeros(6)
        y[0] = q1
        y[1] = (r * q1 - dte) / r
        y[2] = y[1] - qo_lag
        y[3] = w1
        K.observe(y, clock, g.p, out)
        return out.copy()

    inside = obs(0.5 * b, w1=1.0)
    assert inside[K.O_MESH_FORCE] == 0.0 and inside[K.O_CONTACT] == 0.0
    edge = obs(b * (1 - 1e-9))               # at the edge, up to the rounding of the state
    assert edge[K.O_MESH_FORCE] == 0.0 and edge[K.O_CONTACT] == 0.0
    back = obs(-b - 1e-6)
    assert back[K.O_CONTACT] == -1.0
    assert back[K.O_MESH_FORCE] == pytest.approx(-1e-6 * back[K.O_MESH_STIFFNESS])
    drive = obs(b + 2e-6)
    assert drive[K.O_CONTACT] == 1.0
    assert drive[K.O_MESH_FORCE] == pytest.approx(2e-6 * drive[K.O_MESH_STIFFNESS])
    # clutches: relative angle exactly zero and negative are disengaged with zero torque
    for q1 in (0.0, 1e-4):
        s = obs(b + 1e-6, q1=q1, w1=-5.0)
        assert s[K.O_CLUTCH_IN_ENGAGED] == 0.0 and s[K.O_CLUTCH_IN_TORQUE] == 0.0
    for lag in (0.0, -1e-4):
        s = obs(b + 1e-6, qo_lag=lag)
        assert s[K.O_CLUTCH_OUT_ENGAGED] == 0.0 and s[K.O_CLUTCH_OUT_TORQUE] == 0.0
    s = obs(b + 1e-6, q1=-0.01)
    assert s[K.O_CLUTCH_IN_TORQUE] == pytest.approx(0.01 * g.values['clutch_stiffness'])


def test_stiffness_series_is_the_rectangular_wave():
    v = GearPair.from_values(mesh_stiffness_harmonics=20).values
    kd, ks = stiffness_wave(v)
    assert 0.75 * kd + 0.25 * ks == pytest.approx(v['mesh_stiffness'])
    assert kd / ks == pytest.approx(2.0)
    kr, phi = stiffness_harmonics(v)
    # independent: Fourier coefficients of the wave by quadrature
    tau = (np.arange(200000) + 0.5) / 200000
    wave = np.where(tau < 0.75, kd, ks)
    for r in range(1, 6):
        a = 2 * np.mean(wave * np.cos(2 * np.pi * r * tau))
        b = 2 * np.mean(wave * np.sin(2 * np.pi * r * tau))
        assert kr[r - 1] == pytest.approx(math.hypot(a, b), rel=1e-6, abs=1e-3 * kd)
        if math.hypot(a, b) > 1e-3 * kd:
            assert math.cos(phi[r - 1] - math.atan2(b, a)) == pytest.approx(1.0, abs=1e-6)
    # the kernel's k(t) reproduces the wave away from its edges
    g = GearPair.from_values(mesh_stiffness_harmonics=20)
    assert K.mesh_stiffness(0.4, g.p) == pytest.approx(kd, rel=0.03)
    assert K.mesh_stiffness(0.9, g.p) == pytest.approx(ks, rel=0.05)


def _event_case():
    return dict(clutch_config='CB', excitation='both', excitation_amplitude=20e-6, backlash=20e-6)


def test_kernel_matches_plain_reference_through_disengage_and_contact_loss():
    values = _event_case()
    fm = 3000.0
    g = GearPair.from_values(values)
    rig = Rig(g, fm)
    rig.y[3] = 40.0          # gear 1 overruns the driver: both clutches slip, the teeth part
    ref = Reference(g.values, fm)
    y_ref = rig.y.copy()
    acc = new_accumulator()
    K.init_accumulator(rig.y, rig.clock, g.p, acc)
    n = 3000
    for i in range(n):
        rig.run(1, acc=acc)
        y_ref = dp5_step(ref.f, i * g.dt, y_ref, g.dt)
        assert ref.dte(y_ref) == pytest.approx(ref.dte(rig.y), rel=1e-7, abs=1e-13), i
    st = from_accumulator(acc)
    assert st.clutch_in_disengage_events >= 1 and st.clutch_out_disengage_events >= 1
    assert st.separation_fraction > 0 and st.backside_contact_fraction > 0
    np.testing.assert_allclose(rig.y, y_ref, rtol=1e-6, atol=1e-12)


@pytest.mark.slow
def test_kernel_odte_agrees_with_scipy_dop853():
    from scipy.integrate import solve_ivp
    values = dict(excitation='driver')
    fm = 3200.0
    g = GearPair.from_values(values)
    settle, average = 20_000, 5_000
    rows = run_sweep(SweepSpec(values, fm, fm, 1.01, 'up', settle, average))
    ref = Reference(g.values, fm)
    t_eval = np.arange(settle, settle + average + 1) * g.dt
    sol = solve_ivp(ref.f, (0.0, t_eval[-1]), g.static_equilibrium(), method='DOP853',
                    t_eval=t_eval, rtol=1e-11, atol=1e-14)
    assert sol.success
    dte = ref.r1 * sol.y[0] - ref.r2 * sol.y[1]
    s = dte_stats(dte[1:], dte[0], g.half_backlash)
    assert rows[0]['odte_m'] == pytest.approx(s['odte_m'], rel=1e-3)
    assert rows[0]['dte_rms_m'] == pytest.approx(s['dte_rms_m'], rel=1e-3)


def test_window_statistics_from_samples_equal_the_kernels():
    g = GearPair.from_values(_event_case())
    rig = Rig(g, 3000.0)
    rig.run(5000)
    before = g.values['gear1_base_radius'] * rig.y[0] - g.values['gear2_base_radius'] * rig.y[1]
    acc = new_accumulator()
    K.init_accumulator(rig.y, rig.clock, g.p, acc)
    dte = np.empty(4000)
    rig.run(4000, dte_out=dte, acc=acc)
    st = from_accumulator(acc).as_dict()
    for k, v in dte_stats(dte, before, g.half_backlash).items():
        assert st[k] == pytest.approx(v, rel=1e-9, abs=1e-18), k


@pytest.mark.parametrize('name,value', [
    ('mesh_stiffness', -1.0), ('mesh_stiffness', float('nan')), ('clutch_stiffness', -5.0),
    ('gear1_inertia', 0.0), ('load_inertia', -1e-3), ('clutch_config', 'XX'), ('dt', 1e-3),
    ('backlash', float('inf')), ('excitation', 'shaft'), ('gear1_teeth', 2.5),
    ('mesh_frequency', 'fast'), ('no_such_parameter', 1.0),
])
def test_invalid_parameters_name_the_parameter(name, value):
    with pytest.raises(ParameterError) as err:
        validate({name: value})
    assert err.value.name == name
    assert name in str(err.value)


def test_unstable_dt_is_refused_with_the_limit():
    with pytest.raises(ParameterError) as err:
        GearPair.from_values(dt=2e-4)
    assert err.value.name == 'dt' and 'needs dt <=' in err.value.reason
    GearPair.from_values(dt=5e-5)          # stable, if coarse


def test_sweep_grid_and_bad_grids():
    grid = frequency_grid(1000, 5000, 1.01)
    assert len(grid) == 162 and grid[-1] <= 5000 < grid[-1] * 1.01
    assert frequency_grid(2000, 2000, 1.01).tolist() == [2000.0]
    with pytest.raises(ParameterError) as err:
        frequency_grid(3000, 2000, 1.01)
    assert err.value.name == 'f_start'
    with pytest.raises(ParameterError) as err:
        frequency_grid(1000, 2000, 0.99)
    assert err.value.name == 'ratio'


def test_integer_accepted_for_float_parameter():
    assert validate({'clutch_stiffness': 20000})['clutch_stiffness'] == 20000.0
