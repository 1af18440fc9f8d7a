# reference_node: publishes the joint reference (position, velocity, acceleration) on /reference.
reference_node:
  ros__parameters:
    joints: [joint1, joint2]
    reference:
      kind: eq17                 # the paper's Eq. 17; scenarios may override
    # The approach after a start (current pose -> the source's first point) and the stop of a hold:
    # quintics as fast as these joint limits allow (uwarm_control.engaged_reference). Assumption: a
    # deliberate, slow move at the pool (under a tenth of the FHA-C's 2 pi rad/s, and of the
    # ~8.3 rad/s^2 the torque headroom allows: uwarm_control.planning.timing).
    approach:
      velocity_limit: [0.5, 0.5]       # rad/s
      acceleration_limit: [1.0, 1.0]   # rad/s^2
