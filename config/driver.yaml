# driver_node (and uwarm_virtual's virtual_hw_node): the pool rig. Every value with its source or assumption.
# The arm's joint names come from config/arm.yaml (arm.joint_names), loaded with this file.
/**:
  ros__parameters:
    rated_torque: [6.8, 4.2]       # N m, CiA 402 0x6076 (per-mille base): allowable continuous torque,
                                   # FHA-C mini catalog (FHA-14C-100 joint 1, FHA-11C-100 joint 2); assumption:
                                   # drives commissioned in output-side units (docs/pool.md)
    initial_position: [1.240759, 0.270240]  # rad, virtual hardware only, when no scenario is given (the hil
                                            # profile gives one: virtual_plant_files); paper_nominal's start
    virtual_hold_until_torque: false  # virtual hardware only (the hil profile sets true): the arm rests at
                                      # initial_position (on its stand) until the drives first apply torque, so a
                                      # controller that comes up after the driver starts from the scenario's
                                      # pose, as in the lockstep sim
    virtual_wire_time: true           # virtual hardware only: it models its link's delay (uwarm_virtual.link_timing),
                                      # so HIL shows the rig's: RS232, each frame's wire time at rs232.baudrate (at
                                      # 9600 bps a 12 B command 12.5 ms, a 24 B feedback 25.0 ms: the torque acts
                                      # 38 ms of plant time after the state it answers); CANopen, canopen.
                                      # virtual_latency_s each way. It replaces the plant's actuators.command_delay_s
                                      # (config/arm.yaml's estimate of the same link). false: that delay alone, the sim's
    rs232:
      baudrate: 9600               # bit/s, paper Sect. 6.2 (8N1: rs232.py); the driver opens the port at it and the
                                   # virtual box times its wire with it (one value for both nodes)
      watchdog_s: 0.35             # s, the box's own watchdog: no valid command frame for this long and it zeroes
                                   # the torque by itself, flags it in its feedback and needs enable low, then a
                                   # fresh enable. Assumption (the paper gives no box firmware; the frame format is
                                   # ours, rs232.py): the CAN drives' consumer time (canopen.heartbeat_timeout_s),
                                   # 7 missed frames at 20 Hz, above the host's worst stall measured (110 ms,
                                   # bench/results/soak_1h.md). virtual_hw_node's box keeps it; the driver says it.
    canopen:
      node_ids: [1, 2]             # assumption: joint 1 node 1, joint 2 node 2 (commissioning sets them); the
                                   # virtual drives (virtual_hw_node) take the same
      virtual_latency_s: 0.001     # s, virtual drives only, each way (virtual_wire_time): at 1 Mbit/s a PDO of 8 data
                                   # bytes is at most 135 bit times with worst-case stuffing (ISO 11898-1), so the two
                                   # drives' TPDOs take <= 0.54 ms of bus and the SYNC + RPDOs less; assumption: the
                                   # FHA-C's own sampling and RPDO handling <= 0.5 ms (no figure in its manual we
                                   # have). One physics step (1 ms) each way: 2 ms from sample to torque
driver_node:
  ros__parameters:
    transport: canopen             # canopen | rs232 (paper: host -> RS232 9600 bps -> box -> CAN) | virtual_canopen
                                   # (tests: virtual drives in this process, from package uwarm_virtual)
    startup_grace_s: 10.0          # s: transport faults this soon after start are logged at WARN (a port or drive
                                   # still coming up, the HIL box's pty a moment after the driver); still faults
                                   # (arming refused), and an ERROR if any remains after it. Assumption.
    # Arming is always a call of /plant/arm (uwarm arm, or uwarm launch --engage for demos and tests);
    # the command deadline is plant.deadline_periods (config/arm.yaml), the same rule as the sim's.
    limits:
      # torque / torque_rate: default to arm.torque_limit / arm.torque_rate_limit (config/arm.yaml),
      # which every controller also respects. Set them here only to be stricter while commissioning
      # (the driver warns: the controllers' observers then see torque they did not get).
      position_min: [-0.6, -2.4]   # rad, assumption: pool mounting; Eq. 17 needs q1 in [0, pi/2], q2 in
      position_max: [2.2, 2.4]     # [-pi/6, pi/6]; margins leave the transient room. Commission per rig.
      # The stop before a limit (docs/pool.md, "Stopping before a position limit"): the driver stops the
      # plant (the drives hold) when a joint moving out could no longer stop inside its limits.
      predictive_stop: true
      stop_deceleration: [25.0, 40.0]  # rad/s^2, assumption: 0.65x the least full-torque acceleration of the
                                   # simulated arm over its poses (39 / 59 rad/s^2): room for a payload. Commission.
      # stop_lag_s: computed, 2 periods + the line's wire time (0.1 s over CAN, 0.146 s at 9600 bps)
    canopen:
      interface: socketcan         # python-can interface: socketcan | virtual | udp_multicast | pcan | slcan | ...
      channel: can0                # socketcan device (docs/pool.md bring-up); udp_multicast (hil): a key naming a
                                   # private bus on this host (uwarm_driver.canbus)
      bitrate: 1000000             # bit/s, assumption: the FHA-C's 1 Mbit/s default (set on the drive)
      mode: cst                    # cst (cyclic synchronous torque, 10) | tq (profile torque, 4)
      heartbeat_ms: 100            # drive heartbeat producer time written to 0x1017
      heartbeat_timeout_s: 1.0     # both ways: a drive's heartbeat older than this is a fault here, and each drive's
                                   # consumer time for ours (0x1016 sub 1, in ms: 1000). 10 heartbeats: at 0.35 s the
                                   # drives quick-stopped at HIL start-up in 2 of 20 rounds with the other core loaded
                                   # (bench/results/hil_repeat.md), when our cycle stalled as the graph's nodes came up
      master_node_id: 127          # our heartbeat's node id (COB 0x77F), assumption: free on the rig's bus
      master_heartbeat_ms: 100     # our heartbeat producer time, sent from the control cycle: it stops when the
                                   # driver dies, hangs or loses the cable (2 periods; < heartbeat_timeout_s)
      bus_check_s: 0.25            # s: start-up listens this long for another master (a SYNC each 50 ms at 20 Hz, its
                                   # heartbeat each 100 ms) and refuses a bus in use. Assumption: the other master is
                                   # one of ours or cycles at least as fast
      abort_connection_option: 3   # written to each drive's 0x6007: what it does on its own when our heartbeat is
                                   # lost (CiA 402: 1 fault, 2 disable voltage, 3 quick stop; 0 no action refused)
      quick_stop_option: 6         # written to each drive's 0x605A and read back: a quick stop (every stop of an armed
                                   # arm, and the heartbeat loss above) stops on the quick stop ramp and stays in QUICK
                                   # STOP ACTIVE, the drive holding the arm (CiA 402; 1-4 would drop it: refused)
      fault_reaction_option: 2     # written to each drive's 0x605E and read back: a fault stops on the quick stop ramp,
                                   # then FAULT (torque off). Assumption: a decelerated fall beats a free one
      virtual_fault_code: 0x2310   # transport virtual_canopen only: EMCY code /virtual_hw/inject_fault makes the last virtual drive send
                                   # (CiA 301: 0x2310 continuous over-current)
    rs232:
      port: /dev/uwarm-box         # the rig's box: assumption, the udev symlink of docs/pool.md's rule for its USB-serial
                                   # adapter (--arg rs232_port=... at launch). Opened exclusively: one driver per port.
                                   # Not virtual_hw_node's: the hil profiles give both nodes a pty link of the graph's own
      backoff_min_s: 0.1           # reconnect backoff, doubling up to
      backoff_max_s: 2.0
