# Profile `hil_composed`: `hil` with the control loop inside driver_node (composed: read, update,
# write on the driver's control thread, as ros2_control's controller manager runs them).
# No adrc_node: the driver hosts its loop (uwarm_control.loop_runner) and takes adrc_node's sections
# of the controllers' files as its own parameters (`sections`), so `ros2 param set /driver_node ...`
# tunes it. The same topics for the recorder and the live tools, the same services for a person.
# uwarm launch hil_composed [--arg transport=rs232|canopen] [--arg run=NAME] --duration 25
# The live view (docs/live.md) serves ws://127.0.0.1:8765 (--arg live=false: without it).
# Real-time (wall) clock: no lockstep, no /clock. The driver starts disarmed: `uwarm arm` then
# `uwarm start` (or --engage: the launcher does both once the graph is ready, through the same services).
description: hil with the controller composed into driver_node (no adrc_node), wall clock, 20 Hz
args:
  scenario: paper_nominal
  transport: rs232                 # rs232: the virtual box on a pty; canopen: virtual CiA 402 drives; both in virtual_hw_node
  run: hil-composed-run
  run_dir: bags/${run}
  model: config/arm.yaml             # the controllers' nominal model: an overlay written by `uwarm identify --out`,
                                     # loaded after the controllers' files (docs/commissioning.md); default: the arm
  engage: false                    # true (or uwarm launch --engage): arm and start once the graph is ready
  live: true                         # the live bridge (live_node, docs/live.md): a Foxglove client at ws://<host>:<live_port>
  live_port: 8765                    # Foxglove's default port
  live_host: 127.0.0.1               # this host only; another machine: an address of this host on its network (docs/live.md)
  live_operate: false                # read-only (no services, no parameter writes); true: operate with the token (docs/live.md)
  live_tls_cert: null                # a PEM certificate file: wss:// only (with live_tls_key); null: ws://
  live_tls_key: null                 # its PEM PKCS#8 private key (owner-only file)
  # The virtual hardware's endpoints are this graph's own, from its ROS domain (uwarm_tools.profile
  # graph_names): any number of HIL graphs run side by side on one host, each on a domain of its own.
  rs232_port: ${graph_dir}/ttyRIG    # the virtual box's pty link, which the driver opens (exclusively)
  can_channel: uwarm-hil:${graph}    # the key naming this graph's private CAN bus (uwarm_driver.canbus)
  node_ids: "[1, 2]"                 # the drives' node ids, joint 1 then joint 2 (driver.yaml canopen.node_ids)
  hold_timeout_s: null               # a stop holds the arm this long, then torque off; null: config/arm.yaml's
                                     # plant.hold_timeout_s (30 s); 0: torque off at every stop (docs/pool.md)
nodes:
  - name: recorder_node
    package: uwarm_tools
    executable: recorder_node
    params: [config/recorder.yaml]
    parameters: {output_dir: "${run_dir}", run_name: "${run}"}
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
  - name: virtual_hw_node
    package: uwarm_virtual
    executable: virtual_hw_node
    params: [config/arm.yaml, config/driver.yaml, "config/scenarios/${scenario}.yaml"]
    # rs232: the box on the pty; canopen: the CiA 402 drives, on a CAN bus between this process and
    # driver_node's (python-can udp_multicast, on this host only; the channel, the same in driver_node's
    # entry, is a key naming this graph's private bus: uwarm_driver.canbus), so the driver can die alone.
    # Both keep their own time and watchdogs (driver.yaml). Hold: the arm waits at the start pose for the
    # controller's first torque, however long DDS discovery takes (driver.yaml). The plant: the
    # scenario's, as sim_node builds it (uwarm_virtual.plant_clock), start pose included.
    parameters: {plant.hold_timeout_s: "${hold_timeout_s}", transport: "${transport}", virtual_hold_until_torque: true,
                 canopen.interface: udp_multicast, canopen.channel: "${can_channel}",
                 rs232.port: "${rs232_port}", canopen.node_ids: "${node_ids}",
                 virtual_plant_files: ["${config}/sim.yaml", "${config}/scenarios/${scenario}.yaml"]}
  - name: reference_node
    package: uwarm_control
    executable: reference_node
    params: [config/arm.yaml, config/reference.yaml, "config/scenarios/${scenario}.yaml"]
    # The run is the scenario's: it ends the scenario's duration_s after the trajectory's own t = 0
    # (uwarm start, then the approach), as a sim run ends at the scenario's end; --duration cuts it short.
    parameters: {end_after_s: "${scenario_duration_s}"}
    exit_ends_graph: true
  - name: driver_node
    package: uwarm_host
    executable: driver_node
    # The plant: disarmed through /plant/disarm before any node stops (it holds), then stopped after
    # the nodes that command it.
    plant: true
    stop_after: [reference_node]
    params: [config/arm.yaml, config/driver.yaml, "${controller_files}", "${model}",
             "config/scenarios/${scenario}.yaml"]
    sections: [adrc_node]
    parameters: {plant.hold_timeout_s: "${hold_timeout_s}", transport: "${transport}", canopen.interface: udp_multicast,
                 canopen.channel: "${can_channel}", rs232.port: "${rs232_port}", canopen.node_ids: "${node_ids}", composed: true, reference_sync: latest}
