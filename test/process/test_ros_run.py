"""Cross-process test of the installed sim_node, started the way `ros2 run` starts it."""
import signal
import subprocess

import pytest

from helpers import installed_executable, launch, spin_until

NODE_NAME = 'rig_under_test'
TIMEOUT = 10.0


def test_parameter_override_is_visible_to_another_process(rclpy_context, ros_env, tmp_path):
    from rcl_interfaces.msg import ParameterType
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter_client import AsyncParameterClient

    log_path = tmp_path / 'sim_node.log'
    process = launch([installed_executable('sim_node'), '--ros-args', '-r', f'__node:={NODE_NAME}',
                      '-p', 'mesh_frequency:=1234.5'], ros_env, log_path)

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
