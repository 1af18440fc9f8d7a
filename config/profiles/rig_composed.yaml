# Profile `rig_composed`: `rig` with the control loop inside driver_node (composed: read, update,
# write on the driver's control thread, no DDS hop between a state and its command). The
# driver takes adrc_node's sections of the controllers' files as its own parameters (`sections`):
# tune with `ros2 param set /driver_node ...`. Otherwise as `rig`:
# the pool rig. driver_node on the real FHA-C drives (no virtual hardware), ADRC,
# the reference and the recorder, wall clock, 20 Hz. The driver starts DISARMED and stays so
# until someone calls /plant/arm (uwarm arm) after the checks of docs/pool.md; it has no `engage`
# argument, so no launch can arm it by itself. The live view (live_node, ws://127.0.0.1:8765 unless
# --arg live_host=<the tether's address>, docs/live.md) is read-only unless --arg live_operate=true,
# and then arms it only when a person presses its arm button with the host's token (uwarm live-token).
# uwarm launch rig_composed [--arg transport=canopen|rs232] [--arg controller=adrc] [--arg run=NAME]
# The arm's limits, model and mounting come from config/arm.yaml (commission them per rig);
# the drive side (CAN interface and channel, node ids, serial port) from config/driver.yaml, unless
# given at launch: --arg rs232_port=/dev/... --arg can_interface=... --arg can_channel=can1 --arg node_ids=[3,4].
description: the pool rig with the controller composed into driver_node - real drives + reference + recorder, wall clock, 20 Hz; starts disarmed
args:
  transport: canopen                 # canopen: SocketCAN (driver.yaml canopen.*); rs232: the 9600 bps box (rs232.*)
  controller: adrc                   # any registered controller: uwarm controllers
  run: pool-composed-run
  run_dir: bags/${run}
  model: config/arm.yaml             # the controllers' nominal model: an overlay written by `uwarm identify --out`,
                                     # loaded after the controllers' files (docs/commissioning.md); default: the arm
  reference: config/reference.yaml   # reference_node's file after config/reference.yaml: e.g.
                                     # config/scenarios/commissioning.yaml (the excitation, docs/commissioning.md)
  live: true                         # the live bridge (live_node, docs/live.md): a Foxglove client at ws://<host>:<live_port>
  live_port: 8765                    # Foxglove's default port
  live_host: 127.0.0.1               # this host only (the topside laptop's own live view); a rig computer's bridge
                                     # for the laptop: the tether's address, e.g. 10.0.0.2 (docs/live.md), not 0.0.0.0
  live_operate: false                # read-only (no services, no parameter writes); true: operate with the token (docs/live.md)
  live_tls_cert: null                # a PEM certificate file: wss:// only (with live_tls_key); null: ws://
  live_tls_key: null                 # its PEM PKCS#8 private key (owner-only file)
  # The drive side; null: config/driver.yaml's (rs232.port, canopen.interface, canopen.channel, canopen.node_ids)
  rs232_port: null                   # the box's serial port (a udev symlink)
  can_interface: null                # python-can interface: socketcan, pcan, ...
  can_channel: null                  # its channel: can0, ...
  node_ids: null                     # the drives' node ids, joint 1 then joint 2: [1, 2]
  hold_timeout_s: null               # a stop holds the arm this long, then torque off; null: config/arm.yaml's
                                     # plant.hold_timeout_s (30 s); 0: torque off at every stop (docs/pool.md)
nodes:
  - name: recorder_node
    package: uwarm_tools
    executable: recorder_node
    params: [config/recorder.yaml]
    # A pool session runs for hours: one file per 15 min keeps the recorder's memory flat
    # (config/recorder.yaml, split_duration_s) and a crash costs one file's index, not the day's.
    parameters: {output_dir: "${run_dir}", run_name: "${run}", split_duration_s: 900.0}
    stop_timeout_s: 10.0
    # Not required: its death does not stop the arm. The launcher starts it again into the same run
    # (the next file, <run>_<i>.mcap, its metadata stating the gap); after 3 restarts it stays down,
    # the loop goes on unrecorded and the launch exits 1 (docs/pool.md, "Stopping and restarts").
    required: false
    restart: {max: 3, backoff_s: 1.0}
  # The live view (docs/live.md): every topic, the loop's gains and the operator's commands for a
  # Foxglove client. Not required: a bridge that dies (its port taken) leaves the run alone.
  - name: live_node
    package: uwarm_tools
    executable: live_node
    when: "${live}"
    required: false
    nice: 10                       # an observer: it yields the CPU to the loop's nodes (start-up included)
    parameters: {port: "${live_port}", host: "${live_host}", operate: "${live_operate}",
                 tls_cert: "${live_tls_cert}", tls_key: "${live_tls_key}", loop_node: driver_node}
  - name: reference_node
    package: uwarm_control
    executable: reference_node
    params: [config/arm.yaml, config/reference.yaml, "${reference}"]
  # The loop's real-time options (bench/results/loop_timing.md), as adrc_node's in `rig`.
  - name: driver_node
    package: uwarm_host
    executable: driver_node
    # The plant: disarmed through /plant/disarm before any node stops (it holds), then stopped after
    # the nodes that command it.
    plant: true
    stop_after: [reference_node]
    params: [config/arm.yaml, config/driver.yaml, "${controller_files}", "${model}"]
    sections: [adrc_node]
    parameters: {plant.hold_timeout_s: "${hold_timeout_s}", transport: "${transport}", composed: true, reference_sync: latest, controller: "${controller}",
                 realtime.gc: idle, realtime.fifo_priority: 50, rs232.port: "${rs232_port}",
                 canopen.interface: "${can_interface}", canopen.channel: "${can_channel}", canopen.node_ids: "${node_ids}"}
