"""
Replay of a sweep with its side file: the order spectrum of every point and the waterfalls.

Real components throughout: the sim, sweep_node (stepped, with the analysis) and recorder_node
run in this process on one executor and leave a bag, a sweep CSV and its side file; the
installed ``batch_sweep`` sweeps the same grid offline; the installed ``replay`` turns the bag
into an .rrd, which is read back with rerun's ``RrdReader``. The numbers are compared with the
side file's own, read with ``read_side_file``, and the times with the bag's ``/sweep/odte``
stamps, read with rosbags.
"""
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from helpers import RigHarness, installed_executable

from gear_rig_sim.common import interface as ifc

TIMEOUT = 60.0
#: two points up and two down, short windows (the first revolution fits: 0.5 shaft orders)
GRID = dict(f_start=2000.0, f_stop=2200.0, ratio=1.1, direction='updown', settle_steps=20000,
            average_steps=5000)
POINCARE_PERIODS = 32
TEETH = 50
ORDERS = 4                        # spectrum_max_order of the default analysis
UP_RGBA = 0xE65A28FF              # viz.rerun_layout.UP_COLOR, opaque
DOWN_RGBA = 0x2878E6FF


# ------------------------------------------------------------------------------- the run
@pytest.fixture(scope='module')
def sweep_run(tmp_path_factory, ros_domain_id):
    """Record a sweep of GRID (sim + sweep_node + recorder_node), and batch_sweep it too."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from gear_rig_sim.nodes.recorder_node import RecorderNode
    from gear_rig_sim.nodes.sweep_node import SweepNode
    tmp = tmp_path_factory.mktemp('sweep_run')
    (tmp / 'ros').mkdir()
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    h = None
    try:
        h = RigHarness(context, {'paused': True}, timeout=TIMEOUT)
        recorder = h.add(RecorderNode(context=context, parameter_overrides=[
            Parameter('output', value=str(tmp / 'bag')),
            Parameter('discovery_period', value=0.1)]))
        params = {**GRID, 'output_dir': str(tmp / 'ros'), 'exit_when_done': False,
                  'autostart': False, 'analysis': True, 'poincare_periods': POINCARE_PERIODS}
        sweep = h.add(SweepNode(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()]))
        wanted = {f'/{ifc.DTE_BATCH}', f'/{ifc.SWEEP_ODTE}', f'/{ifc.SWEEP_POINT}'}
        assert h.spin(lambda: wanted <= set(recorder.topics)), sorted(recorder.topics)
        ok, text = sweep.start()
        assert ok, text
        assert h.spin(lambda: sweep.state not in ('idle', 'running')), 'the sweep never ended'
        assert sweep.outcome == 'done', sweep.error
        points = len(sweep.rows)
        assert h.spin(lambda: recorder.topics[f'/{ifc.SWEEP_ODTE}'].count >= points)
        recorder.close()
    finally:
        if h is not None:
            h.close()
        context.try_shutdown()
    batch = tmp / 'batch'
    batch.mkdir()
    r = subprocess.run([str(installed_executable('batch_sweep')),
                        '--f-start', str(GRID['f_start']), '--f-stop', str(GRID['f_stop']),
                        '--ratio', str(GRID['ratio']), '--direction', GRID['direction'],
                        '--settle-steps', str(GRID['settle_steps']),
                        '--average-steps', str(GRID['average_steps']),
                        '--poincare-periods', str(POINCARE_PERIODS),
                        '--out', str(batch / 'b.csv')],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (batch / 'b_spectra.npz').is_file() and (tmp / 'ros' / 'sweep_spectra.npz').is_file()
    return tmp


def replay(*args):
    return subprocess.run([str(installed_executable('replay')), *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def the_line(text: str) -> str:
    lines = [x for x in text.splitlines() if x.strip()]
    assert len(lines) == 1, f'expected one line, got {lines!r}'
    return lines[0]


def odte_stamps(bag):
    """Return {(direction, fm): stamp [ns]} of the bag's /sweep/odte, read with rosbags."""
    from rosbags.highlevel import AnyReader
    out = {}
    with AnyReader([Path(bag)]) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic == f'/{ifc.SWEEP_ODTE}':
                msg = reader.deserialize(raw, conn.msgtype)
                direction = msg.name[0].split('_')[-1]
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                out[direction, msg.velocity[0]] = stamp
    return out


# ------------------------------------------------------------------------------- the .rrd
def rrd_chunks(path, static=False):
    from rerun.chunk import RrdReader
    return [c for c in RrdReader(path).stream().to_chunks() if c.is_static == static]


def tensor_values(cell):
    """Return the numbers of one TensorData cell (a list of one {'shape', 'buffer'} struct)."""
    [t] = cell
    return np.asarray(t['buffer'], dtype=float).reshape(t['shape']), t['names']


def bar_charts(path):
    """Return [(sim_time ns, values, abscissa, widths, color)] of /spectrum/dte, in time order."""
    import pyarrow as pa
    out = []
    for c in rrd_chunks(path):
        if c.entity_path != '/spectrum/dte':
            continue
        b = c.to_record_batch()
        times = b.column('sim_time').cast(pa.int64()).to_pylist()
        cols = [b.column(f'BarChart:{k}').to_pylist()
                for k in ('values', 'abscissa', 'widths', 'color')]
        for t, values, abscissa, widths, color in zip(times, *cols):
            out.append((t, tensor_values(values)[0], tensor_values(abscissa)[0],
                        np.asarray(widths, dtype=np.float32), color[0]))
    return sorted(out, key=lambda x: x[0])


def waterfalls(path):
    """Return {direction: (dB array, dim names, value range)} of /spectrum/waterfall/*."""
    out = {}
    for c in rrd_chunks(path, static=True):
        if c.entity_path.startswith('/spectrum/waterfall/'):
            b = c.to_record_batch()
            level, names = tensor_values(b.column('Tensor:data').to_pylist()[-1])
            [value_range] = b.column('Tensor:value_range').to_pylist()[-1]
            out[c.entity_path.rsplit('/', 1)[1]] = (level, names, value_range)
    return out


def texts(path, entity):
    out = []
    for c in rrd_chunks(path):
        if c.entity_path == entity:
            out += [x[0] for x in c.to_record_batch().column('TextLog:text').to_pylist()]
    return out


def views(path):
    """Return {(view class, origin)} of the recording's blueprint."""
    from rerun.chunk import RrdReader
    reader = RrdReader(path)
    [bp] = reader.blueprints()
    out = set()
    for c in reader.stream(store=bp).to_chunks():
        b = c.to_record_batch()
        if 'ViewBlueprint:class_identifier' in b.schema.names:
            kinds = b.column('ViewBlueprint:class_identifier').to_pylist()
            origins = b.column('ViewBlueprint:space_origin').to_pylist()
            out |= {(k[0], o[0]) for k, o in zip(kinds, origins)}
    return out


def entities(path):
    return {c.entity_path for c in rrd_chunks(path) + rrd_chunks(path, static=True)}


# ------------------------------------------------------------------------------- the tests
def test_every_point_shows_its_side_file_spectrum_at_its_end_time(sweep_run, tmp_path):
    from gear_rig_sim.response.sidefile import read_side_file
    from gear_rig_sim.sweep.results import read_csv
    out = tmp_path / 'run.rrd'
    spectra = sweep_run / 'batch' / 'b_spectra.npz'          # batch_sweep's, for the ROS run
    r = replay(sweep_run / 'bag', '-o', out, '--spectra', spectra)
    assert r.returncode == 0, r.stdout + r.stderr
    side = read_side_file(spectra)
    ros_side = read_side_file(sweep_run / 'ros' / 'sweep_spectra.npz')
    stamps = odte_stamps(sweep_run / 'bag')
    bars = bar_charts(out)
    assert len(side) == len(bars) == len(stamps) == 4
    # in sweep order, each at the end time of its window as the bag's /sweep/odte has it
    expected = [stamps[str(d), float(f)]
                for d, f in zip(side['direction'], side['mesh_frequency_hz'])]
    assert [t for t, *_ in bars] == expected and expected == sorted(expected)
    for i, (t, values, abscissa, widths, color) in enumerate(bars):
        f, amp = side.spectrum(i)
        # the numbers of the side file (the DC bin, the mean DTE, left out) ...
        assert values.size == amp.size - 1 > 100
        assert np.array_equal(values, amp[1:]), i
        # ... the very numbers sweep_node wrote for the same point
        assert np.array_equal(values, ros_side.spectrum(i)[1][1:]), i
        # over mesh orders, one bin wide each
        fm = side['mesh_frequency_hz'][i]
        np.testing.assert_allclose(abscissa, f[1:] / fm, rtol=1e-12)
        assert abscissa[-1] <= ORDERS + 1e-9
        np.testing.assert_array_equal(widths, np.float32(side['spectrum_resolution_hz'][i] / fm))
        assert color == (UP_RGBA if side['direction'][i] == 'up' else DOWN_RGBA)
        # the 1x mesh-order bar is the CSV's amplitude (float32 in the side file)
        row = read_csv(sweep_run / 'batch' / 'b.csv')[i]
        k = int(np.argmin(np.abs(abscissa - 1.0)))
        assert abs(abscissa[k] - 1.0) < 1e-12
        assert values[k] == pytest.approx(row['amp_mesh_order_1_m'], rel=1e-6)
    lines = texts(out, '/events/sweep')
    assert len(lines) == 4 and lines[0].startswith('up point 0: 2000.00 Hz, period-1'), lines
    assert {('BarChart', '/spectrum/dte'), ('Tensor', '/spectrum/waterfall/up'),
            ('Tensor', '/spectrum/waterfall/down')} <= views(out)
    assert 'spectrum/dte 4' in r.stdout


def test_each_direction_has_a_waterfall_of_points_by_shaft_orders_in_db(sweep_run, tmp_path):
    from gear_rig_sim.response.sidefile import read_side_file
    from gear_rig_sim.sweep.results import read_csv
    out = tmp_path / 'run.rrd'
    spectra = sweep_run / 'batch' / 'b_spectra.npz'
    assert replay(sweep_run / 'bag', '-o', out, '--spectra', spectra).returncode == 0
    side = read_side_file(spectra)
    rows = read_csv(sweep_run / 'batch' / 'b.csv')
    falls = waterfalls(out)
    assert set(falls) == {'up', 'down'}
    # the top of the colour scale: the largest amplitude of any bin but DC, in dB re 1 um
    top = 20 * math.log10(max(np.nanmax(side.spectrum(i)[1][1:]) for i in range(len(side)))
                          / 1e-6)
    for direction, (level, names, value_range) in falls.items():
        idx = sorted((i for i in range(len(side)) if side['direction'][i] == direction),
                     key=lambda i: side['mesh_frequency_hz'][i])
        # one row per point of the direction (ascending mesh frequency), one column per shaft
        # order from 0 to 4 mesh orders
        assert level.shape == (2, TEETH * ORDERS + 1)
        assert names[0] == 'mesh frequency 2000..2200 Hz (2 points)', names
        assert np.all(np.isfinite(level))
        assert value_range == pytest.approx([top - 100.0, top], abs=1e-6)
        assert level.max() <= top + 1e-4 and level.min() >= top - 100.0 - 1e-4
        for row, i in enumerate(idx):
            # column Z is the mesh order 1 line (period-1: nothing else within half an order)
            db = 20 * math.log10(rows[i]['amp_mesh_order_1_m'] / 1e-6)
            assert level[row, TEETH] == pytest.approx(db, abs=1e-4), (direction, row)
            assert level[row, 2 * TEETH] == pytest.approx(
                20 * math.log10(rows[i]['amp_mesh_order_2_m'] / 1e-6), abs=1e-4)
            assert level[row, 0] == pytest.approx(top - 100.0, abs=1e-4)   # DC left out


def test_the_side_file_next_to_the_sweep_csv_is_used_unless_no_spectra(sweep_run, tmp_path):
    csv = sweep_run / 'ros' / 'sweep.csv'            # sweep_spectra.npz is next to it
    r = replay(sweep_run / 'bag', '-o', tmp_path / 'a.rrd', '--sweep-csv', csv)
    assert r.returncode == 0, r.stderr
    assert len(bar_charts(tmp_path / 'a.rrd')) == 4
    assert {'/spectrum/waterfall/up', '/spectrum/waterfall/down'} <= entities(tmp_path / 'a.rrd')
    r = replay(sweep_run / 'bag', '-o', tmp_path / 'b.rrd', '--sweep-csv', csv, '--no-spectra')
    assert r.returncode == 0, r.stderr
    assert not [e for e in entities(tmp_path / 'b.rrd') if e.startswith('/spectrum')]
    assert not [v for v in views(tmp_path / 'b.rrd') if v[1].startswith('/spectrum')]


def test_without_sweep_odte_in_the_bag_a_point_is_at_its_csv_row_like_its_odte(
        sweep_run, tmp_path):
    import pyarrow as pa
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from gear_rig_sim import bag as bagmod
    from gear_rig_sim.bag.msgdefs import message_definition
    from gear_rig_sim.bag.qos import qos_dict
    w = bagmod.BagWriter(tmp_path / 'angles')
    topic = w.add_topic(f'/{ifc.JOINT_STATES}', 'sensor_msgs/msg/JointState',
                        message_definition('sensor_msgs/msg/JointState'), [qos_dict()])
    for i in range(50):
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(i * 100_000_000, 1_000_000_000)
        m.name, m.position = list(ifc.JOINT_NAMES), [0.0, 1e-3 * i, -1e-3 * i, 0.0]
        w.write(topic, i * 100_000_000, serialize_message(m))
    w.close()
    out = tmp_path / 'csv.rrd'
    r = replay(tmp_path / 'angles', '-o', out, '--sweep-csv', sweep_run / 'batch' / 'b.csv')
    assert r.returncode == 0, r.stderr
    odte = []
    for c in rrd_chunks(out):
        if c.entity_path.startswith('/sweep/odte/'):
            odte += c.to_record_batch().column('sim_time').cast(pa.int64()).to_pylist()
    assert sorted(odte) == [t for t, *_ in bar_charts(out)] == [0, 10**9, 2 * 10**9, 3 * 10**9]


def _rewrite(src, dst, **changes):
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    with open(dst, 'wb') as fh:
        np.savez_compressed(fh, **arrays)
    return dst


def test_a_missing_damaged_or_foreign_side_file_exits_2_with_one_line_naming_it(
        sweep_run, tmp_path):
    good = sweep_run / 'batch' / 'b_spectra.npz'
    data = good.read_bytes()
    bad = tmp_path / 'bad'
    bad.mkdir()
    (bad / 'text.npz').write_text('direction,point\n')
    (bad / 'cut.npz').write_bytes(data[:len(data) // 2])
    mangled = bytearray(data)
    mid = len(data) // 2
    mangled[mid:mid + 256] = bytes(256)          # inside a member's compressed data
    (bad / 'mangled.npz').write_bytes(bytes(mangled))
    with open(bad / 'other.npz', 'wb') as fh:
        np.savez(fh, x=np.arange(3))
    with np.load(good) as z:
        fm, bins = z['mesh_frequency_hz'], z['spectrum_bins']
    _rewrite(good, bad / 'bins.npz', spectrum_bins=bins + 10_000)
    _rewrite(good, bad / 'another_sweep.npz', mesh_frequency_hz=fm * 1.5)
    _rewrite(good, bad / 'version.npz', settings_json=np.array('{"format_version": 99}'))
    cases = [(bad / 'missing.npz', 'no such file'),
             (bad / 'text.npz', 'not an .npz file'),
             (bad / 'cut.npz', 'not an .npz file'),
             (bad / 'mangled.npz', 'not a readable side file'),
             (bad / 'other.npz', 'not a readable side file'),
             (bad / 'bins.npz', 'spectrum_bins outside'),
             (bad / 'version.npz', 'side file format 99'),
             (bad / 'another_sweep.npz', 'none of its 4 points is among the 4 ODTE points')]
    for path, reason in cases:
        r = replay(sweep_run / 'bag', '-o', tmp_path / f'{path.stem}.rrd', '--spectra', path)
        assert r.returncode == 2, (path, r.stdout, r.stderr)
        line = the_line(r.stderr)
        assert line.startswith(f'replay: error: --spectra {path}: ') and reason in line, line
    # the default one next to --sweep-csv: named just the same
    shutil.copy(sweep_run / 'batch' / 'b.csv', tmp_path / 'c.csv')
    (tmp_path / 'c_spectra.npz').write_bytes(data[:100])
    r = replay(sweep_run / 'bag', '-o', tmp_path / 'c.rrd', '--sweep-csv', tmp_path / 'c.csv')
    assert r.returncode == 2, r.stderr
    line = the_line(r.stderr)
    assert f'side file {tmp_path / "c_spectra.npz"} next to --sweep-csv' in line, line
    assert 'not an .npz file' in line and '--no-spectra' in line, line
    assert not list(tmp_path.glob('*.rrd')), 'nothing is written on bad input'
    # an -o that cannot be written is still said as before, with a good side file
    (tmp_path / 'plain').write_text('x')
    r = replay(sweep_run / 'bag', '-o', tmp_path / 'plain' / 'x.rrd', '--spectra', good)
    assert r.returncode == 2, r.stderr
    assert the_line(r.stderr).startswith(f'replay: error: -o {tmp_path / "plain" / "x.rrd"}: ')
