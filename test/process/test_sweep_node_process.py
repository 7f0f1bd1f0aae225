"""The installed sweep_node in its own process, beside the sim, as `ros2 run` starts them."""
import json
import signal
import time

import pytest

from helpers import Processes, spin_until

from gear_rig_sim.sweep.grid import frequency_grid
from gear_rig_sim.sweep.results import read_csv, write_csv
from gear_rig_sim.sweep.runner import SweepSpec, run_sweep

TIMEOUT = 30.0
#: Across the NC resonance with small windows (48 points, 1.2e6 steps).
NC = dict(f_start=2000.0, f_stop=3200.0, ratio=1.02, direction='updown', settle_steps=20000,
          average_steps=5000)


def spec(values=None, **sweep):
    return SweepSpec(values=dict(values or {}), **{**NC, **sweep})


@pytest.fixture
def procs(ros_env, tmp_path):
    p = Processes(ros_env, tmp_path)
    yield p
    p.close()


def test_bad_parameters_exit_2_naming_the_parameter(procs):
    p = procs.start_node('sweep_node', {'f_start': 5000.0, 'f_stop': 1000.0}, 'bad')
    assert p.wait(TIMEOUT) == 2
    assert 'f_start' in p.log_path.read_text()


def test_an_idle_node_kept_up_exits_0_on_sigint(procs, rclpy_context):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger
    p = procs.start_node('sweep_node', {'autostart': False, 'exit_when_done': False}, 'idle')
    # up when its ~/start service is on the graph
    watcher = rclpy.create_node('idle_watcher', context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(watcher)
    start = watcher.create_client(Trigger, '/sweep_node/start')
    assert spin_until(ex, start.service_is_ready, TIMEOUT), p.log_path.read_text()
    watcher.destroy_node()
    p.send_signal(signal.SIGINT)
    assert p.wait(TIMEOUT) == 0, p.log_path.read_text()


def test_three_processes_sim_sweep_and_client(rclpy_context, procs, tmp_path):
    """
    The installed executables, as `ros2 run` starts them, and this test as the third process.

    The sweep (in namespace /rig, finding the sim by name) completes and its CSV is the offline
    sweep's, byte for byte.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    grid = dict(f_start=2000.0, f_stop=2600.0, ratio=1.03, direction='updown',
                settle_steps=20000, average_steps=5000)
    client = rclpy.create_node('sweep_watcher', context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(client)
    summaries, odte = [], []
    client.create_subscription(String, '/rig/sweep/summary', summaries.append, QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    client.create_subscription(JointState, '/rig/sweep/odte', odte.append, QoSProfile(
        depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    try:
        # the sim playing in real time, as a user leaves it: the sweep pauses it, drops the
        # batches still in flight, and lets it play on afterwards
        procs.start_node('sim_node', {'clutch_config': 'CB'}, 'sim')
        params = {'analysis': False, **grid, 'sim_node': '/sim_node', 'excitation': 'driver',
                  'sim_parameters': ['excitation_amplitude=4e-05'],
                  'output_dir': str(tmp_path), 'output_name': 'ros', 'autostart': False}
        sweep = procs.start_node('sweep_node', params, 'sweep', remaps=['__ns:=/rig'])
        # start it through its service once this process hears its result topics
        from std_srvs.srv import Trigger
        start = client.create_client(Trigger, '/rig/sweep_node/start')
        assert spin_until(ex, lambda: start.service_is_ready() and all(
            s.get_publisher_count() > 0 for s in client.subscriptions), TIMEOUT), \
            sweep.log_path.read_text()
        fut = start.call_async(Trigger.Request())
        assert spin_until(ex, fut.done, TIMEOUT) and fut.result().success, fut.result()
        assert spin_until(ex, lambda: sweep.poll() is not None, 60), 'sweep never ended'
        log = sweep.log_path.read_text()
        assert sweep.returncode == 0, log
        ref = run_sweep(SweepSpec(values={'clutch_config': 'CB', 'excitation': 'driver',
                                          'excitation_amplitude': 4e-5}, **grid))
        write_csv(ref, tmp_path / 'offline.csv')
        assert (tmp_path / 'ros.csv').read_bytes() == (tmp_path / 'offline.csv').read_bytes()
        assert spin_until(ex, lambda: summaries and len(odte) == len(ref), TIMEOUT), \
            f'{len(summaries)} summaries, {len(odte)} of {len(ref)} odte messages'
        assert json.loads(summaries[-1].data) == json.loads((tmp_path / 'ros.json').read_text())
        assert [m.position[0] for m in odte] == [r['odte_m'] for r in ref]
        assert 'point 1/' in log and '(100.0 %)' in log
    finally:
        ex.shutdown()
        client.destroy_node()


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_keeps_the_completed_points(procs, tmp_path, sig):
    grid = dict(f_start=2000.0, f_stop=3200.0, ratio=1.001, direction='up', settle_steps=20000,
                average_steps=5000)
    procs.start_node('sim_node', {'paused': True}, 'sim')
    sweep = procs.start_node('sweep_node',
                             {**grid, 'output_dir': str(tmp_path), 'analysis': False}, 'sweep')
    csv_path = tmp_path / 'sweep.csv'
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and sweep.poll() is None:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 4:
            break
        time.sleep(0.05)
    assert sweep.poll() is None, sweep.log_path.read_text()
    sweep.send_signal(sig)
    assert sweep.wait(TIMEOUT) == 130, sweep.log_path.read_text()
    rows = read_csv(csv_path)
    assert len(rows) >= 3
    f_last = frequency_grid(2000.0, 3200.0, 1.001)[len(rows) - 1]
    ref = run_sweep(SweepSpec(values={}, **{**grid, 'f_stop': float(f_last)}))
    assert rows == [{**r} for r in read_back(ref, tmp_path)]
    summary = json.loads((tmp_path / 'sweep.json').read_text())
    assert summary['outcome'] == 'interrupted' and summary['rows'] == len(rows)


def read_back(rows, tmp_path):
    write_csv(rows, tmp_path / 'ref.csv')
    return read_csv(tmp_path / 'ref.csv')
