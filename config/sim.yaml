# sim_node: how the simulator runs (the arm itself is config/arm.yaml, the run config/scenarios/).
sim_node:
  ros__parameters:
    physics_dt: 0.001            # RK4 step, s: at least 1 kHz, whole steps in a period (docs/decisions.md, "Physics step")
    clock_mode: lockstep         # lockstep | realtime (the profile overrides)
    seed: 0                      # one integer seeds every random stream of the plant (disturbance noise,
                                 # sensor noise): the same seed gives the same run; scenarios may override
    # What /joint_states reports (uwarm_sim.sensors); the true state is on /sim/ground_truth.
    sensors:
      enabled: false             # false: the true state exactly (the paper's simulations); pool_waves turns it on
      quantize: true
      counts_per_rev: 16384      # source: FHA-C mini with integrated drive, 14-bit (16384 cpr) output-side
                                 # absolute encoder (Harmonic Drive product page)
      position_noise_std: 0.0    # rad, Gaussian, added before quantization
      velocity_noise_std: 0.0    # rad/s, Gaussian, added to the backward-difference velocity
    lockstep:
      # Start only once these topics have at least this many subscribers (topic:count), so no
      # node and not the recorder misses t = 0. The sim profile's graph: controller + recorder.
      wait_for_subscribers: ["/joint_states:2", "/joint_command:2", "/reference:2", "/adrc/state:1",
                             "/sim/ground_truth:1"]
      wait_timeout_s: 30.0       # give up (exit 1) if the graph is not there by then
      resend_s: 0.5              # re-publish the current state if no command came within this wall time
      command_timeout_s: 10.0    # exit 1 if no command for the current step within this wall time
