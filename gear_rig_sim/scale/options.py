"""
``--cluster`` and ``--cluster-timeout``: the one reading of them for every command.

``batch_sweep``, ``paper_study``, ``continuation`` and ``regime_map`` add the options with
:func:`add_cluster_arguments` and read them with :func:`cluster_from_args`; a bad value is a
``ParameterError`` named after the option, reported like every other bad input (exit 2).
"""
from __future__ import annotations

import math
import re

from ..model.params import ParameterError
from .backend import DEFAULT_LOST_TIMEOUT, EXIT_CLUSTER_LOST, EXIT_TASK_FAILED, Cluster

MAX_LOCAL_WORKERS = 256
_ADDRESS = re.compile(r'^(tcp|tls)://[A-Za-z0-9_.\-\[\]:]+:\d{1,5}$')

#: the exit codes the backend adds, for the commands' epilogs and docstrings
EXIT_TEXT = (f'{EXIT_TASK_FAILED} a case raised where it ran (named on stderr with its reason; '
             f'the other cases are written); {EXIT_CLUSTER_LOST} the Dask cluster was lost or '
             'not reachable (one line; the cases that finished are written)')


def add_cluster_arguments(group) -> None:
    group.add_argument(
        '--cluster', metavar='ADDRESS|local:N',
        help='run the cases as Dask tasks: on the scheduler at ADDRESS (tcp://HOST:PORT) or on '
             'a local cluster of N worker processes (local:N); default the local process pool')
    group.add_argument(
        '--cluster-timeout', metavar='S',
        help=f'with --cluster: give up (exit {EXIT_CLUSTER_LOST}) after S seconds without any '
             f'worker (default {DEFAULT_LOST_TIMEOUT:g})')


def parse_cluster(text: str | None, timeout: str | None = None) -> Cluster | None:
    """``tcp://host:port`` or ``local:N`` (and the timeout text) -> Cluster; None -> None."""
    if text is None:
        if timeout is not None:
            raise ParameterError('cluster-timeout', 'goes with --cluster')
        return None
    lost = DEFAULT_LOST_TIMEOUT
    if timeout is not None:
        try:
            lost = float(timeout)
        except ValueError:
            raise ParameterError('cluster-timeout', f'cannot read {timeout!r} as seconds') \
                from None
        if not (math.isfinite(lost) and lost > 0):
            raise ParameterError('cluster-timeout', f'{timeout!r} must be a number of seconds > 0')
    t = text.strip()
    if t.lower().startswith('local:'):
        n = t.split(':', 1)[1].strip()
        if not n.isdigit() or not 1 <= int(n) <= MAX_LOCAL_WORKERS:
            raise ParameterError('cluster', f'{text!r}: local:N needs N workers in '
                                 f'[1, {MAX_LOCAL_WORKERS}]')
        return Cluster(local_workers=int(n), lost_timeout=lost)
    if _ADDRESS.match(t):
        port = int(t.rsplit(':', 1)[1])
        if not 1 <= port <= 65535:
            raise ParameterError('cluster', f'{text!r}: port {port} is not in [1, 65535]')
        return Cluster(address=t, lost_timeout=lost)
    raise ParameterError('cluster', f'{text!r} is neither a scheduler address (tcp://HOST:PORT) '
                         'nor local:N')


def cluster_from_args(args, jobs=None) -> Cluster | None:
    """
    Return the Cluster the options name (None: the local pool).

    ``--jobs`` is for the pool only.
    """
    cluster = parse_cluster(getattr(args, 'cluster', None), getattr(args, 'cluster_timeout', None))
    if cluster is not None and jobs is not None:
        raise ParameterError('jobs', 'sets the local pool\'s processes; with --cluster the '
                             'workers are the cluster\'s')
    return cluster
