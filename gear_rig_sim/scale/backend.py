"""
One way to run a list of independent tasks: on the local process pool or on a Dask cluster.

:func:`run_tasks` is what ``batch_sweep``, ``paper_study``, ``continuation`` and ``regime_map``
share. A task is ``fn(item)`` with ``fn`` a module-level function (it is sent by reference and
imported where it runs) and ``item`` plain picklable data (a :class:`~sweep.runner.SweepSpec`, a
dict of validated values); it returns plain data and writes nothing where it runs. The caller
writes every file, case by case, from ``on_done`` as the results arrive.

Where the tasks run (:class:`Cluster`):

* ``None``: today's process pool (``spawn``, one process per core or ``jobs``), or in this
  process for one task or ``jobs=1``. The results are the same bytes as before.
* ``Cluster(address='tcp://host:8786')``: a running Dask scheduler and its workers.
* ``Cluster(local_workers=N)``: a ``LocalCluster`` of N worker processes, one thread each, its
  scheduler and dashboard on 127.0.0.1, started and stopped here.

What the caller can count on:

* Results in the order given; ``on_done(index, result)`` in the order they finish.
* A task that raises on its worker does not stop the others: its result is a
  :class:`TaskError` (exception type and message).
* A Dask worker that dies mid-task: the scheduler re-runs the task on another worker (up to
  ``distributed.scheduler.allowed-failures``, default 3, deaths per task; then the task's
  result is a ``KilledWorker`` :class:`TaskError`). ``retries`` re-runs tasks whose failure
  happened outside ``fn`` (e.g. unpickling on the worker); errors of ``fn`` itself are
  deterministic and are not retried.
* No worker connected for ``Cluster.lost_timeout`` seconds, or no scheduler: :class:`ClusterLost`,
  carrying the results that did arrive (``None`` for the others).
* SIGINT: :class:`Interrupted`, carrying the results that arrived; pool processes are stopped,
  Dask tasks cancelled.
* On Dask, each worker loads the compiled kernels once, from the :class:`plugin.WarmUp` worker
  plugin, before its first task.
"""
from __future__ import annotations

import logging
import os
import signal
import socket
import time
import uuid
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any, Callable, Sequence

from .progress import ProgressLine

#: exit status of a command when a case raised on its worker (the other cases are written)
EXIT_TASK_FAILED = 3
#: exit status when the cluster went away (or was never there); the finished cases are written
EXIT_CLUSTER_LOST = 4

DEFAULT_RETRIES = 2
#: seconds without any worker before a Dask run gives up
DEFAULT_LOST_TIMEOUT = 60.0
CONNECT_TIMEOUT_S = 10.0
_POLL_S = 0.05
_CHECK_S = 0.5


@dataclass(frozen=True)
class Cluster:
    """Where Dask tasks run: a scheduler ``address`` or a ``LocalCluster`` of ``local_workers``."""

    address: str | None = None
    local_workers: int | None = None
    lost_timeout: float = DEFAULT_LOST_TIMEOUT

    def describe(self) -> str:
        if self.local_workers:
            return f'a local Dask cluster of {self.local_workers} workers'
        return f'the Dask scheduler at {self.address}'


@dataclass(frozen=True)
class TaskError:
    """A task that raised where it ran: the exception's type and its message."""

    kind: str
    reason: str

    def __str__(self) -> str:
        return self.reason


@dataclass(frozen=True)
class TaskStat:
    """Where and how long one task ran; ``order`` 1 is the first task its process ran."""

    index: int
    worker: str
    seconds: float
    order: int


class ClusterLost(RuntimeError):
    """The Dask cluster went away (or could not be reached); ``results`` as far as they came."""

    def __init__(self, message: str, results: list):
        super().__init__(message)
        self.results = results


class Interrupted(KeyboardInterrupt):
    """SIGINT during a run; ``results`` holds the tasks that had finished (``None`` the others)."""

    def __init__(self, results: list):
        super().__init__('interrupted')
        self.results = results


_tasks_run = 0                  # per process: the order of a task on its worker


def _call(fn: Callable, item: Any, index: int) -> tuple[Any, TaskStat]:
    """Return the task as it runs on a worker: fn's result (or a TaskError) and its timing."""
    global _tasks_run
    _tasks_run += 1
    t0 = time.perf_counter()
    try:
        out = fn(item)
    except Exception as exc:            # noqa: BLE001 - reported per task, the run goes on
        out = TaskError(type(exc).__name__, _one_line(exc))
    return out, TaskStat(index, f'{socket.gethostname()}:{os.getpid()}',
                         time.perf_counter() - t0, _tasks_run)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def _ignore_sigint() -> None:
    # pool processes leave SIGINT to the parent, which stops them (no tracebacks from each)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_tasks(fn: Callable, items: Sequence, *, cluster: Cluster | None = None,
              jobs: int | None = None, weights: Sequence[int] | None = None,
              on_done: Callable[[int, Any], None] | None = None,
              log: Callable[[str], None] | None = None, progress_stream=None,
              label: str = '', retries: int = DEFAULT_RETRIES, warm_up: bool = True,
              stats: list | None = None) -> list:
    """
    Run ``fn(item)`` for every item; the results (or :class:`TaskError`) in the order given.

    ``weights`` (points per task) feed the progress line drawn on ``progress_stream`` when it
    is a terminal; ``log`` gets the one-off messages (the dashboard address); ``stats``, if a
    list, receives a :class:`TaskStat` per task that ran to the end.
    """
    items = list(items)
    results: list = [None] * len(items)
    bar = ProgressLine(progress_stream, len(items), list(weights) if weights else None, label)
    say = log or (lambda msg: None)

    def finish(i: int, out: Any, stat: TaskStat | None) -> None:
        results[i] = out
        if stats is not None and stat is not None:
            stats.append(stat)
        bar.clear()
        if on_done is not None:
            on_done(i, out)
        bar.advance(i)

    def message(text: str) -> None:
        bar.clear()
        say(text)
        bar.draw()

    try:
        if cluster is None:
            _run_pool(fn, items, jobs, finish, bar)
        else:
            _run_dask(fn, items, cluster, retries, warm_up, finish, message, bar, results)
    except KeyboardInterrupt:
        raise Interrupted(results) from None
    finally:
        bar.close()
    return results


def _run_pool(fn, items, jobs, finish, bar) -> None:
    n = len(items)
    jobs = jobs or os.cpu_count() or 1
    if jobs == 1 or n == 1:
        for i, item in enumerate(items):
            finish(i, *_call(fn, item, i))
        return
    pool = ProcessPoolExecutor(max_workers=min(jobs, n), mp_context=get_context('spawn'),
                               initializer=_ignore_sigint)
    futures = {pool.submit(_call, fn, item, i): i for i, item in enumerate(items)}
    clean = False
    try:
        pending = set(futures)
        while pending:
            ready, pending = wait_futures(pending, timeout=_CHECK_S, return_when=FIRST_COMPLETED)
            for f in sorted(ready, key=futures.get):
                try:
                    out, stat = f.result()
                except Exception as exc:    # noqa: BLE001 - e.g. BrokenProcessPool
                    out, stat = TaskError(type(exc).__name__,
                                          f'its worker process failed: {_one_line(exc)}'), None
                finish(futures[f], out, stat)
            bar.draw()
        clean = True
    finally:
        if clean:
            pool.shutdown(wait=True)
        else:                           # interrupted (or on_done raised): stop our processes
            procs = list((getattr(pool, '_processes', None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                p.terminate()
            for p in procs:
                p.join(timeout=5)


def _dashboard(client, local: bool) -> str:
    try:
        link = client.dashboard_link
    except Exception:                   # noqa: BLE001 - a scheduler started with --no-dashboard
        link = None
    if not link:
        return 'dashboard: none (the scheduler reports no HTTP service)'
    note = ''
    if local:
        import importlib.util
        if importlib.util.find_spec('bokeh') is None:
            note = ' (its plots need bokeh, which is not installed here)'
    return f'dashboard: {link}{note}'


def _run_dask(fn, items, cluster: Cluster, retries, warm_up, finish, message, bar,
              results) -> None:
    import dask
    from distributed import Client, LocalCluster, as_completed

    n = len(items)
    for name in ('distributed', 'distributed.client', 'distributed.scheduler'):
        logging.getLogger(name).setLevel(logging.ERROR)
    local = None
    client = None
    with dask.config.set({'distributed.comm.timeouts.connect': f'{CONNECT_TIMEOUT_S}s'}):
        try:
            if cluster.local_workers:
                local = LocalCluster(n_workers=cluster.local_workers, threads_per_worker=1,
                                     processes=True, host='127.0.0.1',
                                     dashboard_address='127.0.0.1:0',
                                     silence_logs=logging.ERROR)
                client = Client(local, timeout=CONNECT_TIMEOUT_S)
            else:
                client = Client(cluster.address, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            if local is not None:
                local.close()
            raise ClusterLost(f'cannot reach {cluster.describe()}: {_one_line(exc)}',
                              results) from None
        futures = []
        try:
            message(_dashboard(client, local is not None))
            if warm_up:
                from .plugin import PLUGIN_NAME, WarmUp
                try:
                    client.register_plugin(WarmUp(), name=PLUGIN_NAME)
                except Exception as exc:  # noqa: BLE001 - the tasks will say what is wrong
                    message(f'the worker warm-up failed: {_one_line(exc)}')
            token = uuid.uuid4().hex[:8]
            prefix = getattr(fn, '__name__', 'task')
            futures = [client.submit(_call, fn, item, i, key=f'{prefix}-{i}-{token}',
                                     pure=False, retries=retries)
                       for i, item in enumerate(items)]
            index = {f.key: i for i, f in enumerate(futures)}
            ac = as_completed(futures)
            since = None                # no worker since
            last_check = time.monotonic()
            done = 0
            while not ac.is_empty():
                batch = ac.next_batch(block=False)
                lost = False
                for f in sorted(batch, key=lambda f: index[f.key]):
                    i = index[f.key]
                    if f.status == 'finished':
                        out, stat = f.result()
                    elif f.status == 'error':
                        exc = f.exception()
                        out, stat = TaskError(type(exc).__name__, _one_line(exc)), None
                    else:               # cancelled: the scheduler is gone
                        lost = True
                        continue
                    f.release()
                    done += 1
                    finish(i, out, stat)
                if lost:
                    raise ClusterLost(f'lost {cluster.describe()} ({done}/{n} cases finished)',
                                      results)
                if batch:
                    continue
                now = time.monotonic()
                if now - last_check >= _CHECK_S:
                    last_check = now
                    try:
                        workers = len(client.nthreads())
                    except Exception:   # noqa: BLE001 - the scheduler does not answer
                        workers = 0
                    if workers:
                        since = None
                    elif since is None:
                        since = now
                    elif now - since >= cluster.lost_timeout:
                        raise ClusterLost(
                            f'no worker at {cluster.describe()} for '
                            f'{cluster.lost_timeout:g} s; gave up with {done}/{n} cases '
                            'finished', results)
                    bar.draw()
                time.sleep(_POLL_S)
        finally:
            left = [f for f in futures if f.status == 'pending']
            try:
                if left:
                    client.cancel(left)
                client.close(timeout=5)
            except Exception:           # noqa: BLE001 - closing a client whose scheduler died
                pass
            if local is not None:
                local.close(timeout=10)
