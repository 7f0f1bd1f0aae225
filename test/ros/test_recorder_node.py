"""recorder_node in process, recording the real sim node: what it records, how it decodes."""
import json

import numpy as np
import pytest
import yaml

from helpers import REPO, spin_until
from recording import (RIG, TICKS, TIMEOUT, dte_header, make_recorder, ns,
                       raw_messages, read_with_mcap_ros2, read_with_rosbags)

from gear_rig_sim import bag as bagmod
from gear_rig_sim.common import interface as ifc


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
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in m['topics_with_message_count']}
    assert counts == {t: v['messages'] for t, v in s['topics'].items()}
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
           for t in m['topics_with_message_count']}
    assert qos[f'/{ifc.DTE_BATCH}'][0]['reliability'] == 'reliable'
    hashes = {t['topic_metadata']['name']: t['topic_metadata']['type_description_hash']
              for t in m['topics_with_message_count']}
    assert hashes[f'/{ifc.JOINT_STATES}'].startswith('RIHS01_')
    assert json.loads((run.out / 'summary.json').read_text()
                      )['message_count'] == s['message_count']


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
    assert ([ns(msg.clock) for _, msg in got[ifc.CLOCK]]
            == [ns(c.clock) for c in run.got[ifc.CLOCK]])
    assert any(st.name.startswith('recorder_node') and st.values
               for _, d in got[ifc.DIAGNOSTICS] for st in d.status)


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
    rec = make_recorder(rclpy_context, tmp_path / 'bag',
                        topics=['/joint_states', '/not_published'],
                        no_publisher_warning=0.3, discovery_period=0.1)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(pub_node)
    ex.add_node(rec)
    assert spin_until(ex, lambda: '/joint_states' in rec.topics and '/sweep/status'
                      in rec.ignored_topics and pub_node.count_subscribers('/joint_states') == 1,
                      TIMEOUT)
    # a best-effort publisher cannot serve the recorder's reliable subscription
    best_effort = pub_node.create_publisher(
        JointState, '/joint_states',
        QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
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
    doc = (REPO / 'docs' / 'recording.md').read_text()
    assert param_docs.render_table(PARAMETERS) in doc


def test_all_topics_records_what_is_discovered_except_the_excluded(rclpy_context, tmp_path):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String
    from std_msgs.msg import Float64MultiArray
    pub_node = rclpy.create_node('fake_publisher', context=rclpy_context)
    late = pub_node.create_publisher(String, '/some/other_topic', 10)
    # the sim's dte_bundle repeats dte_batch: not recorded, not even subscribed (a reader makes
    # the sim build it)
    pub_node.create_publisher(Float64MultiArray, '/dte_bundle', 10)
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
    assert '/dte_bundle' not in summary['topics']
    assert pub_node.count_subscribers('/dte_bundle') == 0
    msgs, _ = read_with_rosbags(tmp_path / 'bag')
    assert [m.data for _, m in msgs['/some/other_topic']] == [f'hello {i}' for i in range(5)]
    ex.shutdown()
    rec.destroy_node()
    pub_node.destroy_node()
