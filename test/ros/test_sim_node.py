"""sim_node in-process: topics, sim time, lossless DTE, live parameters, sim control, faults."""

import numpy as np
import pytest

from helpers import RigHarness
from reference_model import dte_stats

from gear_rig_sim.common import interface as ifc
from gear_rig_sim.model import GearPair
from gear_rig_sim.model import kernel as K
from gear_rig_sim.model.metrics import from_accumulator, new_accumulator
from gear_rig_sim.model.params import PARAMETERS, describe
from gear_rig_sim.model.rig import Rig

TIMEOUT = 10.0


def Probe(context, overrides):
    """Return a sim node and a client on one executor, recording every sim topic."""
    return RigHarness(context, overrides, timeout=TIMEOUT).watch_sim()


@pytest.fixture
def probe(rclpy_context):
    holder = {}

    def make(**overrides):
        overrides.setdefault('paused', True)
        overrides.setdefault('diagnostics_period', 0.2)
        holder['p'] = Probe(rclpy_context, overrides)
        return holder['p']
    yield make
    if 'p' in holder:
        holder['p'].close()


def header(msg):
    return np.asarray(msg.data[:msg.layout.data_offset])


def samples(msg):
    return np.asarray(msg.data[msg.layout.data_offset:])


def test_every_table_parameter_is_declared_with_its_description_and_range(probe):
    p = probe()
    for spec in PARAMETERS:
        d = p.sim.describe_parameter(spec.name)
        assert d.description == describe(spec)
        if spec.name not in ('paused', 'diagnostics_period'):        # set by the fixture
            assert p.sim.get_parameter(spec.name).value == spec.default
        if spec.type is float:
            assert d.floating_point_range[0].from_value == spec.minimum
            assert d.floating_point_range[0].to_value == spec.maximum


def test_topics_types_names_and_exact_sim_time(probe):
    p = probe(clutch_config='CB', real_time_factor=1.0)
    batches = p.step(7)
    assert [int(header(b)[ifc.H_SEQUENCE]) for b in batches] == list(range(1, 8))
    # sim time advances by exactly ticks x tick length (10 ms), in integer nanoseconds
    clk = p.got[ifc.CLOCK][-1].clock
    assert clk.sec * 10**9 + clk.nanosec == 7 * 10_000_000
    js = p.got[ifc.JOINT_STATES]
    assert len(js) == 7                            # one per tick when paced
    assert list(js[-1].name) == list(ifc.JOINT_NAMES)
    assert js[-1].header.stamp.nanosec == 70_000_000
    assert len(js[-1].position) == len(js[-1].velocity) == len(js[-1].effort) == 4
    mesh = p.got[ifc.MESH_STATE][-1]
    assert list(mesh.name) == list(ifc.MESH_NAMES)
    # DTE on mesh_state is the last sample of the last batch
    assert mesh.position[0] == samples(batches[-1])[-1]
    cl = p.got[ifc.CLUTCH_STATES][-1]
    assert list(cl.name) == ['clutch_in', 'clutch_out']
    # statically wound by Ti/Kc (0.01 rad) and carrying about Ti = 150 N m
    assert cl.position[0] == pytest.approx(0.01, rel=0.2)
    assert cl.effort[0] == pytest.approx(150.0, rel=0.2)
    assert list(p.got[ifc.CLUTCH_ENGAGED][-1].position) == [1.0, 1.0]
    assert p.spin(lambda: len(p.got[ifc.DIAGNOSTICS]) > 0)
    names = [s.name for s in p.got[ifc.DIAGNOSTICS][-1].status]
    assert any(n.endswith('numerical health') for n in names)


def test_fast_mode_decimates_states_but_not_batches(probe):
    p = probe(real_time_factor=0.0, fast_mode_publish_decimation=10)
    batches = p.step(30)
    assert len(batches) == 30
    assert len(p.got[ifc.JOINT_STATES]) == 3
    # every 10th tick (the start-up /clock went out before the probe matched)
    assert [c.clock.nanosec for c in p.got[ifc.CLOCK][-3:]] == [100_000_000, 200_000_000,
                                                                300_000_000]


def test_batches_are_contiguous_and_equal_the_core(probe):
    values = dict(clutch_config='CB', excitation='driver', mesh_frequency=2600.0)
    p = probe(**values)
    batches = p.step(12)
    heads = [header(b) for b in batches]
    firsts = [int(h[ifc.H_FIRST_STEP]) for h in heads]
    sizes = [b.layout.dim[0].size for b in batches]
    assert firsts == [1 + 1000 * i for i in range(12)] and set(sizes) == {1000}
    for h, b in zip(heads[1:], batches[:-1]):
        assert h[ifc.H_DTE_BEFORE] == samples(b)[-1]
    dte = np.concatenate([samples(b) for b in batches])
    # the same steps straight on the core
    g = GearPair.from_values(values)
    rig = Rig(g)
    acc = new_accumulator()
    K.init_accumulator(rig.y, rig.clock, g.p, acc)
    ref = np.empty(12000)
    rig.run(12000, dte_out=ref, acc=acc)
    np.testing.assert_array_equal(dte, ref)
    core = from_accumulator(acc)
    stream = dte_stats(dte, heads[0][ifc.H_DTE_BEFORE], heads[0][ifc.H_HALF_BACKLASH])
    assert stream['odte_m'] == pytest.approx(core.odte_m, rel=1e-12)
    assert sum(h[ifc.H_CLUTCH_IN_DISENGAGED] for h in heads) == acc[K.A_IN_DISENGAGED]


def _spectrum(dte, dt):
    x = (dte - dte.mean()) * np.hanning(len(dte))
    return np.fft.rfftfreq(len(dte), dt), np.abs(np.fft.rfft(x))


def test_speed_set_through_parameter_client_changes_the_mesh_frequency(probe):
    p = probe(mesh_frequency=2000.0)
    p.step(20)
    old = 2000.0
    for fm in (1500.0, 3100):                       # an integer, as `ros2 param set` sends it
        r = p.set(mesh_frequency=fm)
        assert r[0].successful, r[0].reason
        batches = p.step(30)
        h0 = header(batches[0])
        assert h0[ifc.H_MESH_FREQUENCY] == fm and h0[ifc.H_REVISION] == p.sim._revision
        dte = np.concatenate([samples(b) for b in batches[10:]])
        f, spec = _spectrum(dte, 1e-5)
        # the stiffness variation excites lines at fm and its harmonics, none at the old speed
        dominant = f[np.argmax(spec * (f > 200))]
        assert dominant / fm == pytest.approx(round(dominant / fm), abs=0.01)
        def at(x): return spec[np.argmin(abs(f - x))]
        assert at(fm) > 20 * at(old)
        old = fm


def test_integer_accepted_for_a_float_parameter(probe):
    p = probe()
    r = p.set(clutch_stiffness=20000)
    assert r[0].successful, r[0].reason
    assert p.sim.get_parameter('clutch_stiffness').value == 20000.0


@pytest.mark.parametrize('name,value,words', [
    ('mesh_stiffness', -1.0, 'mesh_stiffness'),
    ('mesh_stiffness', float('nan'), 'mesh_stiffness'),
    ('gear1_inertia', 0.0, 'gear1_inertia: 0.0 must be > 0'),
    ('dt', 1e-3, 'dt: 0.001 s is unstable'),
    ('dt', 1.00001e-5, 'whole number of nanoseconds'),
    ('clutch_config', 'XX', 'clutch_config'),
    ('excitation', 'shaft', 'excitation'),
    ('backlash', 'wide', 'backlash'),
    ('steps_per_tick', 0, 'steps_per_tick'),
])
def test_bad_input_is_rejected_with_a_reason_and_changes_nothing(probe, name, value, words):
    p = probe(clutch_config='CI', excitation='driver')
    p.step(3)
    y, clock = p.sim.rig.y.copy(), p.sim.rig.clock.copy()
    before = {s.name: p.sim.get_parameter(s.name).value for s in PARAMETERS}
    r = p.set(**{name: value})
    assert not r[0].successful
    assert name in r[0].reason and (words in r[0].reason or 'out of range' in r[0].reason
                                    or 'type' in r[0].reason.lower()), r[0].reason
    after = {s.name: p.sim.get_parameter(s.name).value for s in PARAMETERS}
    assert after == before
    np.testing.assert_array_equal(p.sim.rig.y, y)
    np.testing.assert_array_equal(p.sim.rig.clock, clock)
    # and the rig runs on as before
    assert len(p.step(2)) == 2 and p.sim.fault is None


def test_pause_step_play_and_reset(probe):
    p = probe(real_time_factor=1.0, clutch_config='CO')
    r = p.call('play')
    assert r.success
    assert not p.call('step').success             # stepping needs a paused rig
    assert p.spin(lambda: p.sim.tick >= 5)
    assert p.call('pause').success
    t = p.sim.tick
    p.spin(lambda: False, 0.1)
    assert p.sim.tick == t                        # paused: time stands still
    p.step(4)
    assert p.sim.tick == t + 4
    p.set(input_torque=120.0)
    p.step(50)
    g = p.sim._model
    r = p.call('reset')
    assert r.success, r.message
    np.testing.assert_allclose(p.sim.rig.y, g.static_equilibrium(), rtol=0, atol=0)
    assert p.sim.get_parameter('input_torque').value == 120.0     # reset keeps parameters
    b = p.step(1)[0]
    assert header(b)[ifc.H_EPOCH] == 1 and header(b)[ifc.H_SEQUENCE] == t + 55


def test_clutch_config_change_reinitialises_at_a_tick_boundary(probe):
    p = probe()
    p.step(5)
    assert p.set(clutch_config='CB')[0].successful
    assert p.sim.rig.y[2] == p.sim.rig.y[1]        # nothing happens between ticks
    b = p.step(1)[0]
    assert header(b)[ifc.H_EPOCH] == 1
    np.testing.assert_allclose(b.data[ifc.H_DTE_BEFORE], GearPair.from_values(
        clutch_config='CB').static_dte(), rtol=1e-12)
    assert list(p.got[ifc.CLUTCH_STATES][-1].name) == ['clutch_in', 'clutch_out']


def _diag_level(p, suffix):
    for s in p.got[ifc.DIAGNOSTICS][-1].status:
        if s.name.endswith(suffix):
            return s.level, s.message
    raise AssertionError(suffix)


@pytest.mark.parametrize('how', ['nan_state', 'limit'])
def test_numerical_fault_is_reported_not_published_and_reset_recovers(probe, how):
    from diagnostic_msgs.msg import DiagnosticStatus
    p = probe()
    p.step(3)
    if how == 'nan_state':
        p.sim.rig.y[3] = float('nan')
    else:
        assert p.set(fault_dte_limit=1e-9)[0].successful
    n = len(p.got[ifc.DTE_BATCH])
    r = p.call('step')
    assert not r.success and 'fault' in r.message
    p.spin(lambda: False, 0.1)
    assert len(p.got[ifc.DTE_BATCH]) == n            # nothing of the faulty tick went out
    assert p.sim.fault
    p.got[ifc.DIAGNOSTICS].clear()
    assert p.spin(lambda: len(p.got[ifc.DIAGNOSTICS]) > 0)
    level, msg = _diag_level(p, 'numerical health')
    assert level == DiagnosticStatus.ERROR and ('DTE' in msg or 'velocity' in msg)
    assert p.set(step_ticks=2)[0].successful       # parameters are still served
    if how == 'limit':
        assert p.set(fault_dte_limit=0.01)[0].successful
    assert p.call('reset').success
    assert p.sim.fault is None
    assert len(p.step(2)) == 2
    assert all(np.isfinite(samples(b)).all() for b in p.got[ifc.DTE_BATCH])


def test_speed_ramp_moves_the_mesh_frequency_at_the_set_rate(probe):
    p = probe(mesh_frequency=2000.0, speed_ramp_rate=10_000.0)      # 100 Hz per 10 ms tick
    p.step(2)
    assert p.set(mesh_frequency=2500.0)[0].successful
    batches = p.step(8)
    ends = [header(b)[ifc.H_MESH_FREQUENCY_END] for b in batches]
    np.testing.assert_allclose(ends, [2100, 2200, 2300, 2400, 2500, 2500, 2500, 2500],
                               rtol=0, atol=1e-6)
    # the mesh phase is integrated, so the DTE stays continuous through the ramp
    dte = np.concatenate([samples(b) for b in batches])
    assert np.max(np.abs(np.diff(dte))) < 20 * np.median(np.abs(np.diff(dte))) + 1e-12


def test_fast_mode_stays_responsive_to_parameter_sets(probe):
    import time
    p = probe(real_time_factor=0.0, paused=False)
    assert p.spin(lambda: p.sim.tick > 50)
    worst = 0.0
    for f in (1500.0, 2500.0, 3500.0):
        t0 = time.monotonic()
        assert p.set(mesh_frequency=f)[0].successful
        worst = max(worst, time.monotonic() - t0)
        assert p.spin(lambda: p.sim.rig.clock[K.C_FM] == f)
    assert worst < 0.5                               # 5 ms slices between services
