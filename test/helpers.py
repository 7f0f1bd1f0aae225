"""
The one home of the helpers the ROS tests share (``from helpers import spin_until``).

* :func:`installed_executable`: what ``ros2 run gear_rig_sim <exe>`` runs;
* :func:`run_executable`: run one to completion and return (exit code, stderr lines);
* :func:`launch`, :func:`stop` and :class:`Processes`: the one way a test starts a process
  that runs beside it (its own session, its output in a log file) and stops it again;
  :func:`ros_args` writes a node's ``--ros-args``;
* :func:`spin_until`: spin an executor until a condition holds (never a fixed sleep);
* :class:`RigHarness`: a sim node and others on one executor, with a recording client.
"""
import os
import signal
import subprocess
import time
from pathlib import Path

#: the repository root, and the golden CSVs written before the package was reorganised
REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / 'test' / 'golden'


def installed_executable(exe):
    """
    Return what `ros2 run gear_rig_sim <exe>` runs.

    <prefix>/lib/gear_rig_sim/<exe>, found through the ament index as ros2cli finds it.
    """
    from ament_index_python.packages import get_package_prefix
    path = Path(get_package_prefix('gear_rig_sim')) / 'lib' / 'gear_rig_sim' / exe
    assert path.is_file(), f'{path} missing: run `make build`'
    return path


def run_executable(exe, args, env, timeout=60.0, cwd=None):
    """Run an installed executable to its end: (exit code, its stderr as lines)."""
    done = subprocess.run([str(installed_executable(exe)), *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)
    return done.returncode, [line for line in done.stderr.splitlines() if line.strip()]


def ros_args(params=None, remaps=()) -> list:
    """Return ``--ros-args`` with a ``-r`` per remap and a ``-p name:=value`` per parameter."""
    out = ['--ros-args']
    for r in remaps:
        out += ['-r', r]
    for k, v in (params or {}).items():
        if isinstance(v, list):
            v = '[' + ','.join(f"'{x}'" for x in v) + ']'
        elif isinstance(v, bool):
            v = str(v).lower()
        out += ['-p', f'{k}:={v}']
    return out


def launch(argv, env, log_path, **popen):
    """
    Start ``argv`` in its own session, stdout and stderr into ``log_path``.

    The Popen carries ``log_path``; its own session lets :func:`stop` reach what it starts.
    """
    with open(log_path, 'w') as log:
        proc = subprocess.Popen([str(a) for a in argv], env=env, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True, **popen)
    proc.log_path = Path(log_path)
    return proc


def stop(proc, timeout=5.0, sig=signal.SIGINT):
    """
    Stop a launched process: ``sig``, then SIGKILL to its process group after ``timeout`` s.

    Return its exit code.
    """
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)     # what it started, and itself if it hung
    except (ProcessLookupError, PermissionError):
        pass
    return proc.wait()


class Processes:
    """The processes one test launched, each logging to ``<tmp_path>/<name>.log``."""

    def __init__(self, env, tmp_path):
        self.env, self.tmp, self.procs = env, Path(tmp_path), []

    def start(self, argv, name, env=None):
        """Launch ``argv``; return its Popen (with ``log_path``)."""
        proc = launch(argv, self.env if env is None else env, self.tmp / f'{name}.log')
        self.procs.append(proc)
        return proc

    def start_node(self, exe, params=None, name=None, remaps=(), args=()):
        """Launch the installed ``exe`` as ``ros2 run`` would, with ``--ros-args``."""
        argv = [installed_executable(exe), *args] + ros_args(params, remaps)
        return self.start(argv, name or exe)

    def close(self):
        """Stop every process still running, the last started first."""
        for proc in reversed(self.procs):
            stop(proc)


def spin_until(executor, predicate, timeout):
    """
    Spin ``executor`` in 10 ms steps until ``predicate()`` is true or ``timeout`` s pass.

    Returns True if the predicate became true, False on timeout. Use this instead of
    fixed sleeps: DDS discovery takes 0.1 s to about 3 s depending on announcements.
    """
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return False
        executor.spin_once(timeout_sec=0.01)


class RigHarness:
    """
    A sim node and any other nodes on one executor, plus a client node that records topics.

    The reusable form of test_sim_node.py's Probe pattern::

        h = RigHarness(context, sim_overrides={'paused': True})
        h.record('/sweep/odte', JointState)
        h.add(SweepNode(context=context, parameter_overrides=[...]))
        assert h.spin(lambda: ...)
        h.close()
    """

    def __init__(self, context, sim_overrides=None, timeout=10.0):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from gear_rig_sim.nodes.sim_node import SimNode
        self.context = context
        self.timeout = timeout
        params = [Parameter(k, value=v) for k, v in (sim_overrides or {}).items()]
        self.sim = SimNode(context=context, parameter_overrides=params)
        self.client = rclpy.create_node('rig_harness_client', context=context)
        self.ex = SingleThreadedExecutor(context=context)
        self.nodes = [self.sim, self.client]
        for n in self.nodes:
            self.ex.add_node(n)
        self.got = {}

    def add(self, node):
        """Put another node on the executor (it is destroyed by close())."""
        self.nodes.append(node)
        self.ex.add_node(node)
        return node

    def remove(self, node):
        """Take a node off the executor and destroy it (e.g. to make the sim vanish)."""
        self.ex.remove_node(node)
        self.nodes.remove(node)
        node.destroy_node()

    def record(self, topic, msg_type, qos=None):
        """
        Append every message on ``topic`` to ``self.got[topic]``.

        Subscribed reliable and deep, or with ``qos``.
        """
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        bucket = self.got.setdefault(topic, [])
        self.client.create_subscription(
            msg_type, topic, bucket.append,
            qos or QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
        return bucket

    def spin(self, predicate, timeout=None):
        return spin_until(self.ex, predicate, self.timeout if timeout is None else timeout)

    def watch_sim(self):
        """
        Record every topic of the sim (``self.got[topic]``) and wait until it is up.

        Up: its parameter services, sim control services and dte_batch are on the graph.
        """
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.parameter_client import AsyncParameterClient
        from rclpy.qos import QoSProfile
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger
        from gear_rig_sim.common import interface as ifc
        types = {ifc.DTE_BATCH: Float64MultiArray, ifc.CLOCK: Clock,
                 ifc.DIAGNOSTICS: DiagnosticArray}
        for topic in (ifc.JOINT_STATES, ifc.MESH_STATE, ifc.CLUTCH_STATES, ifc.CLUTCH_ENGAGED,
                      ifc.DTE_BATCH, ifc.CLOCK, ifc.DIAGNOSTICS):
            self.record(topic, types.get(topic, JointState), QoSProfile(depth=5000))
        self.params = AsyncParameterClient(self.client, 'sim_node')
        clients = [self.client.create_client(Trigger, f'/sim_node/{n}')
                   for n in ('pause', 'play', 'step', 'reset')]
        assert self.spin(lambda: self.params.services_are_ready()
                         and all(c.service_is_ready() for c in clients)
                         and self.client.count_publishers(ifc.DTE_BATCH) > 0)
        return self

    def set(self, **values):
        """Set sim parameters through its SetParameters service; the results."""
        from rclpy.parameter import Parameter
        fut = self.params.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        assert self.spin(fut.done), 'set_parameters got no answer'
        return fut.result().results

    def step(self, ticks):
        """Step ``ticks`` ticks through ~/step and wait until all their batches arrived."""
        from gear_rig_sim.common import interface as ifc
        assert self.set(step_ticks=ticks)[0].successful
        before = len(self.got[ifc.DTE_BATCH])
        r = self.call('step')
        assert r.success, r.message
        assert self.spin(lambda: len(self.got[ifc.DTE_BATCH]) >= before + ticks)
        self.spin(lambda: False, 0.05)            # drain the other topics
        return self.got[ifc.DTE_BATCH][before:]

    def call(self, service, srv_type=None, request=None, timeout=None):
        """
        Call ``service`` (a sim control service by its short name, e.g.

        ``'step'``, or a full name) from the client node and return the response (None on timeout).
        """
        if not service.startswith('/'):
            service = f'/sim_node/{service}'
        if srv_type is None:
            from std_srvs.srv import Trigger as srv_type
        cli = self.client.create_client(srv_type, service)
        if not self.spin(cli.service_is_ready, timeout):
            return None
        fut = cli.call_async(request or srv_type.Request())
        self.spin(fut.done, timeout)
        self.client.destroy_client(cli)
        return fut.result() if fut.done() else None

    def close(self):
        self.ex.shutdown()
        for n in self.nodes:
            n.destroy_node()
