"""
A property of the sim's parameter table over every route in, checked by Hypothesis.

For any value of any parameter, given by a live parameter set, a params file or ``-p``, the
node either accepts it and keeps running with finite output, or refuses it with a reason that
names the parameter, and then nothing has changed. Fixed seed and a bounded number of examples,
so the run is the same every time and takes seconds.
"""
import math

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, seed, settings, strategies as st

from gear_rig_sim.model.params import PARAMETERS, ParameterError

# one tick of at most this many steps after an accepted value (a user's 1e6-step tick is legal,
# but the property needs only that the rig still runs)
MAX_TEST_STEPS = 20_000
SETTINGS = dict(max_examples=60, derandomize=True, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


def values_for(p):
    """Values around and inside the parameter's range, of its type and of others."""
    inside = []
    if p.choices:
        inside.append(st.sampled_from(p.choices))
    elif p.type in (int, float) and p.minimum is not None:
        lo, hi = float(p.minimum), float(p.maximum)
        inside.append(st.floats(lo, hi) if p.type is float else st.integers(int(lo), int(hi)))
        inside.append(st.sampled_from([lo, hi, lo - 1e-9 * max(1.0, abs(lo)), hi * 1.001 + 1]))
    wild = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12),
                     st.booleans(), st.text(max_size=6))
    return st.one_of(*inside, wild) if inside else wild


def parameter_and_value():
    return st.sampled_from(PARAMETERS).flatmap(lambda p: st.tuples(st.just(p), values_for(p)))


def finite_output(sim) -> bool:
    from gear_rig_sim.model import kernel as K
    obs = np.zeros(K.O_SIZE)
    K.observe(sim.rig.y, sim.rig.clock, sim._model.p, obs)
    return bool(np.all(np.isfinite(obs)) and np.all(np.isfinite(sim.rig.y)))


def snapshot(sim):
    return (dict(sim._values), sim.rig.y.copy(), sim.rig.clock.copy(), sim.tick)


def run_one_tick(sim):
    """
    One tick (shortened if the accepted tick is huge).

    A numerical fault is reported, not published, and counts as the rig's own answer.
    """
    if sim._values['steps_per_tick'] > MAX_TEST_STEPS:
        return
    sim._run_tick()
    assert sim.fault or finite_output(sim)


@pytest.fixture
def sim(rclpy_context):
    from gear_rig_sim.nodes.sim_node import SimNode
    from rclpy.parameter import Parameter
    node = SimNode(context=rclpy_context, parameter_overrides=[
        Parameter('paused', value=True), Parameter('diagnostics_period', value=0.0)])
    yield node
    node.destroy_node()


@seed(20261215)
@settings(**SETTINGS)
@given(parameter_and_value())
def test_a_live_set_is_taken_or_refused_by_name_leaving_the_rig_as_it_was(sim, pv):
    from rclpy.parameter import Parameter
    p, value = pv
    before = snapshot(sim)
    try:
        prm = Parameter(p.name, value=value)
    except TypeError:
        return                          # not a ROS parameter value at all (cannot be sent)
    result = sim.set_parameters([prm])[0]
    if result.successful:
        run_one_tick(sim)
        # put the default back for the next example (through the same route)
        sim.set_parameters([Parameter(p.name, value=p.default)])
        sim._reinitialise('test')
        sim._fault = None
    else:
        assert result.reason.startswith(f'{p.name}: ') or p.name in result.reason, result.reason
        after = snapshot(sim)
        assert after[0] == before[0]
        assert np.array_equal(after[1], before[1]) and np.array_equal(after[2], before[2])


def start_with(ros_domain_id, args):
    """sim_node's start-up path in process: the launch check, then the node from the args."""
    import rclpy
    from rclpy.context import Context
    from gear_rig_sim.nodes.sim_node import SimNode
    from gear_rig_sim.nodes.startup import StartupError, check_launch_arguments
    argv = ['sim_node', '--ros-args', '-p', 'paused:=true', '-p', 'diagnostics_period:=0.0',
            *args]
    try:
        check_launch_arguments('sim_node', argv)
    except StartupError as exc:
        return None, str(exc)
    ctx = Context()
    rclpy.init(context=ctx, args=argv, domain_id=ros_domain_id)
    try:
        try:
            node = SimNode(context=ctx)
        except ParameterError as exc:
            return None, str(exc)
        try:
            run_one_tick(node)
            return node._values, None
        finally:
            node.destroy_node()
    finally:
        ctx.try_shutdown()


def yaml_text(value) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()


@seed(20261215)
@settings(**{**SETTINGS, 'max_examples': 30})
@given(parameter_and_value(), st.sampled_from(['-p', '--params-file']))
def test_a_launch_value_is_taken_or_refused_by_name(ros_domain_id, tmp_path, pv, route):
    p, value = pv
    if route == '-p':
        args = ['-p', f'{p.name}:={yaml_text(value)}']
    else:
        path = tmp_path / 'params.yaml'
        path.write_text(yaml.safe_dump({'sim_node': {'ros__parameters': {p.name: value}}}))
        args = ['--params-file', str(path)]
    values, error = start_with(ros_domain_id, args)
    if error is None:
        taken = values[p.name]
        if isinstance(value, float) and math.isnan(value):
            pytest.fail(f'{p.name} took NaN')
        assert isinstance(taken, p.type)
    else:
        assert p.name in error, error
