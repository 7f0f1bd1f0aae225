"""
Shared pytest setup: DDS isolation for every test session.

At session start this claims a ROS domain id that no other pytest session on this
machine holds (an exclusive flock on /tmp/gear_rig_sim_domains/<id>.lock, kept for the
whole session), so parallel runs never cross-talk. It also confines discovery to
localhost and keeps ROS logs out of ~/.ros.

rclpy is imported only inside the ``rclpy_context`` fixture, so tests of the pure
physics model do not pay for importing it.
"""
import os
import shutil
import tempfile

import pytest

from gear_rig_sim.common.ros_domain import claim_domain_id, isolated_env

_domain_lock_file = None
_domain_id = None
_created_log_dir = None


def pytest_configure(config):
    global _domain_id, _domain_lock_file, _created_log_dir
    if _domain_id is not None:
        return
    _domain_id, _domain_lock_file = claim_domain_id()
    os.environ['ROS_DOMAIN_ID'] = str(_domain_id)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if not os.environ.get('ROS_LOG_DIR'):
        _created_log_dir = tempfile.mkdtemp(prefix='gear_rig_sim_ros_log_')
        os.environ['ROS_LOG_DIR'] = _created_log_dir


def pytest_unconfigure(config):
    global _domain_lock_file, _created_log_dir
    if _domain_lock_file is not None:
        _domain_lock_file.close()  # releases the flock
        _domain_lock_file = None
    if _created_log_dir is not None:
        shutil.rmtree(_created_log_dir, ignore_errors=True)
        _created_log_dir = None


def pytest_report_header(config):
    return (f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')} "
            f"ROS_LOG_DIR={os.environ.get('ROS_LOG_DIR')}")


@pytest.fixture(scope='session')
def ros_domain_id():
    """Return the ROS domain id this pytest session holds exclusively."""
    return _domain_id


@pytest.fixture
def ros_env(ros_domain_id):
    """
    Return a full copy of os.environ for subprocesses, with this session's DDS isolation.

    Pass the WHOLE environment: the venv's ros-wheels-bootstrapper marks a process as
    bootstrapped with a variable, and a child that inherits that marker without
    LD_LIBRARY_PATH cannot import rclpy.
    """
    return isolated_env(ros_domain_id)


@pytest.fixture
def rclpy_context(ros_domain_id):
    """
    Return a fresh, initialised rclpy Context on this session's domain; shut down afterwards.

    Create nodes with ``context=rclpy_context`` and executors with the same context.
    """
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory, ros_domain_id):
    """Record the real sim in process once per module, for the tests that read the bag."""
    import rclpy
    from rclpy.context import Context

    from recording import TICKS, SimRecording
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    out = tmp_path_factory.mktemp('sim') / 'rig_bag'
    try:
        run = SimRecording(context, out, TICKS, rec={'chunk_size': 64 * 1024,
                                                     'diagnostics_period': 0.1})
        run.destroy()            # the data is kept; the nodes must not leak into other tests
    finally:
        context.try_shutdown()
    yield run
