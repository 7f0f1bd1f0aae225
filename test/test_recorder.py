"""recorder_node, the bag format, recover and replay.

In-process: the real sim node (stepped while paused, so the tick count is exact), a probe that
keeps what was published, and the recorder, on one executor. Cross-process: the installed
recorder_node under SIGINT / SIGTERM / SIGKILL, fed from this process.
"""
import json
import signal
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from helpers import spin_until

from gear_rig_sim import bag as bagmod
from gear_rig_sim.bag.msgdefs import message_definition
from gear_rig_sim.bag.qos import qos_dict
from gear_rig_sim.common import interface as ifc

TIMEOUT = 10.0
RIG = [f'/{t}' for t in (ifc.JOINT_STATES, ifc.MESH_STATE, ifc.CLUTCH_STATES, ifc.CLUTCH_ENGAGED,
                         ifc.DTE_BATCH)]
ALL_SIM_TOPICS = RIG + [ifc.CLOCK, ifc.DIAGNOSTICS]
TICKS = 60


# ------------------------------------------------------------------------------- helpers
def installed_executable(exe):
    """What `ros2 run gear_rig_sim <exe>` runs: <prefix>/lib/gear_rig_sim/<exe>."""
    from ament_index_python.packages import get_package_prefix
    path = Path(get_package_prefix('gear_rig_sim')) / 'lib' / 'gear_rig_sim' / exe
    assert path.is_file(), f'{path} missing: run `make build`'
    return path


def read_with_rosbags(bag_dir):
    """Every message of the bag, decoded by rosbags with types built from the bag's own schemas."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.msg import get_types_from_msg

    out = {}
    with Reader(bag_dir) as reader:
        store = get_typestore(Stores.EMPTY)
        for conn in reader.connections:
            assert conn.msgdef.data, f'{conn.topic}: no message definition in the bag'
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, store.deserialize_cdr(raw, conn.msgtype)))
        info = SimpleNamespace(message_count=reader.message_count, duration=reader.duration,
                               start_time=reader.start_time, ros_distro=reader.ros_distro)
        meta = info, {c.topic: c for c in reader.connections}
    return out, meta


def read_with_mcap_ros2(bag_dir):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    out = {}
    for path in bagmod.mcap_files(bag_dir):
        with open(path, 'rb') as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, channel, message, msg in reader.iter_decoded_messages():
                out.setdefault(channel.topic, []).append((message.log_time, msg))
    return out


def raw_messages(bag_dir):
    """(topic, log_time, publish_time, data) of every message, in file order."""
    from mcap.reader import make_reader
    out = []
    for path in bagmod.mcap_files(bag_dir):
        with open(path, 'rb') as f:
            for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
                out.append((channel.topic, message.log_time, message.publish_time, message.data))
    return out


def ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def dte_header(msg):
    return np.asarray(msg.data[:ifc.DTE_HEADER_SIZE])


def make_recorder(context, out, **params):
    from rclpy.parameter import Parameter
    from gear_rig_sim.nodes.recorder_node import RecorderNode
    params.setdefault('output', str(out))
    return RecorderNode(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])


class SimRecording:
    """Sim node + probe + recorder in one process; steps the paused sim ``ticks`` ticks."""

    def __init__(self, context, out, ticks, sim=None, rec=None):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.qos import QoSProfile
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger

        from gear_rig_sim.nodes.sim_node import SimNode

        sim_params = {'paused': True, 'diagnostics_period': 0.1, 'clutch_config': 'CB',
                      'excitation': 'driver', 'step_ticks': ticks}
        sim_params.update(sim or {})
        self.sim = SimNode(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in sim_params.items()])
        self.probe = rclpy.create_node('probe', context=context)
        self.recorder = make_recorder(context, out, **(rec or {}))
        self.ex = SingleThreadedExecutor(context=context)
        for n in (self.sim, self.probe, self.recorder):
            self.ex.add_node(n)
        types = {ifc.DTE_BATCH: Float64MultiArray, ifc.CLOCK: Clock, ifc.DIAGNOSTICS: DiagnosticArray}
        self.got = {t: [] for t in ALL_SIM_TOPICS}
        for topic, bucket in self.got.items():
            self.probe.create_subscription(types.get(topic.lstrip('/'), types.get(topic, JointState)),
                                           topic, bucket.append, QoSProfile(depth=5000))
        step = self.probe.create_client(Trigger, '/sim_node/step')
        # every topic subscribed by the recorder and matched on the sim's side (probe + recorder)
        assert spin_until(self.ex, lambda: set(ALL_SIM_TOPICS) <= set(self.recorder.topics)
                          and all(self.sim.count_subscribers(t) >= 2 for t in ALL_SIM_TOPICS)
                          and step.service_is_ready(), TIMEOUT), \
            f'recorder subscribed only {sorted(self.recorder.topics)}'
        fut = step.call_async(Trigger.Request())
        assert spin_until(self.ex, fut.done, TIMEOUT) and fut.result().success
        assert spin_until(self.ex, lambda: all(len(self.got[t]) >= ticks
                                               for t in RIG + [ifc.CLOCK]), TIMEOUT), self.counts()
        # every message the probe saw, the recorder saw too (same publishers, same executor)
        # ... including at least one status of the recorder's own on /diagnostics
        assert spin_until(self.ex, lambda: self.caught_up() and any(
            st.name.startswith('recorder_node') for d in self.got[ifc.DIAGNOSTICS]
            for st in d.status), TIMEOUT), self.counts()
        self.summary = self.recorder.close()
        self.out = Path(out)

    def counts(self):
        return ({t: len(v) for t, v in self.got.items()},
                {t: st.count for t, st in self.recorder.topics.items()})

    def caught_up(self):
        probe, rec = self.counts()
        return all(rec.get(t, 0) >= n for t, n in probe.items())

    def destroy(self):
        self.ex.shutdown()
        for n in (self.sim, self.probe, self.recorder):
            n.destroy_node()


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory, ros_domain_id):
    """One in-process recording of the real sim, shared by the tests that read it."""
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    out = tmp_path_factory.mktemp('sim') / 'rig_bag'
    try:
        run = SimRecording(context, out, TICKS, rec={'chunk_size': 64 * 1024,
                                                     'diagnostics_period': 0.1})
        run.destroy()            # the data is kept; the nodes must not leak into other tests
    finally:
        context.try_shutdown()
    yield run


# ------------------------------------------------------------------------------- bag format
def joint_state_bytes(i):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(i * 1_000_000, 1_000_000_000)
    m.name = list(ifc.JOINT_NAMES)
    m.position = [float(i), 0.5, -0.5, 1e-3 * i]
    m.velocity = [1.0, 2.0, 3.0, 4.0]
    m.effort = [150.0, 150.0, 150.0, 150.0]
    return serialize_message(m)


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_bag_writer_round_trip(tmp_path, compression):
    w = bagmod.BagWriter(tmp_path / 'b', compression=compression, chunk_size=16 * 1024)
    t = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState',
                    message_definition('sensor_msgs/msg/JointState'), [qos_dict()])
    for i in range(2000):
        w.write(t, i * 1_000_000, joint_state_bytes(i))
    w.close()
    assert w.chunks_written > 5
    msgs, (meta, conns) = read_with_rosbags(tmp_path / 'b')
    assert [m.position[0] for _, m in msgs['/joint_states']] == list(range(2000))
    assert [s for s, _ in msgs['/joint_states']] == [i * 1_000_000 for i in range(2000)]
    assert meta.message_count == 2000
    assert conns['/joint_states'].ext.offered_qos_profiles[0].depth == 10
    decoded = read_with_mcap_ros2(tmp_path / 'b')
    assert [m.position[3] for _, m in decoded['/joint_states']] == [1e-3 * i for i in range(2000)]
    with open(bagmod.mcap_files(tmp_path / 'b')[0], 'rb') as f:
        from mcap.reader import make_reader
        reader = make_reader(f)
        summary = reader.get_summary()
        assert reader.get_header().profile == 'ros2'
    assert {c.compression for c in summary.chunk_indexes} == {
        {'zstd': 'zstd', 'lz4': 'lz4', 'none': ''}[compression]}
    schema = next(iter(summary.schemas.values()))
    assert schema.encoding == 'ros2msg' and 'MSG: std_msgs/Header' in schema.data.decode()
    channel = next(iter(summary.channels.values()))
    assert channel.message_encoding == 'cdr'
    assert yaml.safe_load(channel.metadata['offered_qos_profiles'])[0]['reliability'] == 'reliable'


def test_bag_writer_refuses_out_of_order_and_existing_output(tmp_path):
    w = bagmod.BagWriter(tmp_path / 'b')
    t = w.add_topic('/x', 'sensor_msgs/msg/JointState', '', [])
    w.write(t, 10, joint_state_bytes(0))
    with pytest.raises(bagmod.BagError, match='log-time order'):
        w.write(t, 9, joint_state_bytes(1))
    w.close()
    with pytest.raises(bagmod.BagError, match='already exists'):
        bagmod.BagWriter(tmp_path / 'b')


def test_split_by_size_and_duration_give_readable_files_with_consistent_metadata(tmp_path):
    from mcap.reader import make_reader
    for name, kwargs in (('size', {'max_bag_size': 40_000}), ('duration', {'max_bag_duration': 0.5})):
        out = tmp_path / name
        w = bagmod.BagWriter(out, chunk_size=8 * 1024, **kwargs)
        t = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState',
                        message_definition('sensor_msgs/msg/JointState'), [qos_dict()])
        n = 3000
        for i in range(n):
            w.write(t, i * 1_000_000, joint_state_bytes(i))
        w.close()
        files = bagmod.mcap_files(out)
        assert len(files) >= 3, name
        meta = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        assert meta['relative_file_paths'] == [f.name for f in files]
        assert meta['message_count'] == n
        assert meta['topics_with_message_count'][0]['message_count'] == n
        assert sum(f['message_count'] for f in meta['files']) == n
        seen = 0
        for f, fmeta in zip(files, meta['files']):
            with open(f, 'rb') as fh:           # each file on its own: indexed and complete
                reader = make_reader(fh)
                st = reader.get_summary().statistics
                positions = [m.log_time for _, _, m in reader.iter_messages()]
            assert st.message_count == fmeta['message_count'] == len(positions)
            assert positions[0] == fmeta['starting_time']['nanoseconds_since_epoch']
            assert positions[-1] - positions[0] == fmeta['duration']['nanoseconds']
            assert positions[0] == seen * 1_000_000      # files continue each other, no gap
            seen += len(positions)
            if name == 'size':
                assert f.stat().st_size < 40_000 + 8 * 1024 + 4096
            else:
                assert positions[-1] - positions[0] < 0.5e9
        msgs, (rmeta, _) = read_with_rosbags(out)
        assert [m.position[0] for _, m in msgs['/joint_states']] == list(range(n))
        assert rmeta.duration == (n - 1) * 1_000_000 + 1


def test_stamp_and_dte_batch_peek_read_the_serialized_bytes():
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    from gear_rig_sim.common.cdr import dte_batch_peek, stamp_ns
    assert stamp_ns(joint_state_bytes(1234)) == 1234 * 1_000_000
    for label in ('', 'dte_m', 'x' * 13):       # label lengths move the data's alignment
        m = Float64MultiArray()
        m.layout.dim = [MultiArrayDimension(label=label, size=100, stride=100)]
        m.layout.data_offset = ifc.DTE_HEADER_SIZE
        head = [0.0] * ifc.DTE_HEADER_SIZE
        head[ifc.H_SEQUENCE] = 77
        head[ifc.H_FIRST_TIME] = 0.25 + 1e-5
        head[ifc.H_DT] = 1e-5
        m.data = head + [0.0] * 100
        assert dte_batch_peek(serialize_message(m)) == (77, 251_000_000)


# ------------------------------------------------------------------------------- in-process
def test_every_published_message_is_in_the_bag_and_decodes_to_what_was_published(sim_bag):
    run = sim_bag
    s = run.summary
    probe_counts, rec_counts = run.counts()
    assert s['closed_cleanly'] and s['dropped'] == 0
    for topic in RIG + [ifc.CLOCK]:
        assert probe_counts[topic] == s['topics'][topic]['messages'] == TICKS, topic
    # /diagnostics also carries the recorder's own status; it has at least what the probe got
    assert s['topics'][ifc.DIAGNOSTICS]['messages'] >= probe_counts[ifc.DIAGNOSTICS] > 0
    seq = s['topics'][f'/{ifc.DTE_BATCH}']['sequence']
    assert (seq['first'], seq['last'], seq['gaps'], seq['dropped']) == (1, TICKS, 0, 0)

    msgs, (meta, conns) = read_with_rosbags(run.out)
    decoded = read_with_mcap_ros2(run.out)
    for topic, published in run.got.items():
        assert len(msgs[topic]) == len(decoded[topic]) == s['topics'][topic]['messages'], topic
    batches = [m for _, m in msgs[f'/{ifc.DTE_BATCH}']]
    assert [int(dte_header(b)[ifc.H_SEQUENCE]) for b in batches] == list(range(1, TICKS + 1))
    for got, pub, dec in zip(batches, run.got[f'/{ifc.DTE_BATCH}'], decoded[f'/{ifc.DTE_BATCH}']):
        assert np.array_equal(np.asarray(got.data), np.asarray(pub.data))
        assert np.array_equal(np.asarray(dec[1].data), np.asarray(pub.data))
    for topic in RIG[:4]:
        for (stamp, got), pub in zip(msgs[topic], run.got[topic]):
            assert list(got.name) == list(pub.name)
            assert np.array_equal(got.position, pub.position)
            assert np.array_equal(got.effort, pub.effort)
            assert stamp == ns(pub.header.stamp)          # log time = the sim stamp
    diag = [m for _, m in decoded[ifc.DIAGNOSTICS]]
    assert any(st.name.startswith('recorder_node') for d in diag for st in d.status)

    # log times: sim time, never decreasing, ending at the last tick
    raw = raw_messages(run.out)
    times = [r[1] for r in raw]
    assert times == sorted(times)
    assert max(times) == TICKS * 10_000_000
    assert s['duration_s'] == pytest.approx(TICKS * 0.01, abs=0.011)
    # a batch is logged at its last sample's time, which is its tick's stamp
    clocks = [ns(c.clock) for c in run.got[ifc.CLOCK]]
    batch_times = [r[1] for r in raw if r[0] == f'/{ifc.DTE_BATCH}']
    assert batch_times == clocks[-TICKS:]

    # metadata.yaml agrees with the summary and has the QoS the sim offers
    m = yaml.safe_load((run.out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert m['version'] == 9 and m['storage_identifier'] == 'mcap' and m['ros_distro'] == 'jazzy'
    counts = {t['topic_metadata']['name']: t['message_count'] for t in m['topics_with_message_count']}
    assert counts == {t: v['messages'] for t, v in s['topics'].items()}
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
           for t in m['topics_with_message_count']}
    assert qos[f'/{ifc.DTE_BATCH}'][0]['reliability'] == 'reliable'
    hashes = {t['topic_metadata']['name']: t['topic_metadata']['type_description_hash']
              for t in m['topics_with_message_count']}
    assert hashes[f'/{ifc.JOINT_STATES}'].startswith('RIHS01_')
    assert json.loads((run.out / 'summary.json').read_text())['message_count'] == s['message_count']


def test_schemas_and_hashes_are_the_jazzy_typestore_ones_and_rosbags_anyreader_decodes(sim_bag):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    run = sim_bag
    store = get_typestore(Stores.ROS2_JAZZY)
    [mcap_file] = bagmod.mcap_files(run.out)
    # nothing else in the bag directory: no temporary file of an atomic write left behind
    assert sorted(p.name for p in run.out.iterdir()) == sorted(
        ['metadata.yaml', 'summary.json', mcap_file.name])
    with open(mcap_file, 'rb') as f:
        summary = make_reader(f).get_summary()
    schemas = {s.name: s.data.decode() for s in summary.schemas.values()}
    assert set(schemas) == {'sensor_msgs/msg/JointState', 'std_msgs/msg/Float64MultiArray',
                            'rosgraph_msgs/msg/Clock', 'diagnostic_msgs/msg/DiagnosticArray'}
    for name, text in schemas.items():
        assert text == store.generate_msgdef(name, ros_version=2)[0], name
    types = {t: v['type'] for t, v in run.summary['topics'].items()}
    for channel in summary.channels.values():
        assert channel.metadata['topic_type_hash'] == store.hash_rihs01(types[channel.topic])
    m = yaml.safe_load((run.out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    for t in m['topics_with_message_count']:
        tm = t['topic_metadata']
        assert tm['type_description_hash'] == store.hash_rihs01(tm['type']), tm['name']

    # rosbags' AnyReader, with the types it builds from the bag's own definitions
    got = {}
    with AnyReader([run.out]) as reader:
        for conn, stamp, raw in reader.messages():
            got.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw, conn.msgtype)))
    assert {t: len(v) for t, v in got.items()} == {
        t: v['messages'] for t, v in run.summary['topics'].items()}
    for (stamp, msg), pub in zip(got[f'/{ifc.JOINT_STATES}'], run.got[f'/{ifc.JOINT_STATES}']):
        assert stamp == ns(pub.header.stamp) and list(msg.name) == list(pub.name)
        assert np.array_equal(msg.position, pub.position)
    for (_, msg), pub in zip(got[f'/{ifc.DTE_BATCH}'], run.got[f'/{ifc.DTE_BATCH}']):
        assert np.array_equal(msg.data, np.asarray(pub.data))
    assert [ns(msg.clock) for _, msg in got[ifc.CLOCK]] == [ns(c.clock) for c in run.got[ifc.CLOCK]]
    assert any(st.name.startswith('recorder_node') and st.values
               for _, d in got[ifc.DIAGNOSTICS] for st in d.status)


def test_message_definitions_and_stamp_detection_come_from_the_typestore():
    from gear_rig_sim.bag import msgdefs
    text = message_definition('diagnostic_msgs/msg/DiagnosticArray')
    sep = '=' * 80
    assert text.startswith('std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n')
    assert [line for i, line in enumerate(text.splitlines()) if i and
            text.splitlines()[i - 1] == sep] == [
        'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time',
        'MSG: diagnostic_msgs/DiagnosticStatus', 'MSG: diagnostic_msgs/KeyValue']
    assert 'byte WARN=1' in text
    assert message_definition('sensor_msgs/JointState') == message_definition(
        'sensor_msgs/msg/JointState')
    expected = {'sensor_msgs/msg/JointState': True, 'rosgraph_msgs/msg/Clock': True,
                'diagnostic_msgs/msg/DiagnosticArray': True,
                'std_msgs/msg/Float64MultiArray': False, 'std_msgs/msg/String': False,
                'no_such_msgs/msg/Thing': False}
    assert {t: msgdefs.first_field_is_time(t) for t in expected} == expected
    with pytest.raises(bagmod.BagError, match='no definition for no_such_msgs/msg/Thing'):
        message_definition('no_such_msgs/msg/Thing')
    assert msgdefs.type_hash('std_msgs/msg/String').startswith('RIHS01_')


def bag_layer_sources():
    root = Path(__file__).resolve().parents[1] / 'gear_rig_sim'
    return sorted((root / 'bag').glob('*.py')) + [root / 'cli' / 'recover.py',
                                                  root / 'cli' / 'replay.py']


def test_the_bag_layer_recover_and_replay_import_no_ros_python_package():
    import ast
    for path in bag_layer_sources():
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ''] if isinstance(node, ast.ImportFrom) and not node.level
                     else [])
            for name in names:
                top = name.split('.')[0]
                assert top != 'rclpy' and not top.endswith(('_msgs', '_interfaces')), \
                    f'{path.name} imports {name}'


def test_recover_and_summarize_bag_run_without_rclpy(tmp_path, ros_env):
    import shutil
    w = bagmod.BagWriter(tmp_path / 'live', chunk_size=1 << 20)
    t = w.add_topic('/joint_states', 'sensor_msgs/msg/JointState',
                    message_definition('sensor_msgs/msg/JointState'), [qos_dict()])
    for i in range(500):
        w.write(t, i * 1_000_000, joint_state_bytes(i))
        if i % 100 == 99:
            w.flush()                          # five complete chunks on disk
    for i in range(500, 520):                  # still in memory at the "kill"
        w.write(t, i * 1_000_000, joint_state_bytes(i))
    bag = tmp_path / 'killed'
    bag.mkdir()
    shutil.copy(bagmod.mcap_files(tmp_path / 'live')[0], bag / 'killed_0.mcap')  # = a SIGKILL
    w.close()
    code = (
        'import json, sys\n'
        'from gear_rig_sim.cli.recover import main\n'
        'from gear_rig_sim.bag import summarize_bag\n'
        f'rc = main([{str(bag)!r}])\n'
        f'topics = summarize_bag({str(bag)!r})\n'
        'ros = sorted(m for m in sys.modules if m.split(".")[0] == "rclpy"\n'
        '             or m.split(".")[0].endswith(("_msgs", "_interfaces")))\n'
        'print(json.dumps({"rc": rc, "ros": ros, "topics": topics}))\n')
    result = subprocess.run([sys.executable, '-c', code], env=ros_env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout.splitlines()[-1])
    assert out['rc'] == 0 and out['ros'] == []
    assert out['topics']['/joint_states']['messages'] == 500
    s = json.loads((bag / 'summary.json').read_text())
    assert s['closed_cleanly'] is False and s['message_count'] == 500
    assert s['log_time_rule'].startswith('log time = sim time')
    assert bagmod.has_footer(bag / 'killed_0.mcap')


def test_a_publisher_type_that_is_not_the_jazzy_one_is_recorded_without_a_schema(
        rclpy_context, tmp_path, capfd, monkeypatch):
    import rclpy
    from mcap.reader import make_reader
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String
    from gear_rig_sim.bag import msgdefs
    from gear_rig_sim.nodes import recorder_topics
    real = msgdefs.type_hash('std_msgs/msg/String')
    monkeypatch.setattr(recorder_topics, 'type_hash', lambda name: 'RIHS01_' + '0' * 64)
    pub_node = rclpy.create_node('other_distro', context=rclpy_context)
    pub = pub_node.create_publisher(String, '/x', 10)
    rec = make_recorder(rclpy_context, tmp_path / 'bag', topics=['/x'], discovery_period=0.1,
                        diagnostics_period=0.0)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(pub_node)
    ex.add_node(rec)
    assert spin_until(ex, lambda: '/x' in rec.topics and pub_node.count_subscribers('/x') == 1,
                      TIMEOUT)
    for i in range(3):
        pub.publish(String(data=str(i)))
    assert spin_until(ex, lambda: rec.topics['/x'].count == 3, TIMEOUT)
    rec.close()
    assert 'is not the ROS 2 Jazzy one' in capfd.readouterr().err
    with open(bagmod.mcap_files(tmp_path / 'bag')[0], 'rb') as f:
        summary = make_reader(f).get_summary()
    [channel] = summary.channels.values()
    assert channel.schema_id == 0 and channel.metadata['topic_type_hash'] == real
    m = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    tm = m['rosbag2_bagfile_information']['topics_with_message_count'][0]['topic_metadata']
    assert tm['type_description_hash'] == real
    ex.shutdown()
    rec.destroy_node()
    pub_node.destroy_node()


def test_unknown_type_missing_topic_and_incompatible_qos_warn_and_recording_goes_on(
        rclpy_context, tmp_path, capfd, monkeypatch):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from gear_rig_sim.nodes import recorder_topics

    real_import = recorder_topics.import_message_type

    def no_std_string(type_name):           # as if std_msgs/msg/String were not installed
        if type_name == 'std_msgs/msg/String':
            raise ModuleNotFoundError("No module named 'std_msgs.msg.String'")
        return real_import(type_name)
    monkeypatch.setattr(recorder_topics, 'import_message_type', no_std_string)

    pub_node = rclpy.create_node('fake_publisher', context=rclpy_context)
    js = pub_node.create_publisher(JointState, '/joint_states', 10)
    text = pub_node.create_publisher(String, '/sweep/status', 10)
    rec = make_recorder(rclpy_context, tmp_path / 'bag', topics=['/joint_states', '/not_published'],
                        no_publisher_warning=0.3, discovery_period=0.1)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(pub_node)
    ex.add_node(rec)
    assert spin_until(ex, lambda: '/joint_states' in rec.topics and '/sweep/status'
                      in rec.ignored_topics and pub_node.count_subscribers('/joint_states') == 1,
                      TIMEOUT)
    # a best-effort publisher cannot serve the recorder's reliable subscription
    best_effort = pub_node.create_publisher(
        JointState, '/joint_states', QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    for i in range(20):
        msg = JointState()
        msg.header.stamp.nanosec = i
        msg.position = [float(i)]
        js.publish(msg)
        text.publish(String(data='hello'))
    assert spin_until(ex, lambda: rec.topics['/joint_states'].count == 20
                      and rec.topics['/joint_states'].incompatible > 0
                      and '/not_published' in rec._subs.warned_missing, TIMEOUT)
    summary = rec.close()
    err = capfd.readouterr().err
    assert 'not recording /sweep/status: its type std_msgs/msg/String is not installed' in err
    assert 'requested topic /not_published has no publisher' in err
    assert 'offers QoS incompatible' in err and '/joint_states' in err
    assert summary['topics']['/joint_states']['messages'] == 20
    assert summary['missing_topics'] == ['/not_published']
    assert '/sweep/status' in summary['ignored_topics']
    assert read_with_rosbags(tmp_path / 'bag')[0]['/joint_states'][-1][1].position[0] == 19.0
    best_effort.destroy()
    ex.shutdown()
    rec.destroy_node()
    pub_node.destroy_node()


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
    log = open(log_path, 'w')
    return subprocess.Popen(args, env=ros_env, stdout=log, stderr=subprocess.STDOUT)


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
    result = subprocess.run([str(installed_executable('replay')), str(sim_bag.out), '-o', str(out2),
                             '--max-dte-points', '10000'], capture_output=True, text=True,
                            timeout=60)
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


def test_the_recorder_declares_exactly_its_table_and_the_docs_render_it(rclpy_context, tmp_path):
    from gear_rig_sim.bag.settings import PARAMETERS
    from gear_rig_sim.cli import param_docs
    rec = make_recorder(rclpy_context, tmp_path / 'bag', diagnostics_period=0.0)
    try:
        own = {'use_sim_time', 'start_type_description_service'}
        declared = {n for n in rec._parameters if n not in own}
        assert declared == {p.name for p in PARAMETERS}
        for p in PARAMETERS:
            d = rec.describe_parameter(p.name)
            assert d.read_only, p.name
    finally:
        rec.close()
        rec.destroy_node()
    doc = (Path(__file__).resolve().parents[1] / 'docs' / 'recording.md').read_text()
    assert param_docs.render_table(PARAMETERS) in doc


def test_all_topics_records_what_is_discovered_except_the_excluded(rclpy_context, tmp_path):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String
    pub_node = rclpy.create_node('fake_publisher', context=rclpy_context)
    late = pub_node.create_publisher(String, '/some/other_topic', 10)
    rec = make_recorder(rclpy_context, tmp_path / 'bag', all_topics=True, discovery_period=0.1,
                        diagnostics_period=0.0)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(pub_node)
    ex.add_node(rec)
    assert spin_until(ex, lambda: '/some/other_topic' in rec.topics
                      and pub_node.count_subscribers('/some/other_topic') == 1, TIMEOUT)
    for i in range(5):
        late.publish(String(data=f'hello {i}'))
    assert spin_until(ex, lambda: rec.topics['/some/other_topic'].count == 5, TIMEOUT)
    summary = rec.close()
    assert '/rosout' not in summary['topics'] and '/parameter_events' not in summary['topics']
    msgs, _ = read_with_rosbags(tmp_path / 'bag')
    assert [m.data for _, m in msgs['/some/other_topic']] == [f'hello {i}' for i in range(5)]
    ex.shutdown()
    rec.destroy_node()
    pub_node.destroy_node()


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


@pytest.mark.parametrize('args,named', BAD_INPUTS, ids=[a[-1].split('/')[-1] for a, _ in BAD_INPUTS])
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
    """Exit 4's promises: one line, summary.json with the reason and the counts, metadata.yaml,
    and every message the summary counts in the bag readable (rosbags), a prefix of what was
    sent, in order: at once if the line says the bag is closed and readable, after `recover`
    if it says that is needed (the last file is then cut at its last whole record)."""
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
    """A 1 MiB tmpfs (needs root and mount rights; skipped elsewhere)."""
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
    """The sim has run 2 s of sim time and is paused; its /diagnostics (wall-timed) reach the
    recorder before any sim time does. The bag must still start at the first tick it holds."""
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
