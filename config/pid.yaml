# Independent-joint PID with gravity and buoyancy feedforward, the industrial default:
#   tau = Kp e + Ki int e + Kd e' + G(qd) + tau_ff,   e = qd - q,  per joint, no inertia model
# (uwarm_control.integral_laws.Pid): what ros2_control's pid_controller (control_toolbox PID with
# conditional-integration anti-windup) runs with a feedforward term, here the nominal model's
# weight minus buoyancy at the reference (config/arm.yaml) plus the nominal friction. Saturated and
# slewed like every controller. `rho` does not apply. Section: adrc_node hosts all controllers.
adrc_node:
  ros__parameters:
    pid:
      # Tuned by uwarm_lab.tuning (same cases, cost, budget and seed as every controller;
      # record in config/tuned/pid.json). Must keep each joint's sampled PID loop stable over the
      # nominal joint inertia's range.
      kp: [26.36, 6.192]  # N m/rad, tuned
      ki: [60.01, 8.726]  # N m/(rad s), tuned
      kd: [4.927, 1.766]  # N m s/rad, tuned
