# Computed torque with integral action, the stronger model-based baseline:
#   tau = rho M(q) (ddqd + Kd e' + Kp e + Ki int e) + C q' + D q' + G + tau_ff,   e = qd - q
# on the nominal model of config/arm.yaml (uwarm_control.integral_laws.PidFl), saturated and slewed
# like every controller; the integral is conditionally integrated against both limits (anti-windup)
# and matched to the old torque on a bumpless take-over. `rho` (Eq. 18) is the shared key in
# config/adrc.yaml; tau_ff the nominal friction (config/arm.yaml friction:). adrc_node hosts all
# controllers, hence the section name.
adrc_node:
  ros__parameters:
    pid_fl:
      # Tuned by uwarm_lab.tuning (same cases, cost, budget and seed as every controller;
      # record in config/tuned/pid_fl.json). Must keep the sampled PID loop stable at rho 0.7-1.3.
      kp: [47.47, 73.32]   # 1/s^2, tuned
      ki: [219.8, 117.3]  # 1/s^3, tuned
      kd: [10.62, 14.82]   # 1/s, tuned
