"""
Periodic orbits, Floquet multipliers and continuation (gear_rig_sim.orbits).

Each is checked against physics or an independent method: linear modes, the sweeps, a long
integration, scipy.
"""
import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gear_rig_sim.cli.continuation import main as cli_main
from gear_rig_sim.model import kernel as K
from gear_rig_sim.sweep.summary import branch, find_jumps
from gear_rig_sim.model.gear_pair import GearPair, linear_system, mesh_damping
from gear_rig_sim.model.rig import Rig
from gear_rig_sim.sweep.results import write_csv
from gear_rig_sim.sweep.runner import SweepSpec, run_sweep
from gear_rig_sim.orbits import ContinuationSettings, branch_series, continue_branch
from gear_rig_sim.orbits.flow import FlowMap, forcing_period
from gear_rig_sim.orbits.floquet import eigenvector
from gear_rig_sim.orbits.shooting import find_orbit, odte_at


def _flow(values, steps=128, parameter='mesh_frequency', phase=0.0, n=1):
    model = GearPair.from_values(values)
    from gear_rig_sim.orbits.flow import forcing_mesh_cycles
    return model, FlowMap(model.values, parameter, steps * forcing_mesh_cycles(model.values), n,
                          phase)


@pytest.fixture(scope='module')
def nc_branch():
    """NC without excitation at the defaults, 1000-5000 Hz (the benchmark's branch)."""
    return continue_branch({}, ContinuationSettings(start=1000.0, stop=5000.0))


# --- linear check ---

@pytest.mark.parametrize('config,fm', [('NC', 2000.0), ('CB', 2500.0)])
def test_linear_multipliers_are_exp_lambda_t(config, fm):
    """
    Constant stiffness, teeth in contact: multipliers = exp(λT) of linear_system's modes.

    128 steps per mesh period (T/N = 3.9e-6 s at 2000 Hz, 3.1e-6 s at 2500 Hz): DP5's error
    on the multipliers is then ~1e-9, well inside 1e-6.
    """
    v = {'mesh_stiffness_harmonics': 0, 'clutch_config': config, 'mesh_frequency': fm}
    model, flow = _flow(v, 128)
    orbit = find_orbit(flow, flow.chart.reduce(model.static_equilibrium()), fm)
    assert orbit.stats.separation_fraction == 0.0 and orbit.stats.dte_min_m > model.half_backlash
    m, k, c = linear_system(model.values)
    n = len(m)
    a = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-np.linalg.solve(m, k), -np.linalg.solve(m, c)]])
    lam = np.linalg.eigvals(a)
    lam = lam[np.abs(lam) > 1e-6 * np.abs(lam).max()]          # the free rotation's zeros
    expected = np.exp(lam / fm)
    assert len(expected) == len(orbit.multipliers) == flow.chart.dim
    for mu in orbit.multipliers:
        err = np.min(np.abs(expected - mu)) / abs(mu)
        assert err < 1e-6, (mu, expected)
    if config == 'NC':
        assert orbit.free_rotation_multiplier == pytest.approx(1.0, abs=1e-9)
    else:
        assert orbit.free_rotation_multiplier is None


# --- agreement with the sweeps ---

@pytest.mark.parametrize('fm', [1500.0, 2500.0])
def test_orbit_from_a_settled_sweep_point_matches_its_odte(fm):
    """Lower branch (1500 Hz, contact kept) and upper (2500 Hz, 40 % separation)."""
    model = GearPair.from_values({})
    rig = Rig(model, fm)
    rig.run(100_000)
    stats = rig.measure(10_000)
    phase = float(rig.clock[K.C_PHASE])
    odte = []
    for steps in (96, 128, 256):                  # and it must not depend on T/N
        _, flow = _flow({}, steps, phase=phase)
        orbit = find_orbit(flow, flow.state_on_section(rig.y, phase), fm)
        assert orbit.stable and orbit.max_abs_multiplier < 1.0
        assert orbit.stats.odte_m == pytest.approx(stats.odte_m, rel=0.01)
        assert orbit.stats.dte_rms_m == pytest.approx(stats.dte_rms_m, rel=0.01)
        odte.append(orbit.stats.odte_m)
    assert max(odte) / min(odte) - 1 < 1e-3


def test_odte_is_eq8_at_the_sweep_dt():
    """FFT evaluation against a direct average of (x(t+dt) - x(t))² of a known signal."""
    T, dt = 1 / 2300.0, 1e-5
    t = np.arange(512) * T / 512
    x = 1e-6 * np.sin(2 * np.pi * t / T) + 3e-7 * np.cos(6 * np.pi * t / T + 0.3)
    tt = np.linspace(0, T, 20001)[:-1]

    def f(s):
        return 1e-6 * np.sin(2 * np.pi * s / T) + 3e-7 * np.cos(6 * np.pi * s / T + 0.3)
    direct = math.sqrt(np.mean((f(tt + dt) - f(tt)) ** 2))
    assert odte_at(x, T, dt) == pytest.approx(direct, rel=1e-9)


# --- folds against the sweep's jumps ---

@pytest.mark.slow
def test_folds_lie_in_the_jump_intervals_of_the_default_sweep(nc_branch):
    """
    Check that the folds lie in the jump intervals of the default sweep.

    The up sweep from 1000 Hz carries its history up to 2300 Hz; above the upper fold
    the upper branch is the only attractor, so turning back there reproduces the full down
    sweep's history below 2300 Hz. The grid is the default's (1000 * 1.01^n).
    """
    rows = run_sweep(SweepSpec(f_start=1000.0, f_stop=2300.0, ratio=1.01, direction='updown'))
    up = [j for j in find_jumps(*branch(rows, 'up')) if j['kind'] == 'up']
    down = [j for j in find_jumps(*branch(rows, 'down')) if j['kind'] == 'down']
    assert up and down
    j_up = max(up, key=lambda j: j['from_hz'])          # the primary loop's jumps
    j_down = min(down, key=lambda j: j['to_hz'])
    folds = [s['mesh_frequency_hz'] for s in nc_branch.special_points if s['kind'] == 'fold']
    grid = 0.01

    def inside(lo, hi):
        a, b = min(lo, hi), max(lo, hi)
        return [f for f in folds if a / (1 + grid) <= f <= b * (1 + grid)]
    assert inside(j_up['from_hz'], j_up['to_hz']), (j_up, folds)
    assert inside(j_down['from_hz'], j_down['to_hz']), (j_down, folds)
    for s in nc_branch.special_points:
        if s['kind'] == 'fold':
            re = [m[0] for m in s['multipliers'] if abs(m[1]) < 1e-12]
            assert min(abs(np.array(re) - 1.0)) < 1e-3      # a real multiplier at +1
    # the lower branch grazes +b shortly before the upper fold (the rig's notes)
    g = [s for s in nc_branch.special_points
         if s['kind'] == 'grazing' and s['shortly_before_fold']]
    assert g and g[0]['edge'] == '+b' and abs(g[0]['dte_min_m'] - 2e-4) < 1e-12
    assert nc_branch.stop_reason.startswith('parameter_bound')


def test_unstable_orbit_between_the_folds_connects_the_stable_branches(nc_branch):
    fm = 1800.0
    rows = nc_branch.rows
    # the three orbits at fm: nearest rows of each stability/branch part, re-solved at fm
    parts = {}
    for i in range(1, len(rows)):
        a, b = rows[i - 1], rows[i]
        if (a['mesh_frequency_hz'] - fm) * (b['mesh_frequency_hz'] - fm) <= 0:
            key = ('stable' if a['stable'] else 'unstable', len(parts))
            parts[key] = a
    assert len(parts) == 3
    model, flow = _flow({})
    orbits = [find_orbit(flow, np.array([r['state_dte'], r['state_dte_rate']]), fm)
              for r in sorted(parts.values(), key=lambda r: r['odte_m'])]
    low, mid, high = orbits
    assert low.stable and high.stable and not mid.stable
    real_big = [m for m in mid.multipliers if abs(m.imag) < 1e-12 and m.real > 1.0]
    assert len(real_big) == 1
    mu, v = eigenvector(mid.monodromy, real_big[0])
    ends = []
    for sign in (1.0, -1.0):
        z = mid.z + sign * 10.0 * v / np.max(np.abs(v / flow.chart.fd_scale))  # 10 FD steps
        z = flow.flow(z, fm, periods=400).z
        rec = flow.flow(z, fm, record=True)
        ends.append(odte_at(rec.dte, flow.period(fm), model.dt))
    assert sorted(ends)[0] < mid.stats.odte_m < sorted(ends)[1]
    assert sorted(ends)[0] == pytest.approx(low.stats.odte_m, rel=1e-3)
    assert sorted(ends)[1] == pytest.approx(high.stats.odte_m, rel=1e-3)


# --- non-smooth mesh force ---

def test_fd_multipliers_match_the_decay_of_a_perturbation_with_contact_loss():
    """
    Check that the FD multipliers match the decay of a perturbation, with contact loss.

    Upper branch at 2500 Hz, teeth apart ~40 % of the time, so the mesh force has a kink at
    each edge. A small perturbation, integrated by the kernel over 25 periods, decays at the
    FD multipliers' modulus. (The case with mesh_damping_in_backlash false is a limit: see
    docs/orbits.md, "Force jumps".)
    """
    model = GearPair.from_values({})
    rig = Rig(model, 2500.0)
    rig.run(100_000)
    phase = float(rig.clock[K.C_PHASE])
    _, flow = _flow({}, phase=phase)
    orbit = find_orbit(flow, flow.state_on_section(rig.y, phase), 2500.0, tol=1e-3)
    assert orbit.stats.separation_fraction > 0.2
    h = flow.chart.fd_scale
    for d0 in (np.array([1e-8, 0.0]), np.array([0.0, 1e-4])):     # 100 FD steps
        z = orbit.z + d0
        norms = [np.linalg.norm(d0 / h)]
        for _ in range(25):
            z = flow.flow(z, 2500.0).z
            norms.append(np.linalg.norm((z - orbit.z) / h))
        rate = math.exp(np.polyfit(np.arange(26), np.log(norms), 1)[0])
        assert rate == pytest.approx(orbit.max_abs_multiplier, rel=0.03)


# --- period doubling ---

PD_CASE = {'mesh_damping_ratio': 0.02}


def _mathieu_monodromy(values, fm):
    """
    Return the monodromy matrix of the linear Mathieu-Hill equation, computed independently.

    Independent: the linear Mathieu-Hill equation of the DTE with the teeth in contact,
    δx'' = -(r1²/J1 + r2²/J2)(c δx' + k(t) δx), integrated by scipy's DOP853.
    """
    model = GearPair.from_values(values)
    p = model.p
    inv_m = p[K.P_R1] ** 2 / p[K.P_J1] + p[K.P_R2] ** 2 / p[K.P_J2]
    c = mesh_damping(model.values)

    def rhs(t, y):
        k = K.mesh_stiffness(fm * t, p)
        return [y[1], -inv_m * (c * y[1] + k * y[0])]
    cols = [solve_ivp(rhs, (0, 1 / fm), e, method='DOP853', rtol=1e-11, atol=1e-14).y[:, -1]
            for e in ([1.0, 0.0], [0.0, 1.0])]
    return np.column_stack(cols)


def test_period_doubling_and_the_doubled_branch():
    """NC, mesh damping ratio 0.02, no excitation: the primary parametric tongue at fm ≈ 2fn."""
    r = continue_branch(PD_CASE, ContinuationSettings(start=4900.0, stop=5300.0,
                                                      max_points=400))
    pds = [s for s in r.special_points if s['kind'] == 'period_doubling' and s['branch'] == 0]
    assert len(pds) == 1
    pd = pds[0]
    f_pd = pd['mesh_frequency_hz']
    mus = np.array([complex(*m) for m in pd['multipliers']])
    assert np.min(np.abs(mus + 1.0)) < 1e-4
    # scipy's monodromy of the linear Mathieu-Hill equation has -1 at the same frequency
    ind = np.linalg.eigvals(_mathieu_monodromy(PD_CASE, f_pd))
    assert np.min(np.abs(ind + 1.0)) < 2e-3
    # the switched branch is period 2T: a fixed point of the 2T map, not of the T map
    b1 = [row for row in r.rows if row['branch'] == 1]
    assert b1 and all(row['period_multiple'] == 2 for row in b1)
    _, flow1 = _flow(PD_CASE)
    flow2 = flow1.with_period_multiple(2)
    row = min(b1, key=lambda q: abs(q['mesh_frequency_hz'] - 5050.0))
    z = np.array([row['state_dte'], row['state_dte_rate']])
    f = row['mesh_frequency_hz']
    h = flow1.chart.fd_scale
    assert np.max(np.abs(flow2.flow(z, f).z - z) / h) < 1e-1
    assert np.max(np.abs(flow1.flow(z, f).z - z) / h) > 1e3
    assert row['separation_fraction'] > 0                   # it lives with contact loss
    # at its root the doubled orbit's multipliers are the squares of the period-1 ones
    first = b1[0]
    m2 = np.sort([first['multiplier_1_re'], first['multiplier_2_re']])
    assert m2 == pytest.approx(np.sort((mus ** 2).real), abs=1e-3)


def test_forcing_period_with_excitation():
    v = GearPair.from_values({'excitation': 'driver'}).values
    assert forcing_period(v, 2000.0) == pytest.approx(50 / 2000.0)
    assert forcing_period({**v, 'excitation_order': 5}, 2000.0) == pytest.approx(10 / 2000.0)
    assert forcing_period({**v, 'excitation': 'none'}, 2000.0) == pytest.approx(1 / 2000.0)
    model, flow = _flow({'excitation': 'driver', 'excitation_amplitude': 3e-5,
                         'mesh_frequency': 1500.0}, 32)
    orbit = find_orbit(flow, flow.chart.reduce(model.static_equilibrium()), 1500.0)
    h = flow.chart.fd_scale
    one_mesh = FlowMap(model.values, 'mesh_frequency', 32, 1)
    one_mesh.mesh_cycles = 1                     # the map over 1/fm only
    # 100x the Newton tolerance: the excitation makes 1/fm no period
    assert np.max(np.abs(one_mesh.flow(orbit.z, 1500.0).z - orbit.z) / h) > 1.0


# --- force jumps: saltation through wide finite differences ---

def test_wide_fd_multipliers_carry_the_saltation_of_a_jumping_force():
    """
    Check that wide-step FD multipliers carry the saltation of a jumping force.

    mesh_damping_in_backlash false at 2500 Hz (teeth apart 40 % of the time): the damping
    force jumps by c·ẋ at each edge. At 8192 steps per period the fixed-step map is a fine
    staircase (pieces of ~1e-9 m, jumps of ~4e-6 m/s). An FD step of 1e3-3e3 default steps
    spans hundreds of pieces, and its multipliers agree with the monodromy fitted to the decay
    of small perturbations over many periods (least squares δ_{k+1} = A δ_k, independent of
    the FD step) and with each other. The default step (×1) stays inside one piece and gives
    the product of the per-step Jacobians, without the saltation term: its trace is off by
    0.016. (|μ| differs less, 0.817 against 0.816: for a complex pair |μ|² = det M, and the
    saltation matrices of a jump in damping force have det 1.)
    """
    from gear_rig_sim.orbits.floquet import monodromy, multipliers
    fm, n = 2500.0, 8192
    model = GearPair.from_values({'mesh_damping_in_backlash': False})
    coarse = FlowMap(model.values, 'mesh_frequency', 512, 1)
    z = coarse.flow(coarse.chart.reduce(model.static_equilibrium()), fm, periods=3000).z
    flow = FlowMap(model.values, 'mesh_frequency', n, 1)
    z = flow.flow(z, fm, periods=200).z
    rec = flow.flow(z, fm, record=True)
    assert rec.acc[K.A_SEPARATED] / n > 0.3
    h = flow.chart.fd_scale
    assert np.max(np.abs(rec.z - z) / h) < 10        # settled to within a few FD steps
    x, y = [], []
    for d0 in ([3e-7, 0.0], [0.0, 3e-3], [-3e-7, 0.0], [0.0, -3e-3]):
        zz, prev = z + np.array(d0), np.array(d0) / h
        for _ in range(12):
            zz = flow.flow(zz, fm).z
            cur = (zz - z) / h
            if np.linalg.norm(cur) > 300:             # well above the staircase
                x.append(prev)
                y.append(cur)
            prev = cur
    fit = np.linalg.eigvals(np.array(y).T @ np.linalg.pinv(np.array(x).T))
    assert len(x) > 30 and abs(fit[0].imag) > 0.5     # a complex pair
    fit = fit[np.argmax(fit.imag)]
    mus = {}
    for fac in (1.0, 1e3, 3e3):
        wide = FlowMap(model.values, 'mesh_frequency', n, 1, fd_factor=fac)
        mu = multipliers(monodromy(wide, z, fm, record=False).monodromy)
        mus[fac] = mu[np.argmax(mu.imag)]
    for fac in (1e3, 3e3):
        assert abs(mus[fac] - fit) < 3e-3, (fac, mus[fac], fit)
        assert abs(abs(mus[fac]) - abs(fit)) < 1.5e-3
    assert abs(mus[1e3] - mus[3e3]) < 1e-3
    assert abs(mus[1.0].real - fit.real) > 5e-3       # no saltation in a one-piece difference


# --- Neimark-Sacker ---

def _hill_monodromy(values, fm):
    """
    Return the multipliers of the linear Hill equation, computed independently.

    Independent: the linear Hill equation M q'' + C q' + K(k(t)) q = 0 with the teeth in
    contact and the clutches engaged (linear_system's matrices, k(t) the kernel's Fourier
    stiffness), over one mesh period with scipy's DOP853.
    """
    model = GearPair.from_values(values)
    m, k0, c = linear_system(model.values, 0.0)
    g = linear_system(model.values, 1.0)[1] - k0
    n = len(m)
    mi = np.linalg.inv(m)

    def rhs(t, y):
        kt = k0 + K.mesh_stiffness(fm * t, model.p) * g
        return np.r_[y[n:], -mi @ (kt @ y[:n] + c @ y[n:])]
    cols = [solve_ivp(rhs, (0, 1 / fm), e, method='DOP853', rtol=1e-11, atol=1e-14).y[:, -1]
            for e in np.eye(2 * n)]
    return np.linalg.eigvals(np.column_stack(cols))


NS_CASE = {'clutch_config': 'CB', 'clutch_stiffness': 1.5e5, 'mesh_damping_ratio': 0.005,
           'clutch_damping_ratio': 0.001}


def test_neimark_sacker_of_a_combination_resonance_in_cb():
    """
    Check a Neimark-Sacker bifurcation of a combination resonance in CB.

    CB, a stiff clutch (1.5e5 N m/rad) and light damping, no excitation: a complex pair
    of the period-1 orbit leaves the unit circle at 4227.8 Hz (arg μ ≈ 31.5°) while the teeth
    stay in contact, so the linear Hill equation (scipy) confirms it independently.
    """
    r = continue_branch(NS_CASE, ContinuationSettings(start=4215.0, stop=4240.0,
                                                      branch_switching=False))
    assert r.stop_reason.startswith('parameter_bound')
    ns = [s for s in r.special_points if s['kind'] == 'neimark_sacker']
    assert len(ns) == 1, r.special_points
    f_ns = ns[0]['mesh_frequency_hz']
    assert 4226 < f_ns < 4230
    mus = np.array([complex(*m) for m in ns[0]['multipliers']])
    pair = mus[np.abs(np.abs(mus) - 1) < 1e-4]
    assert len(pair) == 2 and abs(pair[0].imag) > 0.3
    assert all(row['separation_fraction'] == 0.0 for row in r.rows)
    before = [row for row in r.rows if row['mesh_frequency_hz'] < f_ns - 1]
    after = [row for row in r.rows if row['mesh_frequency_hz'] > f_ns + 1]
    assert all(row['stable'] for row in before) and not any(row['stable'] for row in after)
    ind = _hill_monodromy(NS_CASE, f_ns)
    on = ind[np.abs(ind.imag) > 0.3]
    assert np.min(np.abs(np.abs(on) - 1.0)) < 2e-5
    assert np.min(np.abs(on - pair[0])) < 1e-3 or np.min(np.abs(on - pair[1])) < 1e-3
    assert np.max(np.abs(_hill_monodromy(NS_CASE, f_ns - 5))) < 1.0 < np.max(np.abs(
        _hill_monodromy(NS_CASE, f_ns + 5)))


# --- excitation: multiple shooting through the folds ---

@pytest.mark.slow
def test_driver_excited_branch_passes_both_folds_of_the_secondary_resonance():
    """
    Check that the driver-excited branch passes both folds of the secondary resonance.

    NC, driver excitation (T = 50/fm), 1000-1300 Hz: up the lower branch, round the fold
    near 1153 Hz, back along the unstable middle branch, round the fold near 1022 Hz and up
    the upper branch to the bound. Checked against a settled Rig run (the sweep's kernel at
    its dt, not the flow map) and against single shooting of the 50T map.
    """
    r = continue_branch({'excitation': 'driver'},
                        ContinuationSettings(start=1000.0, stop=1300.0, max_parameter_step=0.02))
    assert r.stop_reason.startswith('parameter_bound: reached stop')
    assert r.branches[0]['shooting_segments'] == 50
    folds = sorted(s['mesh_frequency_hz'] for s in r.special_points if s['kind'] == 'fold')
    assert len(folds) == 2 and 1021 < folds[0] < 1024 and 1151 < folds[1] < 1154, folds
    for s in r.special_points:
        if s['kind'] == 'fold':
            mus = np.array([complex(*m) for m in s['multipliers']])
            assert np.min(np.abs(mus - 1.0)) < 1e-3
    # three orbits at 1100 Hz: stable, unstable (a real multiplier far above 1), stable
    fm = 1100.0
    rows = r.rows
    at = []
    for a, b in zip(rows, rows[1:]):
        if (a['mesh_frequency_hz'] - fm) * (b['mesh_frequency_hz'] - fm) <= 0:
            u = (fm - a['mesh_frequency_hz']) / (b['mesh_frequency_hz'] - a['mesh_frequency_hz'])
            at.append((a['odte_m'] + u * (b['odte_m'] - a['odte_m']), a, b))
    assert [x[1]['stable'] & x[2]['stable'] for x in sorted(at, key=lambda q: q[0])] == [1, 0, 1]
    mid = sorted(at, key=lambda q: q[0])[1][1]
    assert mid['max_abs_multiplier'] > 1e3 and abs(mid['multiplier_1_im']) == 0.0
    model = GearPair.from_values({'excitation': 'driver'})
    rig = Rig(model, fm)
    rig.run(200_000)
    stats = rig.measure(20_000)
    assert min(x[0] for x in at) == pytest.approx(stats.odte_m, rel=1e-3)
    # a stable row's state is a fixed point of the single 50T map as well
    _, flow = _flow({'excitation': 'driver'})
    row = min((q for q in rows if q['stable']), key=lambda q: abs(q['mesh_frequency_hz'] - fm))
    z = np.array([row['state_dte'], row['state_dte_rate']])
    assert np.max(np.abs(flow.flow(z, row['mesh_frequency_hz']).z - z)
                  / flow.chart.fd_scale) < 0.1


def test_multipliers_of_a_product_keep_their_dynamic_range():
    """
    Check that the multipliers of a product keep their dynamic range.

    Periodic QR against eigvals where eigvals is accurate, and where it is not: 50 factors
    with multipliers 2.619 and -0.0191 each, so the product's are 8e20 and 1.1e-86 (their
    product is det(A)^50).
    """
    from gear_rig_sim.orbits.floquet import product_multipliers
    rng = np.random.default_rng(1)
    for d in (2, 4, 6):
        js = [0.8 * rng.normal(size=(d, d)) for _ in range(8)]
        m = np.linalg.multi_dot(js[::-1])
        assert np.allclose(np.sort_complex(product_multipliers(js)),
                           np.sort_complex(np.linalg.eigvals(m)), rtol=1e-8, atol=1e-12)
    a = np.array([[2.5, 1.0], [0.3, 0.1]])
    lam = np.linalg.eigvals(a)
    mu = product_multipliers([a] * 50)
    assert mu[0].real == pytest.approx(max(lam) ** 50, rel=1e-9)
    assert mu[1].real == pytest.approx(min(lam) ** 50, rel=1e-6)
    assert np.prod(mu).real == pytest.approx(np.linalg.det(a) ** 50, rel=1e-6)


# --- bad input and the CLI ---

@pytest.mark.parametrize('args,name', [
    (['--parameter', 'excitation', '--start', '1', '--stop', '2'], 'excitation'),
    (['--parameter', 'mesh_damping_in_backlash', '--start', '0', '--stop', '1'],
     'mesh_damping_in_backlash'),
    (['--parameter', 'gear1_teeth', '--start', '40', '--stop', '60'], 'gear1_teeth'),
    (['--parameter', 'dt', '--start', '1e-6', '--stop', '1e-5'], 'dt'),
    (['--parameter', 'no_such', '--start', '1', '--stop', '2'], 'no_such'),
    (['--f-start', '3000', '--f-stop', '2000'], 'start'),
    (['--parameter', 'backlash', '--start', '4e-4', '--stop', '1e-4'], 'start'),
    (['--parameter', 'backlash', '--start', '1e-4'], 'stop'),
    (['--set', 'no_such=1'], 'no_such'),
    (['--max-points', 'many'], 'max_points'),
    (['--out', '/nonexistent-dir/x.csv'], 'out'),
    (['--sweep-csv', '/nonexistent-dir/s.csv'], 'sweep-csv'),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, name):
    out = ['--out', str(tmp_path / 'o.csv')] if '--out' not in args else []
    assert cli_main(args + out) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith(f'continuation: error: {name}: ')
    assert list(tmp_path.iterdir()) == []


def test_newton_that_cannot_converge_gives_a_stop_reason():
    y0 = GearPair.from_values({}).static_equilibrium()
    y0[3] += 5.0                     # 0.35 m/s of DTE rate: far outside Newton's reach
    r = continue_branch({}, ContinuationSettings(start=2000.0, stop=2100.0, newton_max_iter=1),
                        initial_state=y0)
    assert r.rows == [] and r.stop_reason.startswith('newton_failed')
    assert r.fault is None


def test_cli_end_to_end(tmp_path, capsys):
    sweep = run_sweep(SweepSpec(f_start=2150.0, f_stop=2300.0, ratio=1.02, direction='updown',
                                settle_steps=20_000, average_steps=5_000))
    write_csv(sweep, tmp_path / 'sweep.csv')
    out = tmp_path / 'branch.csv'
    rc = cli_main(['--f-start', '2150', '--f-stop', '2300', '--out', str(out),
                   '--sweep-csv', str(tmp_path / 'sweep.csv')])
    assert rc == 0, capsys.readouterr().err
    rows = read_csv_rows(out)
    cols = list(rows[0])
    for c in ('mesh_frequency_hz', 'odte_m', 'dte_rms_m', 'dte_min_m', 'dte_max_m',
              'separation_fraction', 'backside_contact_fraction', 'clutch_in_disengaged_fraction',
              'clutch_out_disengaged_fraction', 'max_abs_multiplier', 'stable', 'period_multiple',
              'multiplier_1_re', 'multiplier_1_im', 'multiplier_2_re', 'multiplier_2_im',
              'free_rotation_multiplier', 'branch'):
        assert c in cols
    assert 'multiplier_3_re' not in cols
    assert {r['stable'] for r in rows} == {'0', '1'}
    doc = json.loads(out.with_suffix('.json').read_text())
    kinds = [s['kind'] for s in doc['special_points']]
    assert 'fold' in kinds and 'grazing' in kinds
    fold = next(s for s in doc['special_points'] if s['kind'] == 'fold')
    assert 2217 < fold['mesh_frequency_hz'] < 2240 and len(fold['multipliers']) == 2
    graze = next(s for s in doc['special_points'] if s['kind'] == 'grazing')
    assert graze['edge'] == '+b'
    assert doc['stop_reason'].startswith('parameter_bound')
    assert out.with_suffix('.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    # the Rerun hook
    x, y, st = branch_series([{k: float(v) for k, v in r.items()} for r in rows])
    assert len(x) == len(rows) and st.dtype == bool and y[0] > 0


def _rrd_instances(path):
    """Entity -> (static rows, instances of its positions/strips/scalars) of an .rrd."""
    from rerun.chunk import RrdReader
    out = {}
    for chunk in RrdReader(path).stream().to_chunks():
        rb = chunk.to_record_batch()
        n = 0
        for name in rb.schema.names:
            if name.endswith(('Points2D:positions', 'LineStrips2D:strips')):
                n += sum(len(x) for x in rb.column(name).to_pylist() if x is not None)
            elif name.endswith('Scalars:scalars'):
                n += chunk.num_rows
        if n:
            out[chunk.entity_path] = out.get(chunk.entity_path, 0) + n
    return out


@pytest.mark.slow
def test_cli_rrd_logs_the_branch_with_stability_beside_a_sweep(tmp_path, capsys):
    """
    Check that --rrd logs the branch with its stability beside a sweep.

    --rrd: read back with rerun's RrdReader. The stable and unstable points together are
    the CSV's rows, each special point of the JSON is there with its label, and so is every
    sweep point; the blueprint is in the file.
    """
    import csv as _csv
    from rerun.chunk import RrdReader
    from gear_rig_sim.sweep.results import CSV_COLUMNS
    sweep = tmp_path / 'sweep.csv'
    pts = [('up', f, 3e-7) for f in (2150.0, 2200.0, 2250.0)] + [
        ('down', 2300.0, 9e-7), ('down', 2200.0, 1e-6)]
    with open(sweep, 'w', newline='') as fh:
        w = _csv.DictWriter(fh, fieldnames=CSV_COLUMNS, restval='0')
        w.writeheader()
        for i, (d, f, o) in enumerate(pts):
            w.writerow({'direction': d, 'point': i, 'mesh_frequency_hz': f, 'odte_m': o,
                        'status': 'ok'})
    out, rrd = tmp_path / 'b.csv', tmp_path / 'b.rrd'
    assert cli_main(['--f-start', '2150', '--f-stop', '2300', '--out', str(out),
                     '--sweep-csv', str(sweep), '--rrd', str(rrd)]) == 0
    assert 'Rerun recording' in capsys.readouterr().err
    rows = read_csv_rows(out)
    doc = json.loads(out.with_suffix('.json').read_text())
    got = _rrd_instances(rrd)
    n_st = sum(r['stable'] == '1' for r in rows)
    assert n_st and n_st < len(rows)
    assert got['/branch/plot/b0/points_stable'] == n_st
    assert got['/branch/plot/b0/points_unstable'] == len(rows) - n_st
    assert got['/branch/plot/b0/stable'] >= 1 and got['/branch/plot/b0/unstable'] >= 1
    assert got['/branch/plot/special'] == len(doc['special_points']) > 0
    assert got['/branch/plot/sweep_up'] == 3 and got['/branch/plot/sweep_down'] == 2
    assert got['/branch/series/odte/b0'] == got['/branch/series/max_abs_multiplier/b0'] \
        == len(rows)
    reader = RrdReader(rrd)
    assert reader.blueprints(), 'no blueprint in the .rrd'
    labels = []
    for chunk in reader.stream().to_chunks():
        if chunk.entity_path == '/branch/plot/special':
            labels += chunk.to_record_batch().column('Points2D:labels').to_pylist()[0]
    assert any(lab.startswith('fold') for lab in labels)
    # bad --rrd: exit 2, one line, nothing written
    bad = tmp_path / 'bad'
    bad.mkdir()
    assert cli_main(['--out', str(bad / 'x.csv'), '--rrd', str(bad / 'x.txt')]) == 2
    assert capsys.readouterr().err.startswith('continuation: error: rrd: ')
    assert list(bad.iterdir()) == []


def read_csv_rows(path):
    import csv
    with open(path, newline='') as fh:
        return list(csv.DictReader(fh))
