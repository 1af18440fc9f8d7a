# Feedback-linearized PD baseline (paper Sect. 5's comparison; gains not given there):
#   tau = rho M(q) (ddqd + Kd e' + Kp e) + C q' + D q' + G,   e = qd - q
# on the nominal model of config/arm.yaml (uwarm_control.model_based.PdFl), saturated like every
# controller. `rho` (Eq. 18) is the shared key in config/adrc.yaml. adrc_node hosts all
# controllers, hence the section name.
adrc_node:
  ros__parameters:
    pd_fl:
      # Tuned by uwarm_lab.tuning (same cases, cost, budget and seed as ADRC and CSMC;
      # record in config/tuned/pd_fl.json). Must satisfy the sampled-PD limits at rho 0.7-1.3.
      kp: [81.69, 102.9]  # 1/s^2, tuned
      kd: [16.27, 11.69]  # 1/s, tuned
