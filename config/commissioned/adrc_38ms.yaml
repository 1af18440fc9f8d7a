# adrc for a command delay known to be 38 +- 5 ms
# (uwarm_lab.tuning: the one procedure, with the delay commissioned).
# Written by: python -m uwarm_lab.tuning --controllers adrc --delay-known 0.038 --set eso.order=4 --model config/commissioned/sim_identified.yaml --workers 2 --write
# The record (every run's cost, the margins): the .json beside this file.
# The arm's model and friction: config/commissioned/sim_identified.yaml (uwarm identify's overlay), carried over below.
# Load it as the profiles' model (uwarm launch sim --arg model=THIS_FILE). The default gains
# (config/adrc.yaml) stay the ones for a delay nobody knows (0-30 ms).
/**:
  ros__parameters:
    friction:
      coulomb: [0.996452, 0.590115]
      velocity_scale: [0.02, 0.02]
      viscous: [0.35704, 0.187071]
    identified:
      cd1: 0.768241
      cd2: 1.18893
      fc1: 0.996452
      fc2: 0.590115
      fv1: 0.35704
      fv2: 0.187071
      g1_cos: 5.63136
      g1_sin: -0.0138611
      g2_cos: 1.6461
      g2_sin: -0.000451277
      h_added: 0.0468773
      h_rigid: 0.104917
      m11: 0.615254
      m11_cc: 0.113655
      m12: 0.102237
      m22: 0.175799
    loop:
      command_delay_s: 0.038
adrc_node:
  ros__parameters:
    eso:
      kind: linear
      omega_o: [23.71, 22.19]
      order: 4
    law:
      kind: linear
      omega_c: [3.813, 4.991]
