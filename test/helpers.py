"""Small helpers shared by the ROS tests (import with ``from helpers import spin_until``)."""
import time


def spin_until(executor, predicate, timeout):
    """Spin ``executor`` in 10 ms steps until ``predicate()`` is true or ``timeout`` s pass.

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
