"""uwarm_control: the arm's controllers (ADRC variants, PD-FL, CSMC, PID-FL, PID) behind one contract.

The pure cores (``base``, ``controllers``, ``nonlinear``, ``td``, ``eso``, ``adrc``,
``reference``, ``loop_runner``) import no ROS, so they run in tests, offline sweeps (uwarm_lab,
above this package and the simulator) and any Python session (``source scripts/env.sh``) exactly
as inside adrc_node. This package imports neither the simulator nor dask.
Start at ``controllers.make_controller``; the set of controllers is ``registry`` (one descriptor each,
``descriptor``; other packages add theirs by an entry point: docs/adding_a_controller.md).
"""
