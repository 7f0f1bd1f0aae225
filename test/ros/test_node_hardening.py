"""
The nodes' edges in process.

Live sets of unknown names and wrong types, a faulted rig, an NC rig's diagnostics, a step too
coarse for the mesh, two sims of one name.
"""


from helpers import RigHarness


def test_a_float_for_an_integer_parameter_reads_back_as_an_integer(rclpy_context):
    from rclpy.parameter import Parameter
    h = RigHarness(rclpy_context, {'paused': True, 'gear1_teeth': 60.0})
    try:
        assert h.sim.get_parameter('gear1_teeth').type_ == Parameter.Type.INTEGER
        assert h.sim.get_parameter('gear1_teeth').value == 60
        r = h.sim.set_parameters([Parameter('gear1_teeth', value=40.0)])[0]
        assert r.successful, r.reason
        assert h.sim.get_parameter('gear1_teeth').type_ == Parameter.Type.INTEGER
        assert not h.sim.set_parameters([Parameter('gear1_teeth', value=40.5)])[0].successful
    finally:
        h.close()


def test_a_set_of_an_unknown_name_is_refused_naming_it(rclpy_context):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    h = RigHarness(rclpy_context, {'paused': True})
    try:
        client = AsyncParameterClient(h.client, '/sim_node')
        assert h.spin(client.services_are_ready)
        fut = client.set_parameters([Parameter('mesh_frequncy', value=2000.0)])
        assert h.spin(fut.done)
        r = fut.result().results[0]
        assert not r.successful and r.reason.startswith('mesh_frequncy: unknown parameter'), r
        fut = client.set_parameters_atomically([Parameter('mesh_frequncy', value=2000.0)])
        assert h.spin(fut.done)
        assert 'mesh_frequncy' in fut.result().result.reason
    finally:
        h.close()


def test_playing_is_refused_while_faulted_and_the_state_is_kept(rclpy_context):
    from rclpy.parameter import Parameter
    from gear_rig_sim.common import interface as ifc
    h = RigHarness(rclpy_context, {'paused': True, 'fault_dte_limit': 1e-9})
    try:
        r = h.call('/sim_node/step')
        assert not r.success and ifc.read_sim_reply(r.message)['status'] == ifc.REPLY_FAULT
        y = h.sim.rig.y.copy()
        r = h.sim.set_parameters([Parameter('paused', value=False)])[0]
        assert not r.successful and r.reason.startswith('paused: ') and '~/reset' in r.reason
        assert h.sim.get_parameter('paused').value is True
        assert (h.sim.rig.y == y).all() and h.sim.fault
        play = h.call('/sim_node/play')
        assert not play.success and ifc.read_sim_reply(play.message)['status'] == ifc.REPLY_FAULT
    finally:
        h.close()


def _diag(h, words):
    from diagnostic_msgs.msg import DiagnosticArray
    got = h.record('/diagnostics', DiagnosticArray)
    assert h.spin(lambda: any(words in s.name for m in got for s in m.status), 10.0)
    return [s for m in got for s in m.status if words in s.name][-1]


def test_an_nc_rig_reports_no_clutch_and_a_coarse_step_warns(rclpy_context):
    from diagnostic_msgs.msg import DiagnosticStatus
    h = RigHarness(rclpy_context, {'paused': True, 'diagnostics_period': 0.1,
                                   'mesh_frequency': 1e6})
    try:
        clutches = _diag(h, 'clutches')
        assert {kv.key for kv in clutches.values} == set()     # NC: no clutch to be engaged
        assert clutches.message == 'no one-way clutch (NC)'
        numerics = _diag(h, 'numerical health')
        assert numerics.level == DiagnosticStatus.WARN and 'steps per mesh period' in \
            numerics.message
    finally:
        h.close()
    h = RigHarness(rclpy_context, {'paused': True, 'diagnostics_period': 0.1,
                                   'clutch_config': 'CO'})
    try:
        keys = {kv.key for kv in _diag(h, 'clutches').values}
        assert keys == {'clutch_out_engaged', 'clutch_out_slip_events_window'}
    finally:
        h.close()


def test_two_sims_of_one_name_are_reported(rclpy_context):
    from diagnostic_msgs.msg import DiagnosticStatus
    from gear_rig_sim.nodes.sim_node import SimNode
    from diagnostic_msgs.msg import DiagnosticArray
    h = RigHarness(rclpy_context, {'paused': True, 'diagnostics_period': 0.2})
    try:
        got = h.record('/diagnostics', DiagnosticArray)
        h.add(SimNode(context=rclpy_context))

        def warned():
            return [s for m in got for s in m.status if s.name.endswith('simulation')
                    and s.level == DiagnosticStatus.WARN]
        assert h.spin(warned, 10.0)
        assert 'other node(s) named /sim_node' in warned()[-1].message
    finally:
        h.close()


def test_a_sweep_refuses_two_sims_of_one_name(rclpy_context, tmp_path):
    from rclpy.parameter import Parameter
    from gear_rig_sim.nodes.sim_node import SimNode
    from gear_rig_sim.nodes.sweep_node import SweepNode
    h = RigHarness(rclpy_context, {'paused': True})
    try:
        h.add(SimNode(context=rclpy_context))
        node = h.add(SweepNode(context=rclpy_context, parameter_overrides=[
            Parameter(k, value=v) for k, v in dict(
                f_start=2000.0, f_stop=3000.0, ratio=1.1, settle_steps=20000,
                average_steps=5000, output_dir=str(tmp_path), exit_when_done=False,
                analysis=False).items()]))
        assert h.spin(lambda: node.state not in ('idle', 'running'), 30.0)
        assert node.outcome == 'failed' and 'two sim nodes share the name /sim_node' in \
            node.error, node.error
    finally:
        h.close()
