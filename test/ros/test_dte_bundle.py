"""dte_bundle: the sim's dte_batch messages a few at a time, for readers such as live_view."""

import numpy as np
import pytest

from helpers import RigHarness

from gear_rig_sim.common import interface as ifc
from gear_rig_sim.common.cdr import split_dte_batch, split_dte_bundle

TIMEOUT = 10.0


@pytest.fixture
def rig(rclpy_context):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    h = RigHarness(rclpy_context, {'paused': True, 'clutch_config': 'CB',
                                   'excitation': 'driver', 'real_time_factor': 0.0},
                   timeout=TIMEOUT).watch_sim()
    h.bundles = []
    # as live_view reads it: serialized bytes, best effort
    h.client.create_subscription(Float64MultiArray, ifc.DTE_BUNDLE, h.bundles.append,
                                 QoSProfile(depth=1000,
                                            reliability=ReliabilityPolicy.BEST_EFFORT),
                                 raw=True)
    assert h.spin(lambda: h.sim.count_subscribers(ifc.DTE_BUNDLE) == 1)
    yield h
    h.close()


def batches_in(bundles):
    return [np.concatenate(part) for raw in bundles for part in split_dte_bundle(raw)]


def test_a_step_sends_its_batches_at_once_and_they_equal_dte_batch(rig):
    from rclpy.serialization import serialize_message
    stepped = rig.step(7)
    assert rig.spin(lambda: len(batches_in(rig.bundles)) >= 7)
    got = batches_in(rig.bundles)
    assert len(got) == 7 and len(rig.bundles) == 1        # one bundle, sent with the reply
    for part, msg in zip(got, stepped):
        header, samples = split_dte_batch(serialize_message(msg))
        assert np.array_equal(part, np.concatenate([header, samples]))
    assert [int(b[ifc.H_SEQUENCE]) for b in got] == list(range(1, 8))


def test_fast_mode_bundles_hold_every_batch_in_order_and_fewer_messages(rig):
    assert rig.set(paused=False)[0].successful
    assert rig.spin(lambda: len(batches_in(rig.bundles)) >= 300)
    assert rig.set(paused=True)[0].successful          # pausing sends what was gathered
    # the reliable dte_batch reader on this executor lags behind: let it catch up
    last = [0]

    def complete():
        got = batches_in(rig.bundles)
        last[0] = int(got[-1][ifc.H_SEQUENCE])
        return len(got) == last[0] == len(rig.got[ifc.DTE_BATCH])
    assert rig.spin(complete), (last, len(rig.got[ifc.DTE_BATCH]))
    got = batches_in(rig.bundles)
    want = [np.asarray(m.data) for m in rig.got[ifc.DTE_BATCH]]
    assert [int(b[ifc.H_SEQUENCE]) for b in got] == list(range(1, len(want) + 1))
    assert all(np.array_equal(a, b) for a, b in zip(got, want))
    sizes = [len(split_dte_bundle(raw)) for raw in rig.bundles]
    assert max(sizes) <= ifc.BUNDLE_MAX_BATCHES
    # the point of it: a reader is woken a few times per 20 ms, not once a tick
    assert len(rig.bundles) < len(want) / 3, sizes


def test_a_bundle_whose_sizes_do_not_add_up_is_refused():
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='dte_batch', size=ifc.DTE_HEADER_SIZE + 3,
                                          stride=ifc.DTE_HEADER_SIZE + 3)]
    msg.data = [0.0] * (ifc.DTE_HEADER_SIZE + 2)
    with pytest.raises(ValueError, match='do not add up'):
        split_dte_bundle(serialize_message(msg))
    msg.layout.dim[0].size = 2
    msg.data = [0.0] * 2
    with pytest.raises(ValueError, match='no dte_batch header'):
        split_dte_bundle(serialize_message(msg))
