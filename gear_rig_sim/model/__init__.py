"""
The physics core of the rig, without ROS.

No ROS in here, so it can be tested, benchmarked and batch-swept alone.
"""
from .gear_pair import GearPair
from .params import PARAMETERS, ParameterError

__all__ = ['GearPair', 'PARAMETERS', 'ParameterError']
