"""live_node's parameters, declared once (uwarm_core.params), without ROS (the profiles' live_* arguments)."""

from __future__ import annotations

from uwarm_core.params import NodeParams, Param, ParamGroup

from .live import DEFAULT_PORT

LIVE = ParamGroup("the live bridge (uwarm_tools.live_node)", (
    Param("port", "int", DEFAULT_PORT, "the Foxglove WebSocket server's TCP port (Foxglove's default: 8765)",
          lo=1, hi=65535),
    Param("host", "str", "127.0.0.1", "the address to serve on: 127.0.0.1 this host only; on a rig computer the "
          "tether's own address (docs/live.md); 0.0.0.0 every interface (warned when operating)"),
    Param("operate", "bool", False, "offer the operator's commands (services) and parameter writes, each with the "
          "host's token; false: read-only, no services, parameter writes refused (docs/live.md)"),
    Param("token_file", "str", "", "the operator token's file; empty: $UWARM_LIVE_TOKEN_FILE, else "
          "$XDG_CONFIG_HOME/uwarm/live_token, else ~/.config/uwarm/live_token (made 0600 on first use)"),
    Param("tls_cert", "str", "", "a PEM certificate file: serve wss:// (TLS) only; empty: ws://, no TLS. "
          "Give tls_key with it"),
    Param("tls_key", "str", "", "the PEM PKCS#8 private key of tls_cert (an owner-only file)"),
    Param("loop_node", "str", "adrc_node", "the node hosting the control loop, whose gains and controller the "
          "client reads and sets (a composed graph: driver_node)"),
    Param("exclude", "strs", (), "topics never offered to a client"),
    Param("discovery_period_s", "float", 0.5, "how often new topics and a /clock publisher are looked for [s]",
          lo=0.01, hi=60.0),
    Param("client_queue", "int", 256, "messages buffered per client (the SDK's message_backlog_size); a slow "
          "client loses the oldest, the graph never waits", lo=1, hi=1_000_000),
    Param("command_wait_s", "float", 10.0, "how long an operator command from the client waits for the graph, "
          "as uwarm arm --wait [s]", lo=0.1, hi=600.0),
    Param("time_period_s", "float", 0.1, "how often the server's time is broadcast: sim time while /clock has a "
          "publisher, else wall time [s]", lo=0.01, hi=10.0),
))

LIVE_NODE = NodeParams("live_node", "the live view: every topic, the loop's gains and the operator's commands "
                       "for a Foxglove client (docs/live.md)", (LIVE,))
