"""Shared pytest setup: DDS isolation for every test session.

At session start this claims a ROS domain id that no other pytest session on this
machine holds (an exclusive flock on /tmp/gear_rig_sim_domains/<id>.lock, kept for the
whole session), so parallel runs never cross-talk. It also confines discovery to
localhost and keeps ROS logs out of ~/.ros.

rclpy is imported only inside the ``rclpy_context`` fixture, so tests of the pure
physics model do not pay for importing it.
"""
import fcntl
import os
import shutil
import tempfile

import pytest

DOMAIN_LOCK_DIR = '/tmp/gear_rig_sim_domains'
DOMAIN_IDS = range(1, 101)  # 0 is the default every other ROS process uses

_domain_lock_file = None
_domain_id = None
_created_log_dir = None


def _claim_domain_id():
    """Return a domain id locked for this process; the lock lives until the process ends."""
    global _domain_lock_file
    os.makedirs(DOMAIN_LOCK_DIR, exist_ok=True)
    try:
        os.chmod(DOMAIN_LOCK_DIR, 0o1777)  # let other users' sessions claim ids too
    except OSError:
        pass
    for domain_id in DOMAIN_IDS:
        path = os.path.join(DOMAIN_LOCK_DIR, f'{domain_id}.lock')
        try:
            lock_file = open(path, 'a+')
        except OSError:
            continue
        try:
            fcntl.flock(lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock_file.close()
            continue
        lock_file.seek(0)
        lock_file.truncate()
        lock_file.write(f'{os.getpid()}\n')
        lock_file.flush()
        _domain_lock_file = lock_file
        return domain_id
    raise RuntimeError(
        f'all ROS domain ids {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1} are locked in '
        f'{DOMAIN_LOCK_DIR}: too many pytest sessions running at once')


def pytest_configure(config):
    global _domain_id, _created_log_dir
    if _domain_id is not None:
        return
    _domain_id = _claim_domain_id()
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
    """The ROS domain id this pytest session holds exclusively."""
    return _domain_id


@pytest.fixture
def ros_env(ros_domain_id):
    """A full copy of os.environ for subprocesses, with this session's DDS isolation.

    Pass the WHOLE environment: the venv's ros-wheels-bootstrapper marks a process as
    bootstrapped with a variable, and a child that inherits that marker without
    LD_LIBRARY_PATH cannot import rclpy.
    """
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env


@pytest.fixture
def rclpy_context(ros_domain_id):
    """A fresh, initialised rclpy Context on this session's domain; shut down afterwards.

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
