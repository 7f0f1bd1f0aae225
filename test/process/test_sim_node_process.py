"""The installed sim_node in its own process, found and started the way `ros2 run` does."""
import signal

import numpy as np
import pytest
import yaml

from helpers import installed_executable, launch, spin_until

from gear_rig_sim.common import interface as ifc

TIMEOUT = 15.0


def start(args, env, tmp_path, name='rig_proc'):
    proc = launch([installed_executable('sim_node'), '--ros-args', '-r', f'__node:={name}',
                   *args], env, tmp_path / f'{name}.log')
    return proc, proc.log_path


@pytest.fixture
def client(rclpy_context):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    node = rclpy.create_node('proc_probe', context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    yield node, ex
    ex.shutdown()
    node.destroy_node()


def stop(proc, sig=signal.SIGINT):
    proc.send_signal(sig)
    try:
        return proc.wait(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_fast_mode_batches_arrive_lossless_across_processes_and_signals_exit_cleanly(
        client, ros_env, tmp_path, sig):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    node, ex = client
    proc, log = start(['-p', 'real_time_factor:=0.0', '-p', 'paused:=true'], ros_env, tmp_path)
    try:
        got = []
        node.create_subscription(Float64MultiArray, ifc.DTE_BATCH, got.append,
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        params = AsyncParameterClient(node, 'rig_proc')
        assert spin_until(ex, lambda: params.services_are_ready()
                          and node.count_publishers(ifc.DTE_BATCH) > 0, TIMEOUT), log.read_text()
        fut = params.set_parameters([Parameter('paused', value=False)])
        assert spin_until(ex, fut.done, TIMEOUT) and fut.result().results[0].successful
        assert spin_until(ex, lambda: len(got) >= 1500, 30.0), f'{len(got)} batches'
        seq = [int(m.data[ifc.H_SEQUENCE]) for m in got]
        assert seq == list(range(seq[0], seq[0] + len(seq)))       # no gap, no duplicate
        assert seq[0] == 1
        assert np.all(np.isfinite(np.concatenate([np.asarray(m.data) for m in got])))
    finally:
        code = stop(proc, sig)
    assert code == 0, log.read_text()


def test_params_file_loads_and_bad_file_is_refused_naming_the_parameter(client, ros_env,
                                                                        tmp_path):
    from ament_index_python.packages import get_package_share_directory
    from rclpy.parameter_client import AsyncParameterClient
    node, ex = client
    installed = yaml.safe_load(open(get_package_share_directory('gear_rig_sim')
                                    + '/config/sim_node.yaml'))
    cfg = installed['sim_node']['ros__parameters']
    cfg.update(clutch_config='CB', backlash=5e-6, paused=True)
    path = tmp_path / 'rig.yaml'
    path.write_text(yaml.safe_dump({'rig_proc': {'ros__parameters': cfg}}))
    proc, log = start(['--params-file', str(path)], ros_env, tmp_path)
    try:
        params = AsyncParameterClient(node, 'rig_proc')
        assert spin_until(ex, params.services_are_ready, TIMEOUT), log.read_text()
        fut = params.get_parameters(['clutch_config', 'backlash'])
        assert spin_until(ex, fut.done, TIMEOUT)
        v = fut.result().values
        assert v[0].string_value == 'CB' and v[1].double_value == 5e-6
    finally:
        assert stop(proc) == 0
    # the installed file itself, read by rcl's own YAML parser
    proc, log = start(['--params-file', get_package_share_directory('gear_rig_sim')
                       + '/config/sim_node.yaml', '-p', 'paused:=true'], ros_env, tmp_path,
                      'sim_node')
    try:
        params = AsyncParameterClient(node, 'sim_node')
        assert spin_until(ex, params.services_are_ready, TIMEOUT), log.read_text()
        fut = params.get_parameters(['excitation_amplitude', 'mesh_stiffness'])
        assert spin_until(ex, fut.done, TIMEOUT)
        v = fut.result().values
        assert v[0].double_value == 3e-6 and v[1].double_value == 462.1e6
    finally:
        assert stop(proc) == 0
    cfg['gear1_inertia'] = -1.0
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': cfg}}))
    proc, log = start(['--params-file', str(path)], ros_env, tmp_path, 'bad_rig')
    try:
        assert proc.wait(timeout=TIMEOUT) == 2
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert 'gear1_inertia' in log.read_text()
