"""
Speed sweeps without ROS: the grid, the runner, the result files and the summary.

``batch_sweep``, ``sweep_node`` and the paper study share these modules, so a sweep planned,
measured and written here is the same whichever route runs it.
"""
