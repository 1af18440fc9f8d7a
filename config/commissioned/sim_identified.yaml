# The arm identified by `uwarm identify` (uwarm_control.identification) from commissioning.mcap.
# Load it after config/arm.yaml: the controllers' nominal model becomes the identified one
# (uwarm_core.identified.nominal_model); the friction.* keys are the identified gear friction.
# Weighted least squares over 539 samples; RMS residual 0.0084 / 0.0125 N m; regressor condition 11.9.
/**:
  ros__parameters:
    identified:
      m11: 0.615254    # kg m^2, std 0.00152: M11's constant part: links, rotor 1, added mass
      m12: 0.102237    # kg m^2, std 0.000697: M12's constant part: link 2, added mass
      m22: 0.175799    # kg m^2, std 0.000648: M22: link 2, rotor 2, added mass
      h_rigid: 0.104917    # kg m^2, std 0.00211: rigid coupling m2 a1 c2 (M's cos q2 terms, Coriolis)
      h_added: 0.0468773    # kg m^2, std 0.00242: link 2's added-mass coupling a1 sum(m_a r dr)
      m11_cc: 0.113655    # kg m^2, std 0.00832: M11's cos^2 q2 term: link 2's added mass a1^2 sum(m_a dr)
      g1_sin: -0.0138611    # N m, std 0.00318: G1's sin q1 coefficient (weight - buoyancy)
      g1_cos: 5.63136    # N m, std 0.00143: G1's cos q1 coefficient
      g2_sin: -0.000451277    # N m, std 0.00064: the sin(q1+q2) coefficient of G1 and G2
      g2_cos: 1.6461    # N m, std 0.00168: the cos(q1+q2) coefficient of G1 and G2
      cd1: 0.768241    # -, std 0.0884: link 1's drag coefficient Cd
      cd2: 1.18893    # -, std 0.0144: link 2's drag coefficient Cd
      fc1: 0.996452    # N m, std 0.00157: joint 1's Coulomb friction
      fc2: 0.590115    # N m, std 0.00195: joint 2's Coulomb friction
      fv1: 0.35704    # N m s/rad, std 0.00592: joint 1's viscous friction
      fv2: 0.187071    # N m s/rad, std 0.00315: joint 2's viscous friction
    loop:
      command_delay_s: 0.01    # s, estimated (profile least squares), 1-sigma interval [0.009, 0.01] s: the controllers' model of the loop's delay
    friction:
      coulomb: [0.996452, 0.590115]          # N m per joint, Fc of Fc tanh(w / w_s)
      viscous: [0.35704, 0.187071]          # N m s/rad per joint
      velocity_scale: [0.02, 0.02]   # rad/s, w_s: held (actuators.friction_velocity_scale)
