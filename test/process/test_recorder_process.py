"""
The installed recorder_node, recover and replay as processes.

The recorder runs under SIGINT / SIGTERM / SIGKILL and storage faults, fed from this process;
recover and replay run on bags recorded in process.
"""
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from helpers import installed_executable, launch, spin_until
from recording import (ALL_SIM_TOPICS, RIG, TICKS, TIMEOUT, make_recorder, raw_messages,
                       read_with_rosbags)

from gear_rig_sim import bag as bagmod
from gear_rig_sim.common import interface as ifc


# ------------------------------------------------------------------------------- processes
class FakeRig:
    """Publishes stamped JointStates (position[0] = index) and /clock from this process."""

    def __init__(self, context):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from diagnostic_msgs.msg import DiagnosticArray
        self.node = rclpy.create_node('fake_rig', context=context)
        self.js = self.node.create_publisher(JointState, '/joint_states', 1000)
        self.clock = self.node.create_publisher(Clock, '/clock', 10)
        self.status = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.node)
        self.sent = 0

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name.startswith('recorder_node'):
                self.status = {kv.key: kv.value for kv in st.values}

    def recorded(self, topic='/joint_states'):
        return int(self.status.get(f'messages {topic}', -1))

    def wait_subscribed(self, timeout=TIMEOUT):
        return spin_until(self.ex, lambda: self.node.count_subscribers('/joint_states') > 0
                          and self.node.count_subscribers('/clock') > 0
                          and self.recorded() >= 0 and self.recorded('/clock') >= 0, timeout)

    def publish(self, n):
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        for _ in range(n):
            i = self.sent
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod((i + 1) * 1_000_000, 1_000_000_000)
            m.name = list(ifc.JOINT_NAMES)
            m.position = [float(i), 0.0, 0.0, 0.0]
            self.js.publish(m)
            if i % 10 == 0:
                self.clock.publish(Clock(clock=m.header.stamp))
            self.sent += 1
            if i % 50 == 0:
                self.ex.spin_once(timeout_sec=0)

    def wait_recorded(self, n, timeout=TIMEOUT):
        return spin_until(self.ex, lambda: self.recorded() >= n, timeout)

    def destroy(self):
        self.ex.shutdown()
        self.node.destroy_node()


def start_recorder(ros_env, out, log_path, *params):
    args = [str(installed_executable('recorder_node')), '--ros-args', '-p', f'output:={out}',
            '-p', 'diagnostics_period:=0.1', '-p', 'discovery_period:=0.1']
    for p in params:
        args += ['-p', p]
    return launch(args, ros_env, log_path)


@pytest.fixture
def fake_rig(rclpy_context):
    rig = FakeRig(rclpy_context)
    yield rig
    rig.destroy()


@pytest.mark.parametrize('signum,split', [(signal.SIGINT, True), (signal.SIGTERM, False)])
def test_signal_closes_the_bag_cleanly_with_index_and_summary(fake_rig, ros_env, tmp_path, signum,
                                                              split):
    from mcap.reader import make_reader
    out = tmp_path / 'bag'
    extra = ['max_bag_size:=6000'] if split else []   # a file holds a few compressed chunks
    proc = start_recorder(ros_env, out, tmp_path / 'rec.log', 'chunk_size:=16384', *extra)
    try:
        assert fake_rig.wait_subscribed(), (tmp_path / 'rec.log').read_text()
        fake_rig.publish(1500)
        assert fake_rig.wait_recorded(1500), (fake_rig.status, (tmp_path / 'rec.log').read_text())
        proc.send_signal(signum)
        assert proc.wait(timeout=TIMEOUT) == 0, (tmp_path / 'rec.log').read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    files = bagmod.mcap_files(out)
    assert len(files) >= 3 if split else len(files) == 1
    meta = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['relative_file_paths'] == [f.name for f in files]
    for f, fmeta in zip(files, meta['files']):
        assert bagmod.has_footer(f)                  # every file closed with its index
        with open(f, 'rb') as fh:
            summary = make_reader(fh).get_summary()
        assert summary.chunk_indexes
        assert summary.statistics.message_count == fmeta['message_count']
    assert meta['message_count'] == sum(x['message_count'] for x in meta['files']) >= 1500
    msgs, _ = read_with_rosbags(out)
    assert [m.position[0] for _, m in msgs['/joint_states']] == list(range(1500))
    s = json.loads((out / 'summary.json').read_text())
    assert s['closed_cleanly'] and s['topics']['/joint_states']['messages'] == 1500
    assert s['dropped'] == 0
    assert 'closed' in (tmp_path / 'rec.log').read_text()


def count_messages_in_complete_chunks(path):
    """Independent of recover: read the damaged file chunk by chunk until the damage."""
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk
    n = 0
    with open(path, 'rb') as f:
        try:
            for record in StreamReader(f, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    n += sum(isinstance(r, Message) for r in breakup_chunk(record))
        except Exception:
            pass
    return n


def test_sigkill_then_recover_gets_back_every_message_of_every_complete_chunk(
        fake_rig, ros_env, tmp_path):
    out = tmp_path / 'bag'
    proc = start_recorder(ros_env, out, tmp_path / 'rec.log', 'chunk_size:=8192',
                          'chunk_interval:=0.0')
    try:
        assert fake_rig.wait_subscribed(), (tmp_path / 'rec.log').read_text()
        fake_rig.publish(3000)
        assert fake_rig.wait_recorded(3000), (fake_rig.status, (tmp_path / 'rec.log').read_text())
        # once the reorder buffer (reorder_window, 0.5 s) has passed the burst on, only the
        # chunk being filled and the last few /diagnostics are in memory
        assert spin_until(fake_rig.ex, lambda: int(fake_rig.status['reorder_buffered']) <= 10,
                          TIMEOUT), fake_rig.status
        status = fake_rig.status           # what the recorder held in memory just before the kill
        proc.kill()                                             # SIGKILL: no chance to close
        proc.wait(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        subprocess.run([str(Path(sys.executable).parent / 'fastdds'), 'shm', 'clean'],
                       capture_output=True, timeout=30)
    [mcap_file] = bagmod.mcap_files(out)
    assert not bagmod.has_footer(mcap_file)
    assert not (out / 'summary.json').exists()
    in_chunks = count_messages_in_complete_chunks(mcap_file)
    assert in_chunks > 0

    result = subprocess.run([str(installed_executable('recover')), str(out)], env=ros_env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
    assert bagmod.has_footer(mcap_file)
    assert (out / f'{mcap_file.name}.truncated').exists()
    msgs, (meta, _) = read_with_rosbags(out)
    got = [int(m.position[0]) for _, m in msgs['/joint_states']]
    clock_n = len(msgs.get('/clock', []))
    assert len(got) + clock_n + len(msgs.get('/diagnostics', [])) == in_chunks
    assert got == list(range(len(got)))                 # a prefix of what was sent, no holes
    # lost: only the chunk being filled and the messages waiting in the reorder buffer
    lost = 3000 - len(got)
    in_memory = int(status['chunk_pending']) + int(status['reorder_buffered'])
    assert 0 <= lost <= in_memory, (lost, status)
    assert meta.message_count == in_chunks
    m = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert {t['topic_metadata']['name']: t['message_count']
            for t in m['topics_with_message_count']}['/joint_states'] == len(got)
    s = json.loads((out / 'summary.json').read_text())
    assert s['closed_cleanly'] is False and s['topics']['/joint_states']['messages'] == len(got)


# ------------------------------------------------------------------------------- Rerun
def rrd_chunks(path):
    from rerun.chunk import RrdReader
    return [c for c in RrdReader(path).stream().to_chunks() if not c.is_static]


def rrd_rows(path):
    rows = {}
    for chunk in rrd_chunks(path):
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


def index_values(path, entity, timeline):
    import pyarrow as pa
    out = []
    for chunk in rrd_chunks(path):
        if chunk.entity_path == entity and timeline in chunk.timeline_names:
            col = chunk.to_record_batch().column(timeline)
            assert pa.types.is_duration(col.type), f'{timeline} is {col.type}, not a duration'
            out += col.cast(pa.int64()).to_pylist()
    return out


def write_sweep_csv(path, points):
    from gear_rig_sim.sweep.results import CSV_COLUMNS
    import csv
    with open(path, 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=CSV_COLUMNS, restval='0')
        w.writeheader()
        for i, (direction, fm, odte) in enumerate(points):
            w.writerow({'direction': direction, 'point': i, 'mesh_frequency_hz': fm,
                        'odte_m': odte, 'status': 'ok'})


def test_replay_writes_an_rrd_with_the_blueprint_entities_and_sample_counts(sim_bag, tmp_path):
    from rerun.chunk import RrdReader
    grid = [1000.0 * 1.1 ** k for k in range(8)]
    points = [('up', f, 1e-7 * (1 + k)) for k, f in enumerate(grid)]
    points += [('down', f, 2e-7 * (1 + k)) for k, f in reversed(list(enumerate(grid)))][:7]
    write_sweep_csv(tmp_path / 'sweep.csv', points)
    out = tmp_path / 'run.rrd'
    result = subprocess.run([str(installed_executable('replay')), str(sim_bag.out), '-o', str(out),
                             '--sweep-csv', str(tmp_path / 'sweep.csv')],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
    rows = rrd_rows(out)
    steps = TICKS * 1000                        # steps_per_tick = 1000: the full-rate DTE
    assert rows['/dte/dte'] == steps
    assert rows['/dte/backlash_pos'] == rows['/dte/backlash_neg'] == TICKS
    assert rows['/dte/mesh_state'] == TICKS
    assert rows['/mesh_frequency'] == TICKS
    for joint in ifc.JOINT_NAMES:
        assert rows[f'/angles/{joint}'] == TICKS
    for clutch in ('clutch_in', 'clutch_out'):
        assert rows[f'/clutch/engaged/{clutch}'] == TICKS
    assert rows['/sweep/odte/up'] == 8 and rows['/sweep/odte/down'] == 7
    assert rows['/gears/gear1'] == rows['/gears/gear2'] == rows['/gears/mesh'] == TICKS
    # the timeline is sim time as a duration, ending at the last tick
    dte_times = index_values(out, '/dte/dte', 'sim_time')
    assert max(dte_times) == TICKS * 10_000_000 and min(dte_times) == 10_000
    assert RrdReader(out).blueprints(), 'no blueprint in the .rrd'
    assert 'full rate' in result.stdout

    # decimated for display: every k-th sample, k printed
    out2 = tmp_path / 'decimated.rrd'
    result = subprocess.run([str(installed_executable('replay')), str(sim_bag.out),
                             '-o', str(out2), '--max-dte-points', '10000'],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert rrd_rows(out2)['/dte/dte'] == 10_000 and 'every 6th' in result.stdout
    assert '/sweep/odte/up' not in rrd_rows(out2)


def test_rerun_mcap_convert_of_a_recorded_bag_plots_with_names_on_a_duration_timeline(
        sim_bag, tmp_path):
    rerun = Path(sys.executable).parent / 'rerun'
    [mcap_file] = bagmod.mcap_files(sim_bag.out)
    out = tmp_path / 'converted.rrd'
    result = subprocess.run([str(rerun), 'mcap', 'convert', str(mcap_file), '-o', str(out),
                             '--timeline-type', 'duration'], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    rows = rrd_rows(out)
    for topic in ('joint_states', 'mesh_state', 'clutch_states', 'clutch_engaged'):
        assert rows[f'/{topic}/position'] == TICKS, topic
    times = index_values(out, '/joint_states/position', 'message_log_time')
    assert max(times) == TICKS * 10_000_000            # sim time, not a 1970 date
    names = {}
    for chunk in rrd_chunks(out):
        batch = chunk.to_record_batch()
        if 'SeriesLines:names' in batch.schema.names:
            names[chunk.entity_path] = batch.column('SeriesLines:names')[0].as_py()
    assert names['/joint_states/position'] == list(ifc.JOINT_NAMES)
    assert names['/mesh_state/position'] == list(ifc.MESH_NAMES)
    assert names['/clutch_engaged/position'] == ['clutch_in', 'clutch_out']


def test_recorder_refuses_an_existing_output_and_a_bad_compression(ros_env, tmp_path):
    (tmp_path / 'taken').mkdir()
    (tmp_path / 'taken' / 'file').write_text('x')
    for param in (f'output:={tmp_path / "taken"}', 'compression:=bzip2'):
        result = subprocess.run([str(installed_executable('recorder_node')), '--ros-args',
                                 '-p', f'output:={tmp_path / "new"}', '-p', param],
                                env=ros_env, capture_output=True, text=True, timeout=30)
        assert result.returncode == 2, result.stdout + result.stderr
        assert 'recorder_node: error:' in result.stderr
    assert 'already exists' in subprocess.run(
        [str(installed_executable('recorder_node')), '--ros-args', '-p',
         f'output:={tmp_path / "taken"}'], env=ros_env, capture_output=True, text=True,
        timeout=30).stderr


@pytest.fixture(scope='module')
def bad_inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp('bad_inputs')
    (d / 'regular').write_text('x')
    (d / 'wrong_key.yaml').write_text('recorder_nod:\n  ros__parameters:\n    chunk_size: 4096\n')
    (d / 'unknown.yaml').write_text('recorder_node:\n  ros__parameters:\n    chunk_sise: 4096\n')
    (d / 'malformed.yaml').write_text('recorder_node: [\n')
    return d


# (what the user gives, what the one line must name)
BAD_INPUTS = [
    (['-p', 'chunk_size:=0'], 'chunk_size: 0 must be >= 1024'),
    (['-p', 'chunk_size:=abc'], 'chunk_size: expected an integer'),
    (['-p', 'f_strat:=1'], 'f_strat: unknown parameter'),
    (['-p', 'compression:=bzip2'], 'compression:'),
    (['-p', 'reorder_window:=-1.0'], 'reorder_window:'),
    (['--params-file', '{d}/wrong_key.yaml'], 'wrong_key.yaml: has no section for /recorder_node'),
    (['--params-file', '{d}/unknown.yaml'], 'chunk_sise: unknown parameter'),
    (['--params-file', '{d}/malformed.yaml'], 'malformed.yaml: not valid YAML'),
    (['--params-file', '{d}/missing.yaml'], 'missing.yaml: No such file'),
    (['-p', 'output:={d}/regular/bag'], 'output: cannot create'),     # under a regular file
    (['-p', 'output:=/proc/gear_rig_sim_bag'], 'output: cannot create'),   # not writable
    (['-p', 'output:={d}/regular'], 'output: '),                    # an existing file
]


@pytest.mark.parametrize('args,named', BAD_INPUTS,
                         ids=[a[-1].split('/')[-1] for a, _ in BAD_INPUTS])
def test_bad_input_exits_2_with_one_line_naming_it(ros_env, bad_inputs, tmp_path, args, named):
    args = [a.format(d=bad_inputs) for a in args]
    if not any(a.startswith('output:=') for a in args):
        args = ['-p', f'output:={tmp_path / "bag"}'] + args
    result = subprocess.run([str(installed_executable('recorder_node')), '--ros-args', *args],
                            env=ros_env, capture_output=True, text=True, timeout=30)
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('recorder_node: error: '), result.stderr
    assert named in lines[0], lines[0]
    assert 'Traceback' not in result.stdout + result.stderr
    assert not (tmp_path / 'bag').exists() or not any((tmp_path / 'bag').iterdir())


# ------------------------------------------------------------------------------- storage faults
def run_until_storage_fault(fake_rig, ros_env, out, log_path, *params, preexec_fn=None,
                            when_recording=None, limit=60_000):
    """Record the fake rig into ``out`` until the recorder exits; returns (code, stderr)."""
    args = [str(installed_executable('recorder_node')), '--ros-args', '-p', f'output:={out}',
            '-p', 'diagnostics_period:=0.1', '-p', 'discovery_period:=0.1',
            '-p', 'chunk_size:=16384', '-p', 'chunk_interval:=0.0', '-p', 'reorder_window:=0.1']
    for p in params:
        args += ['-p', p]
    with open(log_path, 'w') as log, open(f'{log_path}.err', 'w') as err:
        proc = subprocess.Popen(args, env=ros_env, stdout=log, stderr=err,
                                preexec_fn=preexec_fn)
    try:
        assert fake_rig.wait_subscribed(), Path(f'{log_path}.err').read_text()
        if when_recording:
            when_recording()
        while proc.poll() is None and fake_rig.sent < limit:
            fake_rig.publish(200)
            fake_rig.ex.spin_once(timeout_sec=0.005)
        code = proc.wait(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return code, Path(f'{log_path}.err').read_text()


def check_fault_bag(out, errno_name, stderr, ros_env):
    """
    Check exit 4's promises.

    They are: one line, summary.json with the reason and the counts, metadata.yaml, and every
    message the summary counts in the bag readable (rosbags), a prefix of what was sent, in
    order: at once if the line says the bag is closed and readable, after `recover` if it says
    that is needed (the last file is then cut at its last whole record).
    """
    lines = [ln for ln in stderr.splitlines() if ln.startswith('recorder_node: error:')]
    assert len(lines) == 1 and f'({errno_name})' in lines[0], stderr
    s = json.loads((out / 'summary.json').read_text())
    fault = s['storage_fault']
    assert fault['errno'] == errno_name and fault['reason'] and s['closed_cleanly'] is False
    m = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert m['message_count'] == s['messages_in_bag']
    if fault['needs_recover']:
        assert f'run `recover {out}`' in lines[0]
        [last] = [f for f in bagmod.mcap_files(out) if not bagmod.has_footer(f)]
        assert count_messages_in_complete_chunks(last) == sum(
            x['message_count'] for x in m['files'] if x['path'] == last.name)
        r = subprocess.run([str(installed_executable('recover')), str(out)], env=ros_env,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
    else:
        assert 'closed and readable' in lines[0]
    msgs, (meta, _) = read_with_rosbags(out)
    got = [int(m.position[0]) for _, m in msgs['/joint_states']]
    assert len(got) > 100 and got == list(range(len(got)))
    assert s['topics']['/joint_states']['in_bag'] == len(got)
    assert meta.message_count == s['messages_in_bag'] == sum(len(v) for v in msgs.values())
    for f in bagmod.mcap_files(out):
        assert bagmod.has_footer(f)
    return s


def test_a_file_size_limit_stops_the_recorder_with_exit_4_and_a_readable_bag(
        fake_rig, ros_env, tmp_path):
    import resource
    out = tmp_path / 'bag'

    def limit():      # what `ulimit -f` does; the write beyond it raises SIGXFSZ and EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))
    code, stderr = run_until_storage_fault(fake_rig, ros_env, out, tmp_path / 'rec.log',
                                           preexec_fn=limit)
    assert code == 4, stderr + (tmp_path / 'rec.log').read_text()
    s = check_fault_bag(out, 'EFBIG', stderr, ros_env)
    assert (out / 'bag_0.mcap').stat().st_size <= 300_000
    assert s['storage_fault']['messages_not_written'] >= s['storage_fault'][
        'messages_lost_in_writer'] > 0


def test_a_split_file_that_cannot_be_created_stops_with_exit_4_and_keeps_the_closed_files(
        fake_rig, ros_env, tmp_path):
    out = tmp_path / 'bag'

    def block_next_file():  # root ignores permissions: the next file's name is taken instead
        assert spin_until(fake_rig.ex, (out / 'bag_0.mcap').exists, TIMEOUT)
        (out / 'bag_1.mcap').mkdir()
    code, stderr = run_until_storage_fault(fake_rig, ros_env, out, tmp_path / 'rec.log',
                                           'max_bag_size:=40000', when_recording=block_next_file)
    assert code == 4, stderr + (tmp_path / 'rec.log').read_text()
    s = check_fault_bag(out, 'EISDIR', stderr, ros_env)
    assert s['files'] == ['bag_0.mcap'] and s['storage_fault']['operation'] == 'split'


@pytest.fixture
def small_filesystem(tmp_path):
    """Yield a 1 MiB tmpfs (needs root and mount rights; skipped elsewhere)."""
    mnt = tmp_path / 'small'
    mnt.mkdir()
    r = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=1m', 'tmpfs', str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {r.stderr.strip()}')
    yield mnt
    subprocess.run(['umount', str(mnt)], capture_output=True)


def test_a_full_disk_stops_the_recorder_with_exit_4_and_a_readable_bag(
        fake_rig, ros_env, tmp_path, small_filesystem):
    out = small_filesystem / 'bag'
    code, stderr = run_until_storage_fault(fake_rig, ros_env, out, tmp_path / 'rec.log')
    assert code == 4, stderr + (tmp_path / 'rec.log').read_text()
    check_fault_bag(out, 'ENOSPC', stderr, ros_env)


# ------------------------------------------------------------------------------- time origin
def test_a_bag_of_a_sim_that_ran_before_the_recorder_starts_at_its_first_sim_stamped_message(
        rclpy_context, tmp_path):
    """
    Check that the bag starts at its first sim-stamped message if the sim ran first.

    The sim has run 2 s of sim time and is paused; its /diagnostics (wall-timed) reach the
    recorder before any sim time does. The bag must still start at the first tick it holds.
    """
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger
    from gear_rig_sim.nodes.sim_node import SimNode
    sim = SimNode(context=rclpy_context, parameter_overrides=[
        Parameter('paused', value=True), Parameter('step_ticks', value=200),
        Parameter('diagnostics_period', value=0.05)])
    client = sim.create_client(Trigger, '/sim_node/step')
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(sim)

    def step(ticks):
        sim.set_parameters([Parameter('step_ticks', value=ticks)])
        assert spin_until(ex, client.service_is_ready, TIMEOUT)
        fut = client.call_async(Trigger.Request())
        assert spin_until(ex, fut.done, TIMEOUT) and fut.result().success
    step(200)                                   # 2 s of sim time before the recorder exists
    rec = make_recorder(rclpy_context, tmp_path / 'bag', discovery_period=0.05,
                        diagnostics_period=0.0, reorder_window=0.1)
    ex.add_node(rec)
    try:
        assert spin_until(ex, lambda: set(ALL_SIM_TOPICS) <= set(rec.topics)
                          and rec.topics[ifc.DIAGNOSTICS].count >= 3, TIMEOUT), rec.topics
        assert rec._timeline.sim_now is None     # only /diagnostics so far: no sim time known
        step(5)
        assert spin_until(ex, lambda: rec.topics['/joint_states'].count >= 5, TIMEOUT)
        spin_until(ex, lambda: False, 0.3)
        summary = rec.close()
    finally:
        ex.shutdown()
        rec.destroy_node()
        sim.destroy_node()
    raw = raw_messages(tmp_path / 'bag')
    sim_stamped = [t for topic, t, _, _ in raw if topic in RIG + [ifc.CLOCK]]
    first = min(sim_stamped)
    assert first >= 2_000_000_000                # the sim had run 2 s
    meta = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']
    start = meta['starting_time']['nanoseconds_since_epoch']
    assert abs(start - first) <= 10_000_000      # within one tick (1000 steps of 1e-5 s)
    assert meta['duration']['nanoseconds'] <= 6 * 10_000_000
    diag = [(t, pub) for topic, t, pub, _ in raw if topic == ifc.DIAGNOSTICS]
    assert len(diag) >= 3 and all(t >= start for t, _ in diag)
    assert summary['start_time_s'] == start / 1e9
    assert [t for _, t, _, _ in raw] == sorted(t for _, t, _, _ in raw)


# ------------------------------------------------------------------------------- recover's edges
def tree_bytes(d):
    return {p.name: p.read_bytes() for p in sorted(Path(d).iterdir())}


def run_recover(ros_env, path):
    return subprocess.run([str(installed_executable('recover')), str(path)], env=ros_env,
                          capture_output=True, text=True, timeout=60)


def test_recover_leaves_an_intact_bag_untouched(sim_bag, ros_env, tmp_path):
    import shutil
    bag = tmp_path / 'intact'
    shutil.copytree(sim_bag.out, bag)
    before = tree_bytes(bag)
    r = run_recover(ros_env, bag)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count('\n') == 1 and 'is intact' in r.stdout and 'nothing changed' in r.stdout
    assert tree_bytes(bag) == before            # same files, same bytes (summary.json too)
    assert json.loads((bag / 'summary.json').read_text())['closed_cleanly'] is True


def test_recover_refuses_a_file_that_is_not_mcap_and_leaves_it_alone(ros_env, tmp_path):
    bag = tmp_path / 'garbage'
    bag.mkdir()
    (bag / 'garbage_0.mcap').write_bytes(bytes(range(256)) * 40)
    before = tree_bytes(bag)
    r = run_recover(ros_env, bag)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and 'is not an MCAP file' in lines[0] and 'Traceback' not in r.stderr
    assert tree_bytes(bag) == before            # not renamed, no metadata.yaml written


def test_recover_of_a_path_that_does_not_exist_says_so(ros_env, tmp_path):
    r = run_recover(ros_env, tmp_path / 'no_such_bag')
    assert r.returncode == 2
    assert r.stderr.strip() == f'recover: error: {tmp_path / "no_such_bag"} does not exist'
