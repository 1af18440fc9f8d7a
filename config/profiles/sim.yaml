# Profile `sim`: the simulated arm tracking the reference under ADRC, every topic recorded.
# uwarm launch sim [--arg scenario=NAME] [--arg clock=lockstep|realtime] [--arg run=NAME]
# ros2 launch uwarm_tools uwarm.launch.py profile:=sim   (reads this same file)
description: simulated arm under ADRC at 20 Hz, recorded to MCAP
args:
  scenario: paper_disturbance        # config/scenarios/<scenario>.yaml
  clock: lockstep                    # lockstep: sim publishes /clock, one period per command; realtime: wall-paced
  run: sim-run                       # run name: the bag is <run_dir>/<run>.mcap
  controller: adrc                   # any registered controller: uwarm controllers (adrc_node hosts them all)
  reference_sync: exact              # exact: the reference of the state's instant (deterministic lockstep);
                                     # latest: newest reference, extrapolated (the rig's; for realtime timing)
  run_dir: bags/${run}
  model: config/arm.yaml             # the controllers' nominal model: an overlay written by `uwarm identify --out`,
                                     # loaded after the controllers' files (docs/commissioning.md); default: the arm
  engage: false                      # true (or uwarm launch --engage): once the graph is ready, arm the plant and
                                     # start the reference through their services, as `uwarm arm; uwarm start`
  split_s: 0.0                       # recorder split_duration_s: 0 = one <run>.mcap; long sessions: 900
                                     # (an unsplit file's MCAP index grows ~6.8 MB/h: config/recorder.yaml)
  live: false                        # the live bridge (live_node, docs/live.md): a Foxglove client at ws://<host>:<live_port>
  live_port: 8765                    # Foxglove's default port
  live_host: 127.0.0.1               # this host only; another machine: an address of this host on its network (docs/live.md)
  live_operate: false                # read-only (no services, no parameter writes); true: operate with the token (docs/live.md)
  live_tls_cert: null                # a PEM certificate file: wss:// only (with live_tls_key); null: ws://
  live_tls_key: null                 # its PEM PKCS#8 private key (owner-only file)
nodes:
  # Started first, stopped last: the recorder sees the whole run.
  - name: recorder_node
    package: uwarm_tools
    executable: recorder_node
    params: [config/recorder.yaml]
    parameters: {output_dir: "${run_dir}", run_name: "${run}", use_sim_time: true, split_duration_s: "${split_s}"}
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
                 tls_cert: "${live_tls_cert}", tls_key: "${live_tls_key}"}
  - name: reference_node
    package: uwarm_control
    executable: reference_node
    params: [config/arm.yaml, config/reference.yaml, "config/scenarios/${scenario}.yaml"]
    # lockstep: the source runs from sim time 0 (the sim holds time until armed); realtime: it holds
    # the arm's pose until armed and started, then approaches the first point, and, as in hil, ends
    # the run the scenario's duration_s after the trajectory's own t = 0 (lockstep: the sim ends it).
    parameters: {use_sim_time: true, clock_mode: "${clock}", end_after_s: "${scenario_duration_s}"}
    exit_ends_graph: true
  - name: adrc_node
    package: uwarm_control
    executable: adrc_node
    params: [config/arm.yaml, "${controller_files}", "${model}", "config/scenarios/${scenario}.yaml"]
    parameters: {use_sim_time: true, reference_sync: "${reference_sync}", controller: "${controller}"}
  # Last: the sim owns /clock in both modes (as Gazebo does), so every other node runs on sim
  # time. It starts disarmed (/plant/arm). In lockstep it waits until every peer listens and it is
  # armed, then runs the scenario and exits 0; in realtime the arm rests at its start pose until armed,
  # and the disturbance runs on the reference's clock (from the trajectory's t = 0).
  - name: sim_node
    package: uwarm_sim
    executable: sim_node
    # The plant: disarmed through /plant/disarm before any node stops (it holds), then stopped after
    # the nodes that command it.
    plant: true
    stop_after: [reference_node, adrc_node]
    params: [config/arm.yaml, config/sim.yaml, "config/scenarios/${scenario}.yaml"]
    parameters: {clock_mode: "${clock}"}
    exit_ends_graph: true
