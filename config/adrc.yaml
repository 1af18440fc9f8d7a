# ADRC of the 2-DOF underwater arm (Tang et al. 2023). Read by
# uwarm_control.adrc_config.AdrcConfig.from_params (flat dotted keys, as rclpy sees them) through
# uwarm_control.controllers.make_controller("adrc"). Per-joint lists are [joint1, joint2]; a
# scalar applies to both joints. adrc_node hosts every controller; `rho` here is read by all.
#
# Running variant: linear ESO + linear law (eso.kind, law.kind), bandwidths tuned by
# uwarm_lab.tuning (the one procedure used for every controller; record in
# config/tuned/adrc.json). Why not Table 3 at 20 Hz: its observer's slow poles sit near
# 3 rad/s and cannot follow Eq. 19: RMSE 0.200/0.222 rad on paper_disturbance (`make demo`'s run).
# The paper's ADRC stays available, unchanged, as controller `adrc_paper`: the code's
# defaults (AdrcConfig()), which are Table 3 plus the 20 Hz choices below; the Table 3 keys
# in this file equal them and are used when eso.kind / law.kind are set back to
# nonlinear / fhan (tests/test_adrc.py checks both).
#
# Closed-loop numbers quoted below: Eq. 17 reference, Eq. 19 disturbance from 10 s, 20 s,
# start 0.1 rad below qd(0) at rest, arm = uwarm_sim defaults, plant RK4 at 1 ms; RMSE of
# qd - q over t >= 3 s, joint1/joint2, in rad. Reproduce: .venv/bin/python tests/test_adrc_closed_loop.py
# The 20 Hz figures hold with the rig's slew limit (arm.torque_rate_limit, config/arm.yaml). The
# 1 kHz ones were measured without it, as the paper's fine-step simulation had none. With it,
# Table 3's NLSEF at 1 kHz (kp = 1/h1^2 = 1e4 s^-2) asks for faster torque than 280 / 110 N m/s,
# and the loop limit-cycles: 0.69 / 1.31 (defaults).
adrc_node:
  ros__parameters:
    # Eq. 18: tau = rho M(q) U. 1.0 = the nominal model (paper Sect. 5.1 also uses 0.7, 1.3).
    rho: 1.0
    bumpless:
      # assumption: time constant of the first-order blend from the previous controller's
      # torque when PD-FL or CSMC takes over (uwarm_control.base; ADRC initializes its
      # observer instead): 5 periods at 20 Hz, short next to the reference's ~8 s period.
      tau_s: 0.25
    td:
      r: [10.0, 10.0]  # Table 3
      # Table 3: the paper's explicit-Euler step for Eq. 7. Informational only: our TD is
      # discretized exactly at the control period (matrix exponential, qd held), which is
      # the h -> 0 limit of the paper's filter at any rate.
      h: 0.01
    eso:
      # linear: LESO by bandwidth (Gao 2003), exact current-estimator form at the rate
      # (error poles at exp(-omega_o dt)); nonlinear: the paper's Eq. 11 with the b/alpha/delta below.
      kind: linear
      omega_o: [27.73, 40.55]  # rad/s, tuned (uwarm_lab.tuning, config/tuned/adrc.json)
      # 3: states (q, q', f); 4: also f', the disturbance's rate (no lag on a ramp, where order 3
      # lags by 3 f'/omega_o). Order 4 tuned by the same procedure tracks better (demo 0.0172 /
      # 0.0317 rad) but fails 3.5 % of a held-out study (a heavy payload with rho 0.7: too little
      # loop gain for its four poles): bench/results/eso_order.md. Order 3 fails none.
      order: 3
      b1: [2000.0, 2000.0]  # Table 3
      b2: [1290.0, 1936.0]  # Table 3
      b3: [1200.0, 780.0]  # Table 3
      alpha: [1.0, 0.5, 0.25]  # source: paper Sect. 3, text after Eq. 5 ("usually set as")
      delta: [0.03, 0.03]  # Table 3
      # assumption (measured): backward-Euler sub-steps per control period. Open loop at
      # 20 Hz the steady z3 error vs a Radau solution of Eq. 11 is 0.065 (1 sub-step),
      # 0.0068 (10), 0.0014 (50) rad/s^2 on a 2.2 rad/s^2 signal (first order in the
      # sub-step); in closed loop 1/3/10/50 sub-steps give 0.196/0.190/0.188/0.187 rad on
      # joint 1. 10 costs ~1 us per sub-step (both joints).
      substeps: 10
    law:
      # linear: u = kp (qd - z1) + kd (dqd - x2) by controller bandwidth, kp/kd matched to the
      # rate so the nominal tracking poles sit at exp(-omega_c dt) (adrc.linear_law_gains);
      # fhan: the paper's NLSEF with the nlsef.* gains below.
      kind: linear
      omega_c: [9.879, 8.491]  # rad/s, tuned (uwarm_lab.tuning, config/tuned/adrc.json)
    nlsef:
      r1: [100.0, 100.0]  # Table 3
      # Table 3. Used as is where the rate allows (1 kHz); raised by kd_dt_max below at 20 Hz.
      h1: [0.01, 0.01]
      c: [2.7, 1.3]  # Table 3
      # assumption (measured): fhan's linear zone is a PD with kd = 2 c / h1; sampled at dt it
      # is unstable for kd dt >= 2 (Jury), so h1 = max(h1, 2 c dt / kd_dt_max). At 20 Hz this
      # gives h1 = 0.27 / 0.13 s; at 1 kHz Table 3's 0.01 is kept. .inf restores Table 3:
      # at 20 Hz that chatters bang-bang (RMS torque step 9.9/3.5 N m, RMSE 0.70/1.58). 1.6
      # tracks better at rho = 1 (0.085/0.086) but chatters at rho = 1.3 (rho scales the loop
      # gain). 1.0 for the pool's delays: the largest whose runs with 0-30 ms of command delay
      # (the robustness study on the tuning's training seed) fail at most 1 %, ADRC's own bar;
      # stiffer ones limit-cycle (bench/results/adrc_paper_rate.md). On the ideal plant it gives
      # 0.188/0.210 (rho 1), 0.142/0.162 (1.3), 0.279/0.297 (0.7).
      kd_dt_max: 1.0
      # assumption (measured), deviates from the paper: the paper feeds the ESO's z2 to fhan.
      # With Table 3's observer z2 lags (l1/l3 = 0.12 s^2: a velocity bias of 0.12 s^2 times
      # the rate of change of the total disturbance), and the tracking error grows as
      # 2 c h1 times that bias: 1.87/0.80 rad at 20 Hz (0.84/1.32 with chatter at Table 3's
      # h1), 0.118/0.149 at 1 kHz. "measured" uses the joint-state velocity (z2 where it is
      # missing/non-finite): 0.188/0.210 at 20 Hz, 0.0009/0.0023 at 1 kHz. "eso" restores
      # the paper.
      velocity: measured
    reference:
      # assumption (measured): "direct" takes v1 = qd, v2 = dqd from the analytic reference;
      # "td" runs the paper's TD on qd (lag ~ 2/r = 0.2 s). direct 0.188/0.210 vs td
      # 0.234/0.242 at 20 Hz; 0.0009/0.0023 vs 0.058/0.061 at 1 kHz.
      mode: direct
      # assumption (measured): u += ddqd (td mode: the TD's own acceleration). Small gain:
      # 0.188/0.210 with vs 0.194/0.209 without (direct, 20 Hz).
      feedforward: true
