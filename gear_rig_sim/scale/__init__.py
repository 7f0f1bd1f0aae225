"""
Scale-out: independent tasks (one sweep, one continuation) on the local pool or a Dask cluster.

The local process pool or a Dask cluster, with the same results either way. Pure Python, no ROS,
no command line.

``backend`` runs the tasks (:func:`backend.run_tasks`), ``options`` reads ``--cluster`` for the
three commands that use it, ``progress`` is the console line of a multi-case run and ``warmup``
loads the compiled kernels once per worker.
"""
