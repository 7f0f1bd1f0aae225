"""
live_view and the shared Rerun mapping, with real processes and a real Rerun server.

The installed ``sim_node``, ``recorder_node`` and ``live_view`` are started the way ``ros2 run``
starts them, on this session's ROS domain; the Rerun server is the ``rerun`` CLI
(``--serve-grpc --bind 127.0.0.1``), each in its own process group so that every process is
gone afterwards. No wall-clock assertions: every wait is on a condition, with a generous
timeout.
"""
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from helpers import REPO, installed_executable, launch, ros_args, spin_until, stop

from gear_rig_sim.common import interface as ifc

TIMEOUT = 30.0
RERUN = Path(sys.executable).parent / 'rerun'


# ------------------------------------------------------------------------------- helpers
class Proc:
    """A child process in its own process group, its output in a log file."""

    def __init__(self, argv, env, log_path):
        self.p = launch(argv, env, log_path)
        self.log_path = self.p.log_path

    def log(self) -> str:
        return self.log_path.read_text(errors='replace')

    def alive(self) -> bool:
        return self.p.poll() is None

    def signal(self, sig=signal.SIGINT, timeout=TIMEOUT):
        if self.alive():
            self.p.send_signal(sig)
        try:
            return self.p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def kill_group(self):
        stop(self.p, timeout=0, sig=signal.SIGKILL)


@pytest.fixture
def procs():
    started = []
    yield started
    for p in reversed(started):
        if p.alive():
            p.signal(signal.SIGINT, timeout=10)
        p.kill_group()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def wait_for(predicate, timeout=TIMEOUT, step=0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return predicate()


def sim(procs, env, tmp_path, *params, name='sim', remaps=()):
    args = [installed_executable('sim_node'), *ros_args(remaps=remaps)]
    for p in params:
        args += ['-p', p]
    p = Proc(args, env, tmp_path / f'{name}.log')
    procs.append(p)
    return p


def live_view(procs, env, tmp_path, *args, name='live_view'):
    p = Proc([installed_executable('live_view'), *args], env, tmp_path / f'{name}.log')
    procs.append(p)
    return p


def rerun_server(procs, tmp_path, port, save=None, name='rerun_server'):
    args = [RERUN, '--serve-grpc', '--bind', '127.0.0.1', '--port', port]
    if save:
        args += ['--save', save]
    p = Proc(args, dict(os.environ), tmp_path / f'{name}.log')
    procs.append(p)
    assert wait_for(lambda: port_open(port) or not p.alive()), p.log()
    assert p.alive(), p.log()
    return p


def port_open(port, host='127.0.0.1'):
    try:
        with socket.create_connection((host, port), timeout=0.3):
            return True
    except OSError:
        return False


class Probe:
    """A test node: the sim's clock, subscriber counts, parameter sets."""

    def __init__(self, context, sim_name='sim_node'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter_client import AsyncParameterClient
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        self.node = rclpy.create_node('live_view_probe', context=context)
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.node)
        self.clock = None
        self.node.create_subscription(
            Clock, ifc.CLOCK, self._on_clock,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.params = AsyncParameterClient(self.node, sim_name)

    def _on_clock(self, msg):
        self.clock = msg.clock.sec + msg.clock.nanosec * 1e-9

    def spin(self, predicate, timeout=TIMEOUT):
        return spin_until(self.ex, predicate, timeout)

    def subscribers(self, topic=f'/{ifc.DTE_BATCH}'):
        return self.node.count_subscribers(topic)

    def sim_time_passes(self, seconds, timeout=TIMEOUT):
        assert self.spin(lambda: self.clock is not None, timeout), 'no /clock'
        t0 = self.clock
        return self.spin(lambda: self.clock >= t0 + seconds, timeout)

    def set(self, **values):
        from rclpy.parameter import Parameter
        assert self.spin(self.params.services_are_ready), 'sim parameter services'
        fut = self.params.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        assert self.spin(fut.done), 'set_parameters got no answer'
        assert all(r.successful for r in fut.result().results), fut.result()

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()


@pytest.fixture
def probe(rclpy_context):
    p = Probe(rclpy_context)
    yield p
    p.close()


def rrd_chunks(path, static=False):
    from rerun.chunk import RrdReader
    return [c for c in RrdReader(path).stream().to_chunks() if c.is_static == static]


def rrd_rows(path):
    rows = {}
    for c in rrd_chunks(path):
        rows[c.entity_path] = rows.get(c.entity_path, 0) + c.num_rows
    return rows


def rrd_entities(path):
    """Every data entity (temporal and static) of the recording, not the blueprint's."""
    return {c.entity_path for c in rrd_chunks(path) + rrd_chunks(path, static=True)
            if not c.entity_path.startswith('/__')}


def rrd_texts(path, entity_prefix='/events'):
    out = []
    for c in rrd_chunks(path):
        if c.entity_path.startswith(entity_prefix):
            b = c.to_record_batch()
            for col in b.schema.names:
                if col.endswith(':text'):
                    out += [(c.entity_path, x) for x in b.column(col).to_pylist()]
    return [(e, x[0] if isinstance(x, list) else x) for e, x in out]


def rrd_times(path, entity, timeline='sim_time'):
    import pyarrow as pa
    out = []
    for c in rrd_chunks(path):
        if c.entity_path == entity and timeline in c.timeline_names:
            col = c.to_record_batch().column(timeline)
            assert pa.types.is_duration(col.type), f'{timeline} is {col.type}'
            out += col.cast(pa.int64()).to_pylist()
    return np.array(sorted(out)) * 1e-9


def receiving(probe, view):
    """
    Wait (spinning the probe) until live_view logs its first dte_batch and reads the parameters.

    A change of the sim's parameters before that read has no old value to show.
    """
    ok = probe.spin(lambda: ('receiving /' in view.log() and 'parameters of /' in view.log())
                    or not view.alive())
    assert ok and view.alive(), view.log()
    return True


def the_line(text: str) -> str:
    lines = [x for x in text.splitlines() if x.strip()]
    assert len(lines) == 1, f'expected one line, got {lines!r}'
    return lines[0]


# ------------------------------------------------------------------------------- pure parts
def test_minmax_bins_keep_every_peak_and_order_by_time():
    from gear_rig_sim.viz.rerun_map import minmax_bins
    rng = np.random.default_rng(1)
    t = np.arange(10_007) * 1e-5
    v = rng.normal(size=t.size)
    v[4321] = 50.0
    v[9999] = -50.0
    tb, vb = minmax_bins(t, v, 16)
    assert tb.size == 2 * (10_007 // 16 + 1)
    assert np.all(np.diff(tb) >= 0)
    assert vb.max() == 50.0 and vb.min() == -50.0
    for k in range(0, 10_000, 16):                # every bin's extremes survive
        block = v[k:k + 16]
        sel = (tb >= t[k]) & (tb <= t[min(k + 15, t.size - 1)])
        assert set(vb[sel]) == {block.min(), block.max()}


def test_joint_state_fields_read_what_rclpy_serialized():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from gear_rig_sim.common.cdr import joint_state_fields
    for frame, names, n in (('', [], 0), ('map', ['clutch_in'], 1),
                            ('x' * 7, list(ifc.JOINT_NAMES), 4)):
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = 3, 40, frame
        m.name = names
        m.position = [0.5 * i for i in range(n)]
        m.velocity = [1.0] * (n // 2)
        stamp, got_names, pos, vel, eff = joint_state_fields(serialize_message(m))
        assert stamp == 3_000_000_040 and got_names == names
        assert list(pos) == list(m.position) and list(vel) == list(m.velocity) and eff.size == 0
    with pytest.raises(ValueError):
        joint_state_fields(serialize_message(m)[:30])


def test_the_mapping_and_live_view_import_no_rclpy_in_the_mapping():
    import ast
    root = REPO / 'gear_rig_sim'
    for path in [root / 'viz' / f'{m}.py' for m in ('rerun_map', 'rerun_layout',
                                                    'rerun_pictures', 'spectra_map', 'viewer')]:
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ''] if isinstance(node, ast.ImportFrom) and not node.level
                     else [])
            assert not any(n.split('.')[0] == 'rclpy' or n.endswith('_msgs') for n in names)
    text = (root / 'cli' / 'replay.py').read_text()
    assert 'RigMap' in text and 'send_columns' not in text, 'replay must log through RigMap'


def test_bad_options_exit_2_with_one_line(ros_env, tmp_path):
    exe = str(installed_executable('live_view'))
    (tmp_path / 'file').write_text('x')
    cases = [([], 'nothing to show'),
             (['--save', str(tmp_path / 'file' / 'x.rrd')], str(tmp_path / 'file' / 'x.rrd')),
             (['--serve-web', '--bind', 'localhost'], '--bind localhost'),
             (['--connect', 'http://127.0.0.1:1/x'], '--connect'),
             (['--save', str(tmp_path / 'a.rrd'), '--teeth', '0'], '--teeth 0')]
    for args, expected in cases:
        r = subprocess.run([exe, *args], env=ros_env, capture_output=True, text=True,
                           timeout=TIMEOUT)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        line = the_line(r.stderr)
        assert line.startswith('live_view: error:') and expected in line, (args, line)


# ------------------------------------------------------------------------------- --save
def test_save_against_a_running_sim_holds_dte_clutch_angles_and_the_parameter_event(
        procs, probe, ros_env, tmp_path):
    rrd = tmp_path / 'live.rrd'
    sim(procs, ros_env, tmp_path, 'clutch_config:=CB', 'excitation:=driver')
    assert probe.sim_time_passes(0.2), procs[0].log()
    view = live_view(procs, ros_env, tmp_path, '--save', rrd)
    assert receiving(probe, view)
    assert probe.sim_time_passes(0.3), view.log()
    t_first = probe.clock
    probe.set(mesh_frequency=1234.5)
    assert probe.sim_time_passes(0.5)
    t_last = probe.clock
    assert view.signal(signal.SIGINT) == 0, view.log()
    assert 'stopped after' in view.log()

    rows = rrd_rows(rrd)
    for entity in ['/dte/dte', '/dte/backlash_pos', '/dte/mesh_state', '/mesh_frequency',
                   '/clutch/engaged/clutch_in', '/clutch/engaged/clutch_out',
                   '/gears/gear1', '/parameters'] + [f'/angles/{j}' for j in ifc.JOINT_NAMES]:
        assert rows.get(entity), f'{entity} missing: {sorted(rows)}'
    dte = rrd_times(rrd, '/dte/dte')
    # the sim time covered: from before the parameter set to after it, every step (real time
    # is below --max-dte-rate, so nothing is decimated) and no batch lost
    assert dte[0] <= t_first and dte[-1] >= t_last - 0.05, (dte[0], dte[-1], t_first, t_last)
    assert dte.size == round((dte[-1] - dte[0]) / 1e-5) + 1
    for j in ifc.JOINT_NAMES:
        a = rrd_times(rrd, f'/angles/{j}')
        assert a[0] <= t_first and a[-1] >= t_last - 0.05
    texts = rrd_texts(rrd)
    assert ('/events/parameters', 'mesh_frequency: 1000 -> 1234.5') in texts, texts
    assert any(e == '/events/sim' and 'parameter revision 1' in x for e, x in texts), texts
    [table] = [x for e, x in rrd_texts(rrd, '/parameters')][-1:]
    assert '| `mesh_frequency` | `1234.5` |' in table and '| `clutch_config` | `\'CB\'` |' \
        in table
    from rerun.chunk import RrdReader
    assert RrdReader(rrd).blueprints(), 'no blueprint in the .rrd'


def test_remaps_reach_the_hidden_intake_node_that_reads_the_rig(
        procs, probe, ros_env, tmp_path):
    """The rig's readers sit on a node of their own; ``-r`` remaps still decide what it reads."""
    rrd = tmp_path / 'live.rrd'
    sim(procs, ros_env, tmp_path, 'clutch_config:=CI', remaps=['dte_bundle:=dte_elsewhere'])
    view = live_view(procs, ros_env, tmp_path, '--save', rrd, '--ros-args', '-r',
                     '__node:=viewer_a', '-r', '/dte_bundle:=/dte_elsewhere')
    assert receiving(probe, view)

    def names():
        return {n for n, _ in probe.node.get_node_names_and_namespaces()}

    def readers():
        return {i.node_name for i in probe.node.get_subscriptions_info_by_topic('/dte_elsewhere')}
    assert probe.spin(lambda: {'viewer_a', '_viewer_a_intake'} <= names()), names()
    assert probe.spin(lambda: readers() == {'_viewer_a_intake'}), readers()
    assert probe.sim_time_passes(0.2), view.log()
    assert view.signal(signal.SIGINT) == 0, view.log()
    dte = rrd_times(rrd, '/dte/dte')
    assert dte.size > 0.2 / 1e-5 and dte.size == round((dte[-1] - dte[0]) / 1e-5) + 1


def test_a_reset_and_a_clutch_change_are_marked_events_and_break_the_series(
        procs, probe, ros_env, tmp_path, rclpy_context):
    from std_srvs.srv import Trigger
    rrd = tmp_path / 'events.rrd'
    sim(procs, ros_env, tmp_path, 'clutch_config:=CB', 'excitation:=driver')
    view = live_view(procs, ros_env, tmp_path, '--save', rrd)
    assert receiving(probe, view)
    assert probe.sim_time_passes(0.3), view.log()
    reset = probe.node.create_client(Trigger, '/sim_node/reset')
    assert reset.wait_for_service(timeout_sec=TIMEOUT)
    fut = reset.call_async(Trigger.Request())
    assert probe.spin(fut.done) and fut.result().success
    assert probe.sim_time_passes(0.2)
    probe.set(clutch_config='CO')
    assert probe.sim_time_passes(0.3)
    assert view.signal(signal.SIGINT) == 0, view.log()
    texts = rrd_texts(rrd)
    reinit = [x for e, x in texts if e == '/events/sim' and 're-initialised' in x]
    assert len(reinit) == 2, texts
    assert 'epoch 1' in reinit[0] and 'clutch_config changed to CO' in reinit[1], reinit
    assert ('/events/parameters', "clutch_config: 'CB' -> 'CO'") in texts
    # a Clear on the DTE series at each re-initialisation: Rerun's plots draw it as a gap
    clears = [c for c in rrd_chunks(rrd) if c.entity_path == '/dte/dte'
              and any('Clear' in n for n in c.to_record_batch().schema.names)]
    assert len(clears) == 2, [c.to_record_batch().schema.names for c in rrd_chunks(rrd)
                              if c.entity_path == '/dte/dte'][:3]


# ------------------------------------------------------------------------------- --connect
@pytest.mark.parametrize('mode', ['retry', 'exit'])
def test_connect_to_a_real_server_survives_or_exits_when_it_is_killed(
        procs, probe, ros_env, tmp_path, mode):
    port = free_port()
    first = tmp_path / 'server1.rrd'
    server = rerun_server(procs, tmp_path, port, save=first)
    sim(procs, ros_env, tmp_path)
    view = live_view(procs, ros_env, tmp_path, '--connect', f'rerun+http://127.0.0.1:{port}/proxy',
                     '--on-viewer-lost', mode)
    assert wait_for(lambda: 'streaming to viewer' in view.log() or not view.alive()), view.log()
    # it streams: the server writes what it receives
    assert wait_for(lambda: first.exists() and first.stat().st_size > 200_000), view.log()
    server.kill_group()                      # SIGKILL to the group: the real server is gone
    assert wait_for(lambda: not port_open(port))
    assert wait_for(lambda: ' lost: ' in view.log() or not view.alive()), view.log()
    if mode == 'exit':
        code = view.p.wait(timeout=TIMEOUT)
        assert code == 3, view.log()
        assert 'exiting with code 3' in view.log()
        return
    assert view.alive(), view.log()
    assert probe.sim_time_passes(1.0)
    assert view.alive(), view.log()
    assert view.log().count(' lost: ') == 1, view.log()        # said once
    second = tmp_path / 'server2.rrd'
    server2 = rerun_server(procs, tmp_path, port, save=second, name='rerun_server2')
    assert wait_for(lambda: 'viewer back' in view.log() or not view.alive()), view.log()
    assert wait_for(lambda: second.exists() and second.stat().st_size > 200_000), view.log()
    assert view.signal(signal.SIGINT) == 0, view.log()
    assert server2.signal(signal.SIGINT) is not None
    rows = rrd_rows(second)
    assert rows.get('/dte/dte') and rows.get('/angles/gear1'), sorted(rows)
    static = {c.entity_path for c in rrd_chunks(second, static=True)}
    assert '/dte/dte' in static, 'the styles were not sent again to the new server'
    assert any('viewer back' in x for _, x in rrd_texts(second, '/events/view'))


def test_a_viewer_that_is_never_there_is_reported_once_and_the_file_still_written(
        procs, probe, ros_env, tmp_path):
    rrd = tmp_path / 'alone.rrd'
    port = free_port()
    sim(procs, ros_env, tmp_path)
    view = live_view(procs, ros_env, tmp_path, '--connect', f'rerun+http://127.0.0.1:{port}/proxy',
                     '--save', rrd)
    assert receiving(probe, view)
    assert probe.sim_time_passes(1.5), view.log()
    assert view.alive() and view.log().count('no viewer at') == 1, view.log()
    assert view.signal(signal.SIGINT) == 0, view.log()
    assert rrd_rows(rrd).get('/dte/dte')


# ------------------------------------------------------------------------------- exposure
def listening(port):
    """Local addresses listening on TCP ``port`` (from /proc/net/tcp and tcp6)."""
    out = []
    for name in ('tcp', 'tcp6'):
        try:
            lines = Path(f'/proc/net/{name}').read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            addr, p = f[1].rsplit(':', 1)
            if int(p, 16) == port and f[3] == '0A':           # 0A = LISTEN
                if name == 'tcp':
                    out.append(socket.inet_ntop(socket.AF_INET, bytes.fromhex(addr)[::-1]))
                else:
                    raw = bytes.fromhex(addr)
                    out.append(socket.inet_ntop(socket.AF_INET6, b''.join(
                        raw[i:i + 4][::-1] for i in range(0, 16, 4))))
    return out


def non_loopback_address():
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(('192.0.2.1', 9))                       # no packet is sent
            addr = s.getsockname()[0]
        return None if addr.startswith('127.') else addr
    except OSError:
        return None


def test_serve_web_listens_on_loopback_only_by_default(procs, ros_env, tmp_path):
    import urllib.request
    grpc, web = free_port(), free_port()
    view = live_view(procs, ros_env, tmp_path, '--serve-web', '--port', grpc, '--web-port', web)
    assert wait_for(lambda: (port_open(grpc) and port_open(web)) or not view.alive()), view.log()
    assert wait_for(lambda: 'streaming to viewer' in view.log()), view.log()
    assert set(listening(grpc)) == {'127.0.0.1'}, listening(grpc)
    assert set(listening(web)) == {'127.0.0.1'}, listening(web)
    with urllib.request.urlopen(f'http://127.0.0.1:{web}/', timeout=10) as r:
        assert r.status == 200
    other = non_loopback_address()
    if other:
        assert not port_open(grpc, other) and not port_open(web, other)
    assert view.signal(signal.SIGINT) == 0, view.log()
    # the web viewer's server ends with the node, the whole process group
    assert wait_for(lambda: not port_open(grpc) and not port_open(web)), listening(grpc)


def test_bind_all_interfaces_only_when_asked(procs, ros_env, tmp_path):
    grpc, web = free_port(), free_port()
    view = live_view(procs, ros_env, tmp_path, '--serve-web', '--port', grpc, '--web-port', web,
                     '--bind', '0.0.0.0')
    assert wait_for(lambda: port_open(grpc) or not view.alive()), view.log()
    assert set(listening(grpc)) == {'0.0.0.0'}
    assert wait_for(lambda: 'open to the network' in view.log()), view.log()
    assert view.signal(signal.SIGINT) == 0, view.log()


# ------------------------------------------------------------------------------- parity
@pytest.fixture(scope='module')
def recorded_run(tmp_path_factory, ros_domain_id):
    """
    Record one run of the sim with recorder_node, show it live (--save) and replay it.

    The sweep points are fake ones published from here.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from gear_rig_sim.common.ros_domain import isolated_env
    tmp = tmp_path_factory.mktemp('parity')
    env = isolated_env(ros_domain_id)
    started = []
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    probe = Probe(context)
    try:
        topics = [f'/{t}' for t in (ifc.JOINT_STATES, ifc.MESH_STATE, ifc.CLUTCH_STATES,
                                    ifc.CLUTCH_ENGAGED, ifc.DTE_BATCH)]
        topics += [ifc.CLOCK, ifc.DIAGNOSTICS, '/parameter_events']
        rec = Proc([installed_executable('recorder_node'), '--ros-args',
                    '-p', f'output:={tmp / "bag"}', '-p', 'discovery_period:=0.1',
                    '-p', 'diagnostics_period:=0.2',
                    '-p', f'topics:={topics!r}'], env, tmp / 'recorder.log')
        started.append(rec)
        view = Proc([installed_executable('live_view'), '--save', tmp / 'live.rrd'], env,
                    tmp / 'live_view.log')
        started.append(view)
        assert wait_for(lambda: 'live view of' in view.log() or not view.alive()), view.log()
        simp = Proc([installed_executable('sim_node'), '--ros-args', '-p', 'clutch_config:=CI',
                     '-p', 'excitation:=driver'], env, tmp / 'sim.log')
        started.append(simp)
        assert probe.spin(lambda: probe.subscribers() >= 1 and probe.subscribers(
            f'/{ifc.DTE_BUNDLE}') >= 1), rec.log() + view.log()
        assert receiving(probe, view)
        # and the recorder too (then its /parameter_events is matched with the sim as well)
        from diagnostic_msgs.msg import DiagnosticArray
        seen = []

        def on_diag(msg):
            for st in msg.status:
                vals = {kv.key: kv.value for kv in st.values}
                if st.name.startswith('recorder_node') and \
                        int(vals.get(f'messages /{ifc.DTE_BATCH}', 0)) > 0:
                    seen.append(True)
        probe.node.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, on_diag, 10)
        assert probe.spin(lambda: bool(seen)), rec.log()
        assert probe.sim_time_passes(0.2)
        probe.set(mesh_frequency=1500.0)
        pub = probe.node.create_publisher(JointState, f'/{ifc.SWEEP_ODTE}', QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE))
        assert probe.spin(lambda: pub.get_subscription_count() >= 2)
        for i, (direction, fm, odte) in enumerate([('up', 1000.0, 1e-6), ('up', 1500.0, 2e-6),
                                                   ('down', 1500.0, 2.5e-6)]):
            m = JointState()
            m.header.stamp.sec = int(probe.clock)
            m.name, m.position, m.velocity = [f'{direction}_{i}'], [odte], [fm]
            pub.publish(m)
        assert probe.sim_time_passes(0.5)
        assert view.signal(signal.SIGINT) == 0, view.log()
        assert rec.signal(signal.SIGINT) == 0, rec.log()
        assert simp.signal(signal.SIGINT) == 0, simp.log()
        replayed = tmp / 'replayed.rrd'
        r = subprocess.run([str(installed_executable('replay')), str(tmp / 'bag'), '-o',
                            str(replayed)], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout + r.stderr
    finally:
        probe.close()
        context.try_shutdown()
        for p in reversed(started):
            if p.alive():
                p.signal(signal.SIGINT, timeout=10)
            p.kill_group()
    return tmp


def test_replay_of_the_bag_has_the_entities_of_the_live_view_of_the_same_run(recorded_run):
    live = rrd_entities(recorded_run / 'live.rrd')
    replayed = rrd_entities(recorded_run / 'replayed.rrd')
    assert live == replayed, (f'live only: {sorted(live - replayed)}; '
                              f'replay only: {sorted(replayed - live)}')
    for entity in ('/dte/dte', '/clutch/engaged/clutch_in', '/angles/gear2', '/sweep/odte/up',
                   '/sweep/odte/down', '/sweep/plot/up', '/gears/mesh', '/events/parameters',
                   '/events/sim', '/events/view', '/parameters'):
        assert entity in live, entity
    # the same parameter event, from the live /parameter_events and from the bag's copy (the
    # old value is known to the replay only if the bag caught the sim declaring its parameters).
    # A view (live, or the bag) that caught the sim declaring mesh_frequency (one parameter
    # event per declared parameter, before the view read the parameters) also shows that
    # declaration, with no old value: it is left out here.
    declared = 'mesh_frequency: ? -> 1000'
    live_events = [x for e, x in rrd_texts(recorded_run / 'live.rrd')
                   if 'mesh_frequency:' in x and x != declared]
    replay_events = [x for e, x in rrd_texts(recorded_run / 'replayed.rrd')
                     if 'mesh_frequency:' in x and x != declared]
    assert live_events == ['mesh_frequency: 1000 -> 1500'], live_events
    assert replay_events in (live_events, ['mesh_frequency: ? -> 1500']), replay_events


# ------------------------------------------------------------------------------- replay input
def replay(*args):
    return subprocess.run([str(installed_executable('replay')), *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def test_replay_of_a_killed_or_corrupt_bag_exits_2_with_one_line_saying_recover(
        recorded_run, tmp_path):
    import shutil
    [mcap] = sorted((recorded_run / 'bag').glob('*.mcap'))
    data = mcap.read_bytes()
    cut = tmp_path / 'killed'
    cut.mkdir()
    shutil.copy(recorded_run / 'bag' / 'metadata.yaml', cut)
    (cut / mcap.name).write_bytes(data[:len(data) * 2 // 3])      # no footer, a chunk cut
    bad = tmp_path / 'corrupt'
    bad.mkdir()
    shutil.copy(recorded_run / 'bag' / 'metadata.yaml', bad)
    # zeros inside the largest chunk (the middle of the file may fall between two chunks, on
    # message indexes that a reader with the summary never needs)
    from mcap.reader import make_reader
    with open(mcap, 'rb') as fh:
        chunk = max(make_reader(fh).get_summary().chunk_indexes, key=lambda c: c.chunk_length)
    mangled = bytearray(data)
    n = min(4096, chunk.chunk_length // 4)
    mid = chunk.chunk_start_offset + chunk.chunk_length // 2
    mangled[mid:mid + n] = bytes(n)
    (bad / mcap.name).write_bytes(bytes(mangled))
    for bag in (cut, bad):
        r = replay(bag, '-o', tmp_path / f'{bag.name}.rrd')
        assert r.returncode == 2, (bag, r.stdout, r.stderr)
        line = the_line(r.stderr)
        assert str(bag / mcap.name) in line and 'recover' in line, line


def test_replay_bad_inputs_exit_2_with_one_line_naming_the_input(recorded_run, tmp_path):
    bag = recorded_run / 'bag'
    r = replay(bag, '-o', tmp_path / 'a.rrd', '--teeth', '0')
    assert r.returncode == 2 and '--teeth 0' in the_line(r.stderr), r.stderr
    missing = tmp_path / 'no_such.csv'
    r = replay(bag, '-o', tmp_path / 'b.rrd', '--sweep-csv', missing)
    assert r.returncode == 2 and str(missing) in the_line(r.stderr), r.stderr
    (tmp_path / 'plain').write_text('x')
    out = tmp_path / 'plain' / 'out.rrd'
    r = replay(bag, '-o', out)
    assert r.returncode == 2 and str(out) in the_line(r.stderr), r.stderr
    assert not list(tmp_path.glob('*.rrd')), 'nothing is written on bad input'
