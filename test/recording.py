"""
Recording the real sim in process, and reading bags back, for the recorder tests.

`SimRecording` runs the sim node (stepped while paused, so the tick count is exact), a probe
that keeps what was published and the recorder on one executor; the readers decode a bag with
rosbags and with mcap-ros2, independently of the bag layer that wrote it.
"""
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from helpers import spin_until

from gear_rig_sim import bag as bagmod
from gear_rig_sim.common import interface as ifc

TIMEOUT = 10.0
RIG = [f'/{t}' for t in (ifc.JOINT_STATES, ifc.MESH_STATE, ifc.CLUTCH_STATES, ifc.CLUTCH_ENGAGED,
                         ifc.DTE_BATCH)]
ALL_SIM_TOPICS = RIG + [ifc.CLOCK, ifc.DIAGNOSTICS]
TICKS = 60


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
            msg = store.deserialize_cdr(raw, conn.msgtype)
            out.setdefault(conn.topic, []).append((stamp, msg))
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
        types = {ifc.DTE_BATCH: Float64MultiArray, ifc.CLOCK: Clock,
                 ifc.DIAGNOSTICS: DiagnosticArray}
        self.got = {t: [] for t in ALL_SIM_TOPICS}
        for topic, bucket in self.got.items():
            msg_type = types.get(topic.lstrip('/'), types.get(topic, JointState))
            self.probe.create_subscription(msg_type, topic, bucket.append,
                                           QoSProfile(depth=5000))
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
