# The physical arm (uwarm_core.model.ArmParams): Tang et al. 2023 Table 1/2 plus documented
# assumptions. Read by sim_node (the true plant) and by the controllers (their nominal model);
# ArmParams' code defaults equal these values. Arrays are [link/joint 1, link/joint 2].
# Frame: vertical plane, x horizontal, gravity along -y (arm.gravity_direction); q1 from the base
# x axis, q2 relative to link 1 (paper Fig. 1, Table 2: alpha = 0, a1 = a2 = 0.32 m).
# `actuators:` is read by the simulator only (uwarm_sim.actuators); controllers ignore it.
# `friction:` is the controllers' nominal friction, read by no plant.
/**:
  ros__parameters:
    loop:
      # The control loop's rate, one for every node: the sim's /joint_states and /clock, the driver's
      # cycle, the controller, the reference (uwarm_core.config.control_rate_hz). Source: paper
      # Sect. 6.2, a 0.05 s control period.
      rate_hz: 20.0
      # The controllers' model of the loop's delay, from a state's sampling to its torque at the drives
      # (ADRC's delay-aware ESO and predictor; every controller's margins, `uwarm margins`). Not the
      # simulator's delay (actuators.command_delay_s below, the plant's truth). Assumption while the rig's
      # delay is unknown: 15 ms, the middle of the 0-30 ms the robustness study draws (the paper's RS232 rig:
      # likely 15-30 ms; docs/decisions.md, "ADRC for a loop whose delay nobody knows"). `uwarm identify`
      # measures it from a commissioning bag into the overlay.
      command_delay_s: 0.015
    plant:
      # The engagement contract of every plant (sim_node and driver_node alike, uwarm_core.engagement):
      # while armed, no fresh command for more than this many control periods stops the plant (a hold,
      # below) until armed again. 3 periods = 0.15 s at 20 Hz, the driver's specified default, the same in
      # the sim (docs/decisions.md, "The command deadline").
      deadline_periods: 3.0
      # A stop (the deadline, `uwarm disarm`, a plant that stops) holds the arm where it is on the drives'
      # own loop, then, this long after with nobody arming, torque off. Assumption: 30 s, time for the person
      # at the pool to restart a controller and arm again; 0 gives torque off at every stop (docs/pool.md, stops).
      hold_timeout_s: 30.0
    arm:
      joint_names: [joint1, joint2]   # source: project convention (JointState names)
      link_mass: [2.38, 1.96]         # kg, source: paper Table 1
                                      # assumption: includes actuator housings (paper gives no separate masses)
      link_length: [0.32, 0.32]       # m, source: paper Table 1, D-H a_i of Table 2
      link_com: [0.16, 0.16]          # m from the joint, source: paper Sect. 2 (homogeneous links, COM at mid-link)
      link_izz: [0.0198, 0.0168]      # kg m^2 about the COM, source: paper Table 1
                                      # (slender-rod check m l^2/12 = 0.0203 / 0.0167: about the COM)
      rotor_inertia: [0.20, 0.067]    # kg m^2, output-side (reflected rotor) inertia added to M's diagonal,
                                      # source: Harmonic Drive FHA-C mini catalog, FHA-14C-100 / FHA-11C-100
                                      # (catalog range 0.20-0.215 / 0.067-0.069; lower values taken)
                                      # assumption: larger actuator on joint 1 (paper does not say which)
      torque_limit: [28.0, 11.0]      # N m, maximum torque, source: FHA-C mini catalog (FHA-14C-100 / -11C-100)
      continuous_torque: [6.8, 4.2]   # N m, allowable continuous torque, source: same catalog (warnings only)
      torque_rate_limit: [280.0, 110.0]  # N m/s, assumption: the rig's torque slew limit, full scale in 0.1 s
                                      # (2 periods at 20 Hz). uwarm_driver enforces it on every command and every
                                      # controller respects it itself, so its observer knows the torque applied
                                      # (one unaware of the driver's slew can limit-cycle at the torque limit:
                                      # docs/decisions.md, "Every controller slews")
      gravity: 9.81                   # m/s^2, assumption: standard gravity rounded
      gravity_direction: [0.0, -1.0]  # unit vector of gravity in the base frame: -y, the paper's simulation
                                      # frame (Eq. 17's q1 in [0, pi/2] then lifts link 1 above horizontal);
                                      # the pool scenario mounts the base differently (config/scenarios/pool_waves.yaml)
    water:
      enabled: true                   # false = vacuum: no buoyancy, drag or added mass (energy checks)
      density: 1000.0                 # kg/m^3, assumption: fresh-water pool (paper Fig. 10: 5 m x 1.5 m pool)
      link_diameter: [0.06, 0.06]     # m, assumption: each link a circular cylinder of 60 mm (the order of the
                                      # FHA-14C housing); sets buoyancy (V = pi D^2/4 l = 0.905 l/link),
                                      # drag and added mass; centre of buoyancy at mid-link
      drag_coefficient: [1.1, 1.1]    # assumption: circular cylinder in cross flow, subcritical Re
                                      # (D = 0.06 m, v <= 1 m/s: Re <= 6e4), where Cd ~ 1.0-1.2 (Hoerner,
                                      # Fluid-Dynamic Drag, 1965); Morison drag 0.5 rho Cd D |v_n| v_n per metre
      added_mass_coefficient: [1.0, 1.0]  # source: potential flow about a circular cylinder, Ca = 1
                                      # (added mass per metre Ca rho pi D^2/4 on the normal acceleration)
      strips: 16                      # Gauss-Legendre strips per link, assumption: enough; drag error <= 0.11 %
                                      # of the largest component vs 1000 strips (measured, v_n changing sign)
      current_velocity: [0.0, 0.0]    # m/s, uniform water velocity in the base frame; still water (paper Sect. 5)
      # Free surface and waves: used only with waves.enabled (otherwise the water is unbounded, as in
      # the paper's simulations). Linear (Airy) kinematics at every strip: velocity for drag, local
      # acceleration for the inertia force rho A (1 + Ca) a_n (Froude-Krylov + added mass).
      depth: 1.5                      # m, still-water depth, source: paper Fig. 10 (pool 5 m across, 1.5 m deep)
      joint1_depth: 0.0               # m, joint 1's axis below the still-water level, source: paper Sect. 6.1
                                      # ("the center of the first joint ... is flush with the water surface")
      waves:
        enabled: false                # paper Sect. 5: no waves in the simulations
        height: 0.1                   # m crest to trough, source: paper Sect. 6.1 (significant height 0.1 m,
                                      # "approximated by a sine": taken as a regular wave of that height)
        frequency_hz: 0.5             # source: paper Sect. 6.1 (peak frequency at most 0.5 Hz; the bound is taken)
        phase: 0.0                    # rad at t = 0 above joint 1, assumption
        heading_deg: 0.0              # deg between the wave's travel and the arm plane's horizontal axis,
                                      # assumption: waves run in the arm's plane (the largest joint torques)
        stretching: wheeler           # wheeler: kinematics stretched to the instantaneous surface, no flow above it;
                                      # none: linear theory up to the still-water level, no flow above it.
                                      # assumption: Wheeler (Wheeler 1970, the common engineering choice)
    friction:
      # The controllers' nominal gear friction (uwarm_core.model.NominalFriction): every model-based
      # controller adds Fc tanh(dqd / w_s) + b dqd on the reference velocity to its torque. Zero = no
      # feedforward. Source: none yet; the arm is not commissioned. `uwarm identify` writes these keys
      # into a config overlay from a commissioning bag. Not the simulator's friction (actuators.* below,
      # the plant's truth), which no controller reads.
      coulomb: [0.0, 0.0]             # N m per joint
      viscous: [0.0, 0.0]             # N m s/rad per joint
      velocity_scale: [0.02, 0.02]    # rad/s, w_s of the tanh; assumption: the simulator's own scale
    # The drives: Harmonic Drive FHA-C mini series (paper Sect. 6.2). Maximum torque, continuous torque
    # and rotor inertia are the arm.* keys above.
    actuators:
      models: [FHA-14C-100, FHA-11C-100]  # source: paper Sect. 6.2; assumption: the larger on joint 1
      speed_limit: [6.283, 6.283]     # rad/s, source: FHA-C mini manual, maximum rotational speed 60 r/min
                                      # (ratio 100; 58 r/min on 100/200 VAC supplies)
      speed_limit_band: [0.628, 0.628]  # rad/s, assumption: drive torque in the direction of motion falls
                                      # linearly to zero over the last 10 % below the speed limit (voltage limit)
      coulomb_friction: [1.0, 0.6]    # N m at the output, assumption (no FHA-C output friction figure is
                                      # published): harmonic-drive efficiency ~70 % at ratio 100 near rated load
                                      # (Harmonic Drive CSF/CSG engineering data, efficiency curves), i.e. 30 % of
                                      # the continuous torque 6.8 / 4.2 N m lost = 2.0 / 1.3 N m, half of it Coulomb
      viscous_friction: [0.32, 0.17]  # N m s/rad, assumption: the other half at the allowable continuous speed
                                      # 30 / 35 r/min (FHA-C mini manual) = 3.14 / 3.67 rad/s
      friction_velocity_scale: [0.02, 0.02]  # rad/s, w_s of the smooth Coulomb term Fc tanh(w / w_s); assumption:
                                      # 1.1 deg/s, stiff enough to hold against small loads, yet h Fc/w_s / M_min
                                      # = 0.5 / 0.3 at 1 kHz, inside RK4's stability (the plant checks <= 1)
      command_delay_s: 0.005          # s, source: paper Sect. 6.2, RS232 at 9600 bps, 8N1 = 10 bit/byte = 1.04 ms
                                      # per byte; assumption: a 5-byte command frame (start byte + 2 x int16
                                      # torque) = 5.2 ms, taken as 5 whole 1 ms steps; the CAN leg (~0.1 ms) neglected.
                                      # The frame rs232.py defines is 12 B (12.5 ms) and the feedback 24 B (25.0 ms):
                                      # HIL models those (driver.yaml virtual_wire_time, uwarm_virtual.link_timing)
                                      # in place of this value; the sim keeps it (its results were tuned with it)
      continuous_warn_s: 2.0          # s, assumption: log once when |torque| stays above the allowable continuous
                                      # torque this long (a warning, not a thermal model; never refused)
