# Continuous sliding-mode control baseline (paper Sect. 5's comparison; gains not given there):
#   s = e' + lambda e,  tau = rho M(q) (ddqd + lambda e' + k sat(s / phi)) + C q' + D q' + G
# on the nominal model of config/arm.yaml (uwarm_control.model_based.Csmc): the model-based
# equivalent control plus a switching term k made continuous by the boundary layer phi.
# `rho` (Eq. 18) is the shared key in config/adrc.yaml; section: adrc_node hosts all controllers.
adrc_node:
  ros__parameters:
    csmc:
      # Tuned by uwarm_lab.tuning (same cases, cost, budget and seed as ADRC and PD-FL;
      # record in config/tuned/csmc.json). Inside the layer: a PD with kd = lambda + k/phi.
      lambda: [4.948, 4.082]  # 1/s, tuned
      k: [104.3, 82.33]       # rad/s^2, tuned
      phi: [8.378, 4.915]     # rad/s, tuned
      switching: sat      # sat (linear inside the layer) or tanh
