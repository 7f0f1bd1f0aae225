"""
The bag layer on its own: the MCAP writer, splits, stamps, the typestore and recover.

Messages are serialised with rclpy; no node runs.
"""
import json
import subprocess
import sys

import pytest
import yaml

from helpers import REPO
from recording import joint_state_bytes, read_with_mcap_ros2, read_with_rosbags

from gear_rig_sim import bag as bagmod
from gear_rig_sim.bag.msgdefs import message_definition
from gear_rig_sim.bag.qos import qos_dict
from gear_rig_sim.common import interface as ifc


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
    for name, kwargs in (('size', {'max_bag_size': 40_000}),
                         ('duration', {'max_bag_duration': 0.5})):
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
    root = REPO / 'gear_rig_sim'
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
