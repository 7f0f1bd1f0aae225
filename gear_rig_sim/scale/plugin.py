"""
The Dask worker plugin that warms a worker up once, when it joins (imports ``distributed``).

Registered by :func:`backend.run_tasks` under one fixed name and as idempotent, so a second
command against the same cluster does not register it again, and workers that join later run
it as they start, before their first task.
"""
from __future__ import annotations

from distributed.diagnostics.plugin import WorkerPlugin

PLUGIN_NAME = 'gear_rig_sim.warm_up'


class WarmUp(WorkerPlugin):
    """Runs :func:`warmup.warm_up` in the worker's process; the seconds go on the worker."""

    idempotent = True
    name = PLUGIN_NAME

    def setup(self, worker):
        from .warmup import warm_up
        # blocking on purpose: with one thread a task cannot start before the kernels are in
        worker.gear_rig_sim_warm_up_s = warm_up()
