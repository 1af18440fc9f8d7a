"""uwarm_lab: the controllers on the simulated plant, offline and without ROS: ``offline`` (the
lockstep graph's loop in one process), ``experiment`` (``uwarm experiment``: runs and sweeps),
``tuning`` (one procedure for every controller), ``robustness`` (the Monte Carlo study) and
``distributed`` (where their runs execute: dask.distributed). Above uwarm_control and uwarm_sim,
which import neither it nor each other."""
