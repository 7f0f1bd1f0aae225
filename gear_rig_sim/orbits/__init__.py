"""
Periodic orbits of the gear pair: shooting, Floquet stability and continuation.

Pure numerics on :mod:`gear_rig_sim.model` (no ROS): ``flow`` (the period map on the kernel),
``segments`` (multiple shooting), ``shooting`` (Newton), ``floquet`` (multipliers),
``continuation`` (pseudo-arclength: ``branch`` its settings and result, ``arclength`` the
predictor-corrector, ``special_points`` their detection and location), ``output`` (CSV, JSON,
PNG). ``docs/orbits.md`` describes the method.
"""
from .branch import ContinuationResult, ContinuationSettings
from .continuation import continue_branch
from .output import branch_series

__all__ = ['ContinuationResult', 'ContinuationSettings', 'continue_branch', 'branch_series']
