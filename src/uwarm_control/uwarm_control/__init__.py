"""uwarm_control: the arm's controllers (ADRC variants, PD-FL, CSMC, PID-FL, PID) behind one contract.

The pure cores (``base``, ``controllers``, ``nonlinear``, ``td``, ``eso``, ``adrc``,
``reference``, ``offline``, ``experiment``, ``tuning``) import no ROS, so they run in tests,
offline sweeps and any Python session (``source scripts/env.sh``) exactly as inside adrc_node.
Start at ``controllers.make_controller``; the set of controllers is ``registry`` (one descriptor each,
``descriptor``; other packages add theirs by an entry point: docs/adding_a_controller.md).
"""
