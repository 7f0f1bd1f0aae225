"""
Loading (or compiling) the numba kernels once per worker process, before its first task.

A Dask worker runs :func:`warm_up` from :class:`backend.WarmUp` when it joins (or when the
plugin is registered), so no task pays for it. The kernels are ``cache=True``: on a machine
whose ``__pycache__`` already holds them this is the cost of loading them, else of compiling.
"""
from __future__ import annotations

import time


def warm_up() -> float:
    """Run every compiled kernel once on a tiny problem; the seconds it took."""
    t0 = time.perf_counter()
    import numpy as np

    from ..model.gear_pair import GearPair
    from ..model.rig import Rig
    from ..response.lyapunov import largest_lyapunov
    from ..response.poincare import reduced_size
    from ..response.point import AnalysisSettings
    from ..sweep.runner import SweepSpec, run_case

    values = {'clutch_config': 'CB', 'excitation': 'driver'}
    # the sweep loop without and with analysis (dte_out None and an array: two specialisations)
    run_case(SweepSpec(dict(values), 2500.0, 2500.0, 1.01, 'up', 10, 200))
    run_case(SweepSpec(dict(values), 2500.0, 2500.0, 1.01, 'up', 10, 200,
                       analysis=AnalysisSettings(poincare_periods=4, lyapunov=False)))
    # the Lyapunov pair only runs where a section is not periodic: call it directly
    model = GearPair.from_values(values)
    rig = Rig(model, 2500.0)
    rig.run(10)
    largest_lyapunov(model, rig.y, rig.clock, 2, np.ones(reduced_size(model)), discard=0)
    return time.perf_counter() - t0
