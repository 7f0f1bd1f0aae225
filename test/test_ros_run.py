"""Cross-process test of the installed sim_node, started the way `ros2 run` starts it.

Skipped until gear_rig_sim/sim_node.py exists.
"""
import importlib.util
import signal
import subprocess
from pathlib import Path

import pytest

from helpers import spin_until

NODE_NAME = 'rig_under_test'
TIMEOUT = 10.0

pytestmark = pytest.mark.skipif(
    not importlib.util.find_spec('gear_rig_sim.nodes.sim_node'), reason='sim_node not written yet')


def installed_executable(exe):
    """What `ros2 run gear_rig_sim <exe>` runs: <prefix>/lib/gear_rig_sim/<exe>."""
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix('gear_rig_sim')) / 'lib' / 'gear_rig_sim' / exe
    assert path.is_file(), f'{path} missing: run `make build`'
    return path


def test_parameter_override_is_visible_to_another_process(rclpy_context, ros_env, tmp_path):
    from rcl_interfaces.msg import ParameterType
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter_client import AsyncParameterClient

    log_path = tmp_path / 'sim_node.log'
    with open(log_path, 'w') as log:
        process = subprocess.Popen(
            [str(installed_executable('sim_node')), '--ros-args',
             '-r', f'__node:={NODE_NAME}', '-p', 'mesh_frequency:=1234.5'],
            env=ros_env, stdout=log, stderr=subprocess.STDOUT)

    def output():
        return log_path.read_text()

    node = None
    executor = SingleThreadedExecutor(context=rclpy_context)
    try:
        import rclpy
        node = rclpy.create_node('param_probe', context=rclpy_context)
        executor.add_node(node)
        client = AsyncParameterClient(node, NODE_NAME)

        assert spin_until(
            executor, lambda: client.services_are_ready() or process.poll() is not None,
            TIMEOUT), f'parameter services of /{NODE_NAME} never appeared:\n{output()}'
        assert process.poll() is None, f'sim_node exited with {process.returncode}:\n{output()}'

        future = client.get_parameters(['mesh_frequency'])
        assert spin_until(executor, future.done, TIMEOUT), 'get_parameters got no answer'
        values = future.result().values
        assert len(values) == 1
        assert values[0].type == ParameterType.PARAMETER_DOUBLE
        assert values[0].double_value == 1234.5

        process.send_signal(signal.SIGINT)
        try:
            returncode = process.wait(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            pytest.fail(f'sim_node ignored SIGINT for {TIMEOUT} s:\n{output()}')
        assert returncode == 0, f'sim_node exited with {returncode} on SIGINT:\n{output()}'
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        executor.shutdown()
        if node is not None:
            node.destroy_node()
