"""Periodic orbits of the gear pair: shooting, Floquet stability and continuation.

Pure numerics on :mod:`gear_rig_sim.model` (no ROS): ``flow`` (the period map on the kernel),
``shooting`` (Newton), ``floquet`` (multipliers), ``continuation`` (pseudo-arclength),
``output`` (CSV, JSON, PNG). ``docs/orbits.md`` describes the method.
"""
from .continuation import ContinuationResult, ContinuationSettings, continue_branch
from .output import branch_series

__all__ = ['ContinuationResult', 'ContinuationSettings', 'continue_branch', 'branch_series']
