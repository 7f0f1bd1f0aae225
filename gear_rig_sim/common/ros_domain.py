"""
Claim a ROS domain id no other process on this machine holds, so parallel runs never meet.

Used by the demo and by the test suite. The claim is an exclusive ``flock`` on
``/tmp/gear_rig_sim_domains/<id>.lock`` held for the life of the returned file object.
"""
from __future__ import annotations

import fcntl
import os

DOMAIN_LOCK_DIR = '/tmp/gear_rig_sim_domains'
DOMAIN_IDS = range(1, 101)  # 0 is the default every other ROS process uses


def claim_domain_id(ids=DOMAIN_IDS, lock_dir=DOMAIN_LOCK_DIR):
    """Return ``(domain_id, lock_file)``; the id is ours until ``lock_file`` is closed."""
    os.makedirs(lock_dir, exist_ok=True)
    try:
        os.chmod(lock_dir, 0o1777)  # let other users' sessions claim ids too
    except OSError:
        pass
    for domain_id in ids:
        path = os.path.join(lock_dir, f'{domain_id}.lock')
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
        return domain_id, lock_file
    raise RuntimeError(f'all ROS domain ids {ids.start}..{ids.stop - 1} are locked in {lock_dir}')


def isolated_env(domain_id: int, base=None) -> dict:
    """Return the whole environment (the wheels' bootstrapper needs it all) on a private domain."""
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env
