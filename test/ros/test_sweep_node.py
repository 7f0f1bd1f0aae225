"""sweep_node in process: exact agreement with the offline sweep, result topics, failures."""
import json
import math

import numpy as np
import pytest

from helpers import REPO, RigHarness

from gear_rig_sim.common import interface as ifc
from gear_rig_sim.model import GearPair
from gear_rig_sim.sweep.summary import summarize
from gear_rig_sim.sweep.grid import frequency_grid
from gear_rig_sim.sweep.results import CSV_COLUMNS, CSV_COLUMNS_WITH_ANALYSIS, read_csv, write_csv
from gear_rig_sim.sweep.runner import SweepSpec, run_sweep
from gear_rig_sim.response.point import AnalysisSettings

TIMEOUT = 30.0
#: Across the NC resonance with small windows (48 points, 1.2e6 steps).
NC = dict(f_start=2000.0, f_stop=3200.0, ratio=1.02, direction='updown', settle_steps=20000,
          average_steps=5000)


def spec(values=None, **sweep):
    return SweepSpec(values=dict(values or {}), **{**NC, **sweep})


@pytest.fixture(scope='module')
def nc_reference():
    return run_sweep(spec())


@pytest.fixture(scope='module')
def nc_analysed():
    """Return the offline sweep with the response analysis, and its side-file arrays."""
    side = []
    rows = run_sweep(spec(analysis=AnalysisSettings(poincare_periods=32)), side=side)
    return rows, side


def sweep_params(tmp_path, **kw):
    """
    Return the node's parameters for the NC grid.

    The analysis is off unless a test turns it on.
    """
    from rclpy.parameter import Parameter
    p = {**NC, 'output_dir': str(tmp_path), 'exit_when_done': False, 'analysis': False, **kw}
    return [Parameter(k, value=v) for k, v in p.items()]


@pytest.fixture
def rig(rclpy_context):
    holder = []

    def make(sim=None, **overrides):
        h = RigHarness(rclpy_context, {'paused': True, **(sim or {})}, timeout=TIMEOUT)
        holder.append(h)
        return h
    yield make
    for h in holder:
        h.close()


def run_in_process(h, tmp_path, timeout=TIMEOUT, **params):
    from gear_rig_sim.nodes.sweep_node import SweepNode
    node = h.add(SweepNode(context=h.context, parameter_overrides=sweep_params(tmp_path,
                                                                               **params)))
    assert h.spin(lambda: node.state not in ('idle', 'running'), timeout), 'sweep never ended'
    return node


def test_cdr_parser_reads_what_rclpy_serializes():
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from gear_rig_sim.common.cdr import float64_multiarray_values, split_dte_batch
    rng = np.random.default_rng(1)
    for labels in ([], ['a'], ['dte_m'], ['xyz', ''], ['abcd', 'efghijk', 'l']):
        for n in (0, 1, 3, 17, 1016):
            msg = Float64MultiArray()
            msg.layout.dim = [MultiArrayDimension(label=lb, size=i + 2, stride=3 * i + 1)
                              for i, lb in enumerate(labels)]
            msg.layout.data_offset = min(n, 5)
            msg.data = rng.standard_normal(n).tolist()
            offset, data = float64_multiarray_values(serialize_message(msg))
            assert offset == msg.layout.data_offset
            np.testing.assert_array_equal(data, np.asarray(msg.data))
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='dte_m', size=3, stride=3)]
    msg.layout.data_offset = ifc.DTE_HEADER_SIZE
    msg.data = list(range(ifc.DTE_HEADER_SIZE + 3))
    h, s = split_dte_batch(serialize_message(msg))
    n = ifc.DTE_HEADER_SIZE
    assert list(h) == list(range(n)) and list(s) == [n, n + 1, n + 2]
    with pytest.raises(ValueError):
        float64_multiarray_values(serialize_message(msg)[:40])


def test_the_analysis_through_ros_equals_batch_sweeps(rig, tmp_path, nc_analysed):
    """
    With analysis on, the node's CSV (every classic and analysis column).

    Its side file and the class on sweep/point are batch_sweep's, from the state the sim reports
    per window.
    """
    from std_msgs.msg import Float64MultiArray
    from gear_rig_sim.response.sidefile import read_side_file, write_side_file
    rows, side = nc_analysed
    h = rig()
    points = h.record('/sweep/point', Float64MultiArray)
    node = run_in_process(h, tmp_path, analysis=True, poincare_periods=32)
    assert node.outcome == 'done', node.error
    write_csv(rows, tmp_path / 'offline.csv', CSV_COLUMNS_WITH_ANALYSIS)
    assert (tmp_path / 'sweep.csv').read_bytes() == (tmp_path / 'offline.csv').read_bytes()
    assert {r['response_class'] for r in rows} >= {'period-1'}
    got = read_side_file(tmp_path / 'sweep_spectra.npz')
    ref = read_side_file(write_side_file(tmp_path / 'offline.npz', rows, side,
                                         AnalysisSettings(poincare_periods=32), 50, 1e-5))
    for key in ('spectrum_amplitude_m', 'poincare_dte_m', 'response_class'):
        assert np.array_equal(got[key], ref[key], equal_nan=got[key].dtype.kind == 'f'), key
    assert h.spin(lambda: len(points) == len(rows))
    for arr, row in zip(points, rows):
        assert arr.data[ifc.P_AMP_MESH_ORDER_1] == row['amp_mesh_order_1_m']
        assert arr.data[ifc.P_POINCARE_PERIOD] == row['poincare_period']
        assert arr.data[ifc.P_RESPONSE_CLASS] == ifc.response_class_code(row['response_class'])


def test_sweep_equals_run_sweep_and_topics_csv_and_summary_agree(rig, tmp_path, nc_reference):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String

    S = ifc
    h = rig()
    odte = h.record('/sweep/odte', JointState)
    points = h.record('/sweep/point', Float64MultiArray)
    diags = h.record('/diagnostics', DiagnosticArray)
    node = run_in_process(h, tmp_path)
    assert node.outcome == 'done', node.error
    assert node.exit_code == 0
    # bit for bit the offline sweep: every column of every point
    assert node.rows == nc_reference
    write_csv(nc_reference, tmp_path / 'offline.csv')
    assert (tmp_path / 'sweep.csv').read_bytes() == (tmp_path / 'offline.csv').read_bytes()
    n = len(nc_reference)
    assert h.spin(lambda: len(odte) == n and len(points) == n)
    for msg, arr, row in zip(odte, points, nc_reference):
        assert list(msg.name) == [f'odte_{row["direction"]}']
        assert msg.position[0] == row['odte_m'] and msg.velocity[0] == row['mesh_frequency_hz']
        assert arr.layout.dim[0].size == S.POINT_SIZE
        assert arr.data[S.P_DIRECTION] == (1.0 if row['direction'] == 'up' else -1.0)
        for i, col in enumerate(S.POINT_FIELDS[1:], start=1):
            assert arr.data[i] == float(row[col]), col
        assert all(math.isnan(x) for x in arr.data[len(S.POINT_FIELDS):])   # no analysis
    # stamped with the sim time at the end of each average window (25000 steps a point)
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in odte]
    assert stamps == [250_000_000 * (i + 1) for i in range(n)]
    # the summary: late joiners get it (transient local), it equals the file and summarize()
    late = []
    h.client.create_subscription(String, '/sweep/summary', late.append, QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    assert h.spin(lambda: late)
    summary = json.loads(late[0].data)
    assert summary == json.loads((tmp_path / 'sweep.json').read_text())
    expected = summarize(nc_reference)
    for key in ('jumps', 'peaks', 'multivalued_band_hz', 'faults', 'points'):
        assert summary[key] == expected[key], key
    assert summary['outcome'] == 'done' and summary['rows'] == n
    assert summary['inputs']['model_values'] == dict(GearPair.from_values({}).values,
                                                     mesh_frequency=2000.0)
    assert summary['timing']['sim_steps'] == n * 25000
    # progress reached 100 % on /diagnostics
    assert h.spin(lambda: any(s.name == '/sweep_node: sweep' and
                              dict((kv.key, kv.value) for kv in s.values).get(
                                  'progress_percent') == '100.00'
                              for d in diags for s in d.status))
    # and the sim is left as the sweep found it
    assert h.sim.get_parameter('steps_per_tick').value == 1000
    assert h.sim.get_parameter('step_ticks').value == 1
    assert h.sim.get_parameter('real_time_factor').value == 1.0
    assert h.sim.get_parameter('paused').value is True


def test_windows_that_do_not_divide_and_clutch_counters_stay_exact(rig, tmp_path):
    """
    Settle 7000 = 2 x 3000 + 1000: three ~/step calls a point, still bit for bit.

    CB with a strong driver excitation and a small torque (values at which the clutches do slip)
    checks the clutch and theta columns; set through the sweep's own parameters and sim_parameters.
    """
    values = {'clutch_config': 'CB', 'excitation': 'driver', 'excitation_amplitude': 1e-3,
              'input_torque': 20.0}
    grid = dict(f_start=2000.0, f_stop=2700.0, ratio=1.1, settle_steps=7000, average_steps=3000)
    h = rig()
    node = run_in_process(h, tmp_path, clutch_config='CB', excitation='driver',
                          excitation_amplitude=1e-3, sim_parameters=['input_torque=20'], **grid)
    assert node.outcome == 'done', node.error
    ref = run_sweep(spec(values, **grid))
    assert node.rows == ref
    assert any(r['clutch_in_disengage_events'] > 0 for r in ref)    # the counters are live
    assert any(r['clutch_out_disengage_events'] > 0 for r in ref)
    assert node.summary['inputs']['sim_parameters'] == values


def test_numerical_fault_is_a_fault_row_and_a_failed_sweep(rig, tmp_path):
    h = rig()
    node = run_in_process(h, tmp_path, sim_parameters=['fault_dte_limit=1e-9'])
    assert node.outcome == 'failed' and node.exit_code == 1
    assert 'point 1/48' in node.error and 'fault' in node.error
    rows = read_csv(tmp_path / 'sweep.csv')
    ref = run_sweep(spec({'fault_dte_limit': 1e-9}))
    assert len(rows) == len(ref) == 1
    assert rows[0]['status'].startswith('fault: ') and ref[0]['status'].startswith('fault: ')
    assert all(math.isnan(rows[0][c]) for c in CSV_COLUMNS[4:-1])


def test_rejected_sim_parameter_stops_before_the_first_point_with_the_sims_reason(
        rig, tmp_path):
    h = rig()
    node = run_in_process(h, tmp_path, sim_parameters=['dt=0.001'])
    assert node.outcome == 'failed' and node.exit_code == 1
    # the reason is the sim's own (its stability check), and names the parameter
    assert 'before the first point' in node.error and 'dt: 0.001 s is unstable' in node.error
    assert read_csv(tmp_path / 'sweep.csv') == []
    assert json.loads((tmp_path / 'sweep.json').read_text())['outcome'] == 'failed'
    assert h.sim.get_parameter('dt').value == 1e-5       # an atomic set changed nothing


def test_sim_refusing_a_speed_mid_sweep_keeps_the_completed_rows(rig, tmp_path, nc_reference):
    from rcl_interfaces.msg import SetParametersResult
    h = rig()

    def over_speed(params):       # a rig with a stricter speed limit than the model's
        for p in params:
            if p.name == 'mesh_frequency' and p.value > 2100.0:
                return SetParametersResult(successful=False, reason='test rig: over speed')
        return SetParametersResult(successful=True)
    h.sim.add_on_set_parameters_callback(over_speed)
    node = run_in_process(h, tmp_path)
    assert node.outcome == 'failed'
    assert node.error.startswith('point 4/48 (up 2122.4 Hz): ')
    assert 'test rig: over speed' in node.error
    assert read_csv(tmp_path / 'sweep.csv') == nc_reference[:3] == node.rows


def test_stop_and_start_services(rig, tmp_path, nc_reference):
    from std_srvs.srv import Trigger
    from gear_rig_sim.nodes.sweep_node import SweepNode
    h = rig()
    node = h.add(SweepNode(context=h.context, parameter_overrides=sweep_params(tmp_path)))
    assert h.spin(lambda: len(node.rows) >= 3)
    stop = h.call('/sweep_node/stop')
    assert stop.success, stop.message
    assert h.spin(lambda: node.state == 'stopped')
    assert node.exit_code == 3
    done = len(node.rows)
    assert 3 <= done < len(nc_reference)
    assert read_csv(tmp_path / 'sweep.csv') == nc_reference[:done]
    assert not h.call('/sweep_node/stop').success          # nothing to stop now
    # a second sweep would overwrite the first one's CSV: refused, the file kept, unless asked
    from rclpy.parameter import Parameter
    refused = h.call('/sweep_node/start', Trigger)
    assert not refused.success and 'sweep.csv exists' in refused.message
    assert read_csv(tmp_path / 'sweep.csv') == nc_reference[:done]
    # a parameter change between sweeps, then ~/start: a fresh sweep from a reset
    assert node.set_parameters([Parameter('direction', value='up'),
                                Parameter('overwrite', value=True)])[0].successful
    start = h.call('/sweep_node/start', Trigger)
    assert start.success, start.message
    assert h.spin(lambda: node.state == 'done', TIMEOUT)
    assert node.rows == [r for r in nc_reference if r['direction'] == 'up']


def test_the_running_parameter_starts_and_stops_a_sweep(rig, tmp_path, nc_reference):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from gear_rig_sim.nodes.sweep_node import SweepNode
    h = rig()
    node = h.add(SweepNode(context=h.context, parameter_overrides=sweep_params(
        tmp_path, autostart=False)))
    client = AsyncParameterClient(h.client, '/sweep_node')
    assert h.spin(client.services_are_ready)

    def set_(**values):
        fut = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        assert h.spin(fut.done)
        return fut.result().results[0]
    h.spin(lambda: False, 0.2)
    assert node.state == 'idle' and node.get_parameter('running').value is False
    # a bad combination is refused when running is set, with the reason
    assert set_(f_start=4000.0).successful
    r = set_(running=True)
    assert not r.successful and 'f_start' in r.reason and 'above f_stop' in r.reason
    assert set_(f_start=2000.0).successful
    assert set_(running=True).successful
    assert h.spin(lambda: len(node.rows) >= 2)
    assert node.state == 'running'
    r = set_(ratio=1.05)
    assert not r.successful and 'a sweep is running' in r.reason
    assert set_(running=False).successful
    assert h.spin(lambda: node.state == 'stopped')
    assert node.get_parameter('running').value is False
    assert read_csv(tmp_path / 'sweep.csv') == nc_reference[:len(node.rows)]


@pytest.mark.slow
def test_live_mode_on_a_playing_sim_agrees_with_the_offline_sweep(rig, tmp_path, nc_reference):
    """
    Live.

    The sim plays (here at 2x real time) and each point is measured from the first tick at its
    speed. The ticks the sim runs at the old speed while the change travels make the difference;
    the issue's bar is ODTE within 1 % at >= 95 % of points and the jumps within one grid step.
    """
    # 2x real time: fast enough for a short test, slow enough that the batches of a playing
    # sim never outrun the sweep's subscription while a CI machine does other work
    h = rig(sim={'paused': False, 'real_time_factor': 2.0})
    # a sim that plays runs on the wall clock: on a loaded machine it falls behind real time
    node = run_in_process(h, tmp_path, timeout=4 * TIMEOUT, mode='live')
    assert node.outcome == 'done', node.error
    rows = node.rows
    assert [(r['direction'], r['mesh_frequency_hz']) for r in rows] == \
        [(r['direction'], r['mesh_frequency_hz']) for r in nc_reference]
    rel = np.array([abs(a['odte_m'] / b['odte_m'] - 1) for a, b in zip(rows, nc_reference)])
    assert np.mean(rel < 0.01) >= 0.95, rel
    live, ref = summarize(rows), summarize(nc_reference)
    grid = frequency_grid(NC['f_start'], NC['f_stop'], NC['ratio'])
    for d in ('up', 'down'):
        assert len(live['jumps'][d]) == len(ref['jumps'][d]), (d, live['jumps'], ref['jumps'])
        for a, b in zip(live['jumps'][d], ref['jumps'][d]):
            steps = abs(np.searchsorted(grid, a['to_hz'] - 1e-6)
                        - np.searchsorted(grid, b['to_hz'] - 1e-6))
            assert a['kind'] == b['kind'] and steps <= 1
    # it measured more steps than it kept (the ticks before each change), and the sim plays on
    assert node.summary['timing']['sim_steps'] > len(rows) * 25000
    assert node.summary['inputs']['mode'] == 'live'
    assert h.sim.get_parameter('paused').value is False
    assert h.sim.get_parameter('steps_per_tick').value == 1000


def test_live_mode_needs_whole_ticks(rig, tmp_path):
    # 2x real time: fast enough for a short test, slow enough that the batches of a playing
    # sim never outrun the sweep's subscription while a CI machine does other work
    h = rig(sim={'paused': False, 'real_time_factor': 2.0})
    node = run_in_process(h, tmp_path, mode='live', settle_steps=20500)
    assert node.outcome == 'failed'
    assert 'settle_steps = 20500 is not a whole number of the sim' in node.error


def test_a_lost_batch_fails_the_point_loudly(rig, tmp_path, nc_reference, monkeypatch):
    from gear_rig_sim.nodes.sim_client import SimClient
    from gear_rig_sim.nodes.sweep_node import SweepNode
    h = rig()
    node = SweepNode(context=h.context, parameter_overrides=sweep_params(tmp_path))
    seen = [0]
    real = SimClient._on_batch

    def lossy(self, data):
        seen[0] += 1
        if seen[0] != 23:                 # drop one batch of point 5 (5 ticks a point)
            real(self, data)
    # the subscription is made when the sweep starts, with the class's callback
    monkeypatch.setattr(SimClient, '_on_batch', lossy)
    h.add(node)
    assert h.spin(lambda: node.state not in ('idle', 'running'))
    assert node.outcome == 'failed'
    assert node.error.startswith('point 5/48') and 'lost dte_batch' in node.error, node.error
    assert read_csv(tmp_path / 'sweep.csv') == nc_reference[:4]


def test_another_client_changing_the_sim_mid_sweep_is_caught(rig, tmp_path):
    from rclpy.parameter import Parameter
    from gear_rig_sim.nodes.sweep_node import SweepNode
    h = rig()
    node = h.add(SweepNode(context=h.context, parameter_overrides=sweep_params(tmp_path)))
    assert h.spin(lambda: len(node.rows) >= 2)
    h.sim.set_parameters([Parameter('input_torque', value=120.0)])
    assert h.spin(lambda: node.state not in ('idle', 'running'))
    assert node.outcome == 'failed' and 'another client changed the sim' in node.error


@pytest.mark.slow
def test_a_vanished_sim_and_a_point_timeout_name_the_point(rig, tmp_path):
    from gear_rig_sim.nodes.sweep_node import SweepNode
    h = rig()
    node = h.add(SweepNode(context=h.context, parameter_overrides=sweep_params(tmp_path)))
    assert h.spin(lambda: len(node.rows) >= 2)
    h.remove(h.sim)
    assert h.spin(lambda: node.state not in ('idle', 'running'))
    assert node.outcome == 'failed'
    assert node.error.startswith('point ') and 'vanished' in node.error, node.error
    assert len(read_csv(tmp_path / 'sweep.csv')) == len(node.rows) >= 2

    h2 = rig()
    slow = h2.add(SweepNode(context=h2.context, parameter_overrides=sweep_params(
        tmp_path, settle_steps=20_000_000, point_timeout=0.5, output_name='slow')))
    # 2e7 steps take about 4 s of CPU, far past 0.5 s; the service calls before the first
    # point answer within 0.5 s even on a loaded machine
    assert h2.spin(lambda: slow.state not in ('idle', 'running'))
    assert slow.outcome == 'failed'
    assert slow.error.startswith('point 1/48') and 'point_timeout of 0.5 s' in slow.error


PRESETS = {'nc': ('NC', 'none'), 'nc_driver': ('NC', 'driver'), 'nc_load': ('NC', 'load'),
           'cb_driver': ('CB', 'driver'), 'cb_load': ('CB', 'load'),
           'ci_driver': ('CI', 'driver'), 'ci_load': ('CI', 'load'),
           'co_driver': ('CO', 'driver'), 'co_load': ('CO', 'load'), 'quick': ('NC', 'none')}


def test_presets_load_as_params_files_and_say_what_they_name(rclpy_context, tmp_path):
    from gear_rig_sim.nodes.sweep_node import SweepNode
    config = REPO / 'config'
    found = {p.stem.removeprefix('sweep_') for p in config.glob('sweep_*.yaml')}
    assert found == set(PRESETS)
    for name, (cfg, exc) in PRESETS.items():
        node = SweepNode(context=rclpy_context, cli_args=[
            '--ros-args', '--params-file', str(config / f'sweep_{name}.yaml'),
            '-p', 'autostart:=false'])
        try:
            c = node.read_config()
            assert c.sim_values['clutch_config'] == cfg and c.sim_values['excitation'] == exc
            assert c.output_name == f'sweep_{name}'
            if name != 'quick':
                assert (c.f_start, c.f_stop, c.ratio, c.direction, c.settle_steps,
                        c.average_steps) == (1000.0, 5000.0, 1.01, 'updown', 100_000, 10_000)
                assert len(c.plan(50)) == 324
        finally:
            node.destroy_node()
