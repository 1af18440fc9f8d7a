"""The live view (issue 15): live_node's tables, its place in the profiles, and the bridge judged by an
independent client, npm's Foxglove WebSocket client run by Node.js (tests/live_client), on a running sim
graph and on a replayed bag. A machine without Node.js or the client's packages fails here, saying so."""

from __future__ import annotations

import os
import shutil
import signal
import stat
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml
from live_support import client_missing, connect, free_port
from support import RT_ENV, start_module, stop
from test_hil import HIL_BAUD, set_baud
from uwarm_core.model import ArmModel, ArmParams
from uwarm_tools.bag import msgdefs, read_messages
from uwarm_tools.live_frames import GHOST, MEASURED
from uwarm_tools.profile import ProfileError, load_profile

from uwarm_core import urdf
from uwarm_tools import live

ROOT = Path(__file__).resolve().parents[1]


def _need_client() -> None:
    if why := client_missing():
        pytest.fail(why)


def _stamp_ns(msg: dict) -> int:
    return msg["header"]["stamp"]["sec"] * 1_000_000_000 + msg["header"]["stamp"]["nanosec"]


def _frames(msg: dict) -> tuple[int, list[urdf.Transform]]:
    """A decoded foxglove.FrameTransforms: its one stamp (every transform's) and its transforms."""
    stamps = {t["timestamp"]["seconds"] * 1_000_000_000 + t["timestamp"]["nanos"] for t in msg["transforms"]}
    assert len(stamps) == 1, stamps
    return stamps.pop(), [urdf.Transform(t["parent_frame_id"], t["child_frame_id"],
                                         tuple(t["translation"][k] for k in "xyz"),
                                         tuple(t["rotation"][k] for k in "xyzw")) for t in msg["transforms"]]


def _check_tips(decoded: list[dict], positions: dict[int, list[float]], prefix: str, arm: ArmParams) -> int:
    """Each decoded tree whose stamp is in ``positions``: its tip, in its base_link, is the model's forward
    kinematics of those positions (1e-9 m), and the tree hangs from the measured root. How many matched."""
    model = ArmModel(arm)
    matched = 0
    for e in decoded:
        stamp, transforms = _frames(e["msg"])
        if stamp not in positions:
            continue
        tip, _ = urdf.pose_in(transforms, prefix + urdf.TIP, prefix + urdf.BASE)
        np.testing.assert_allclose(tip, [*model.forward_kinematics(positions[stamp])[1], 0.0], rtol=0, atol=1e-9)
        urdf.pose_in(transforms, prefix + urdf.TIP, urdf.WORLD)  # raises if the tree is cut from the root
        matched += 1
    return matched


# --------------------------------------------------------------------------- the tables (no ROS)


def test_channels_carry_the_recorders_schema_text():
    spec = live.channel_spec("/adrc/state", "uwarm_msgs/AdrcState")
    assert (spec.schema_name, spec.message_encoding, spec.schema_encoding) == \
        ("uwarm_msgs/msg/AdrcState", "cdr", "ros2msg")
    assert spec.schema == msgdefs.full_text("uwarm_msgs/msg/AdrcState")
    assert "MSG: std_msgs/Header" in spec.schema and "MSG: builtin_interfaces/Time" in spec.schema


def test_relay_qos_never_acknowledges_the_loops_topics():
    reliable_latched = [(True, True)]
    data = live.relay_qos("/joint_states", reliable_latched)
    assert not data.reliable and not data.latched and data.depth == live.RELAY_DEPTH
    state = live.relay_qos("/plant/engagement", reliable_latched)
    assert state.reliable and state.latched and state.depth == 1
    # a best-effort or volatile publisher among them: no latched reader would match it
    assert not live.relay_qos("/plant/engagement", [(True, True), (False, False)]).reliable


def test_the_trees_are_robot_state_publishers_split_and_the_ghost_hangs_from_the_root():
    """A message's positions by joint name (any order); the fixed joints apart (/tf_static), the moving ones at
    the message (/tf); the ghost's frames prefixed, its root tied to the measured root; foreign joints: none."""
    from uwarm_tools import live_frames

    chain = urdf.from_xml(urdf.to_xml(urdf.describe(ArmParams(), urdf.JointLimits(effort=(28.0, 11.0)))))
    assert live_frames.positions(chain, ["joint2", "joint1"], [0.2, 0.1]) == {"joint1": 0.1, "joint2": 0.2}
    assert [(t.parent, t.child) for t in live_frames.static_frames(chain)] == \
        [(urdf.WORLD, urdf.BASE), ("link2", urdf.TIP)]
    moving = live_frames.moving_frames(chain, ["joint1", "joint2"], [0.1, 0.2])
    assert [(t.parent, t.child) for t in moving] == [(urdf.BASE, "link1"), ("link1", "link2")]
    ghost = live_frames.frames(chain, ["joint1", "joint2"], [0.1, 0.2], GHOST.prefix)
    assert (ghost[0].parent, ghost[0].child) == (urdf.WORLD, GHOST.prefix + urdf.WORLD)
    assert {t.child for t in ghost} == {GHOST.prefix + f for f in (urdf.WORLD, urdf.BASE, *urdf.LINKS, urdf.TIP)}
    for names, values in ((["joint1", "elbow"], [0.1, 0.2]), (["joint1", "joint2"], [0.1])):
        assert live_frames.frames(chain, names, values) is None
        assert live_frames.moving_frames(chain, names, values) is None


def test_parameters_are_the_loops_run_time_keys():
    params = live.loop_parameters()
    assert {"controller", "rho", "eso.b1", "pd_fl.kp", "csmc.k"} <= set(params)
    assert "loop.rate_hz" not in params and "reference_sync" not in params  # read-only
    assert live.client_name("adrc_node", "eso.b1") == "/adrc_node.eso.b1"
    assert live.split_client_name("/adrc_node.eso.b1", "adrc_node") == "eso.b1"
    assert live.split_client_name("/driver_node.rho", "adrc_node") is None
    # JSON's one number type: whole numbers become floats for a float key, the rest is the node's to judge
    assert live.ros_value(params["eso.b1"], [2000, 2100]) == [2000.0, 2100.0]
    assert isinstance(live.ros_value(params["rho"], 1), float)
    assert live.ros_value(params["rho"], "fast") == "fast"
    assert live.ros_value(params["eso.substeps"], 10) == 10


def test_service_requests_are_checked_against_their_schema():
    start = next(s for s in live.SERVICES if s.command == "start")
    arm = next(s for s in live.SERVICES if s.command == "arm")
    assert {s.command for s in live.SERVICES} == {"arm", "disarm", "hold", "start", "reset-faults"}
    assert live.parse_request(arm, b"") == {} and live.parse_request(start, b'{"source": "planned"}') == \
        {"source": "planned"}
    for service, payload, words in [(arm, b'{"source": "planned"}', "unknown field(s) ['source']"),
                                    (start, b'{"source": "fast"}', "allowed: analytic, trajectory, planned"),
                                    (arm, b"[1]", "must be a JSON object"), (arm, b"{", "not JSON")]:
        with pytest.raises(live.RequestError) as err:
            live.parse_request(service, payload)
        assert words in str(err.value)
    assert live.request_schema(start)["properties"]["source"]["enum"] == list(live.SOURCES)


# --------------------------------------------------------------------------- the profiles


def test_live_node_is_in_every_profile_behind_live():
    assert "live_node" not in [n.name for n in load_profile("sim").nodes]
    sim = {n.name: n for n in load_profile("sim", {"live": "true", "live_port": "9000"}).nodes}
    assert sim["live_node"].parameters["port"] == 9000 and not sim["live_node"].required
    for name in ("rig", "hil", "rig_composed", "hil_composed"):
        nodes = {n.name: n for n in load_profile(name).nodes}
        assert nodes["live_node"].parameters["port"] == live.DEFAULT_PORT, name
        assert nodes["live_node"].parameters.get("loop_node", "adrc_node") == \
            ("driver_node" if "composed" in name else "adrc_node")
        assert "live_node" not in [n.name for n in load_profile(name, {"live": "false"}).nodes]
    with pytest.raises(ProfileError, match=r"--arg live=maybe must be true or false"):
        load_profile("hil", {"live": "maybe"})


@pytest.mark.parametrize("name", ["sim", "hil", "hil_composed", "rig", "rig_composed"])
def test_every_profile_serves_read_only_on_this_host_unless_told(name):
    """Read-only and 127.0.0.1 by default, the rig's too (the tether's address is given, never every
    interface by default); operating, another address and TLS are launch arguments."""
    live_node = lambda args: {n.name: n for n in load_profile(name, {"live": "true", **args}).nodes}["live_node"]  # noqa: E731
    params = live_node({}).parameters
    assert params["operate"] is False and params["host"] == "127.0.0.1"
    assert "tls_cert" not in params and "tls_key" not in params  # unset: the node's default, no TLS
    given = live_node({"live_operate": "true", "live_host": "10.0.0.2", "live_tls_cert": "/c.pem",
                       "live_tls_key": "/k.pem"}).parameters
    assert (given["operate"], given["host"], given["tls_cert"], given["tls_key"]) == \
        (True, "10.0.0.2", "/c.pem", "/k.pem")
    with pytest.raises(ProfileError, match=r"--arg live_operate=maybe: .*allowed: true or false"):
        load_profile(name, {"live": "true", "live_operate": "maybe"})


# --------------------------------------------------------------------------- the bridge, an npm client


# The realtime sim (adrc_node hosts the loop), and HIL with the loop composed into driver_node over the
# virtual RS232 box (the issue's `uwarm launch hil --arg live=true`; the gains are driver_node's there).
GRAPHS = {"sim": (["--arg", "clock=realtime", "--arg", "reference_sync=latest"], "adrc_node"),
          "hil_composed": ([], "driver_node")}


def _refused_call(client, service: str, request: dict, call_id: int, words: str) -> None:
    """A call the bridge refuses (the SDK's call failure), saying ``words`` and where the token is."""
    client.send(op="call", service=service, request=request, callId=call_id)
    fail = client.wait_for(lambda: client.of("serviceCallFailure", callId=call_id), 30, f"refused {service}")[0]
    assert words in fail["message"] and "uwarm live-token" in fail["message"], fail


@pytest.mark.timeout(240)
@pytest.mark.parametrize("profile", sorted(GRAPHS))
def test_npm_client_watches_tunes_and_engages_a_graph(ros_workspace, domain, tmp_path, live_token_file, profile):
    """The issue's 'Done when': values that match the run's own bag, a gain set and an invalid one
    refused with its reason, arm and start from the client and the engagement seen. Operating on
    (issue 22 item 12): without the host's token, or with a wrong one, a command and a gain are
    refused and logged at WARN; with it they work; the token was made 0600 outside the repository."""
    _need_client()
    args, loop = GRAPHS[profile]
    root = tmp_path / "ws"
    shutil.copytree(ROOT / "config", root / "config")
    scen = yaml.safe_load((root / "config" / "scenarios" / "paper_nominal.yaml").read_text())
    scen["sim_node"]["ros__parameters"]["duration_s"] = 600.0  # the test stops the run, not the scenario
    (root / "config" / "scenarios" / "paper_nominal.yaml").write_text(yaml.safe_dump(scen))
    # The box's line as the other HIL tests have it: the paper's 9600 bps gives 38 ms from sample to torque,
    # past the 0-30 ms the default gains are designed for (its commissioned set: tests/test_hil.py).
    set_baud(root, HIL_BAUD)
    port, run_dir = free_port(), tmp_path / "run"
    env = {**os.environ, "UWARM_ROOT": str(root), **RT_ENV}
    launch = subprocess.Popen(
        [sys.executable, "-m", "uwarm_tools.cli", "launch", profile, "--arg", "live=true", "--arg", f"live_port={port}",
         "--arg", "live_operate=true", *args, "--arg", "scenario=paper_nominal", "--arg", "run=run",
         "--arg", f"run_dir={run_dir}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    client = None
    try:
        client = connect(f"ws://127.0.0.1:{port}", timeout=60)
        info = client.of("serverInfo")[0]
        assert {"parameters", "services", "time"} <= set(info["capabilities"])
        client.send(op="subscribe", topics=["/joint_states", "/joint_command", "/plant/engagement",
                                            "/robot_description", MEASURED.channel, GHOST.channel])
        client.wait_for(lambda: client.messages("/joint_states"), 60, "/joint_states message")
        channels = {c["topic"]: c for e in client.of("advertise") for c in e["channels"]}
        assert channels["/joint_states"]["schema"] == msgdefs.full_text("sensor_msgs/msg/JointState")
        assert all(c["error"] is None for c in channels.values()), channels

        # The host's token: made by the bridge at its first start, owner-only, outside the repository.
        assert stat.S_IMODE(live_token_file.stat().st_mode) == 0o600, oct(live_token_file.stat().st_mode)
        assert stat.S_IMODE(live_token_file.parent.stat().st_mode) == 0o700
        assert not live_token_file.is_relative_to(ROOT)
        token = live_token_file.read_text().strip()

        # A gain without the token, then with a wrong one: refused, the value stays.
        name, rho = f"/{loop}.eso.b1", f"/{loop}.rho"
        client.send(op="setParameters", parameters=[{"name": name, "value": [2100, 2100]}], id="untold")
        client.wait_for(lambda: client.of("parameterValues", id="untold"), 30, "refused setParameters answer")
        client.wait_for(lambda: [s for s in client.of("status") if "live_node.token" in s["message"]
                                 and "refused" in s["message"]], 10, "status: set the token first")
        client.send(op="setParameters", parameters=[{"name": "/live_node.token", "value": "guess"}], id="guess")
        client.wait_for(lambda: [s for s in client.of("status") if "wrong token" in s["message"]], 30,
                        "status: wrong token")
        _refused_call(client, "/plant/arm", {}, 10, "has no 'token'")
        _refused_call(client, "/plant/arm", {"token": "guess"}, 11, "wrong 'token'")
        client.send(op="setParameters", parameters=[{"name": "/live_node.token", "value": token}], id="token")
        client.wait_for(lambda: client.of("parameterValues", id="token"), 30, "the token's answer")

        # A gain: set, and read back as the node holds it.
        client.send(op="setParameters", parameters=[{"name": name, "value": [2100, 2100]}], id="set")
        got = client.wait_for(lambda: client.of("parameterValues", id="set"), 30, "setParameters answer")
        assert got[0]["parameters"] == [{"name": name, "type": "float64_array", "value": [2100, 2100]}]
        client.send(op="getParameters", names=[name, rho], id="get")
        got = client.wait_for(lambda: client.of("parameterValues", id="get"), 30, "getParameters answer")
        assert {p["name"]: p["value"] for p in got[0]["parameters"]} == {name: [2100, 2100], rho: 1}
        # An invalid one: the value stays, the reason is ROS's range check, as ros2 param set says it.
        client.send(op="setParameters", parameters=[{"name": rho, "value": 50.0}], id="bad")
        got = client.wait_for(lambda: client.of("parameterValues", id="bad"), 30, "refused setParameters answer")
        assert got[0]["parameters"] == [{"name": rho, "type": "float64", "value": 1}]
        status = client.wait_for(lambda: [s for s in client.of("status") if rho in s["message"]],
                                 10, "status for the refused value")
        assert "refused" in status[0]["message"] and "out of range" in status[0]["message"], status
        client.send(op="setParameters", parameters=[{"name": f"/{loop}.controller", "value": "lqr"}], id="bad2")
        client.wait_for(lambda: client.of("parameterValues", id="bad2"), 30, "refused controller answer")
        status = client.wait_for(lambda: [s for s in client.of("status") if "controller" in s["message"]],
                                 10, "status for the refused controller")
        assert "lqr" in status[0]["message"] and "adrc" in status[0]["message"], status  # the node's choices

        # Arm and start from the client; the plant's engagement follows.
        client.send(op="call", service="/plant/arm", request={"token": token}, callId=1)
        res = client.wait_for(lambda: client.of("serviceCallResponse", callId=1), 60, "arm answer")[0]
        assert res["response"]["success"] and "armed" in res["response"]["message"], res
        states = lambda: [m["msg"]["state"] for m in client.messages("/plant/engagement")]  # noqa: E731
        client.wait_for(lambda: "ARMED" in states(), 10, f"ARMED on /plant/engagement (seen: {states()})")
        client.send(op="call", service="/reference/start", request={"token": token}, callId=2)
        res = client.wait_for(lambda: client.of("serviceCallResponse", callId=2), 60, "start answer")[0]
        assert res["response"]["success"] and "started" in res["response"]["message"], res
        client.send(op="call", service="/reference/start", request={"source": "fast", "token": token}, callId=3)
        fail = client.wait_for(lambda: client.of("serviceCallFailure", callId=3), 30, "refused request")[0]
        assert "allowed: analytic, trajectory, planned" in fail["message"]
        n0 = len(client.messages("/joint_command"))
        client.wait_for(lambda: len(client.messages("/joint_command")) >= n0 + 40, 30,
                        f"40 commands after start ({n0} before)")
        for tree in (MEASURED, GHOST):
            client.wait_for(lambda t=tree: len(client.messages(t.channel)) >= 40, 10, f"40 on {tree.channel}")
    finally:
        if client is not None:
            client.close()
        launch.send_signal(signal.SIGINT)
        out = launch.communicate(timeout=60)[0]
        print(out[-8000:])  # the graph's own words, shown if the test fails
    assert launch.returncode == 0, out[-4000:]
    warned = [line for line in out.splitlines() if "[WARN]" in line and "[live_node]" in line and "refused" in line]
    assert len([w for w in warned if "/plant/arm refused" in w]) == 2, warned
    assert any("live_node.token" in w for w in warned) and any("wrong token" in w for w in warned), warned
    assert token not in out  # never logged

    # What the client decoded is what the recorder wrote, matched by header stamp.
    bag = {}
    for m in read_messages(run_dir / "run.mcap", topics=["/joint_states", "/joint_command"]):
        bag[(m.topic, m.message.header.stamp.sec * 1_000_000_000 + m.message.header.stamp.nanosec)] = m.message
    for topic, fields in (("/joint_states", ("position", "velocity", "effort")), ("/joint_command", ("effort",))):
        seen = client.messages(topic)
        matched = [(e["msg"], bag[(topic, _stamp_ns(e["msg"]))]) for e in seen if (topic, _stamp_ns(e["msg"])) in bag]
        assert len(matched) >= 0.9 * len(seen) and len(matched) >= 40, (topic, len(matched), len(seen))
        for decoded, recorded in matched:
            assert decoded["name"] == list(recorded.name)
            for f in fields:
                assert decoded[f] == list(getattr(recorded, f)), (topic, f)
    armed = [e for e in client.messages("/joint_command") if any(e["msg"]["effort"])]
    assert armed, "no non-zero command reached the client"

    # The arm in 3D: the plant's URDF recorded and served; both trees at their states' stamps, their tips the
    # model's forward kinematics of the recorded positions.
    recorded = {}
    for m in read_messages(run_dir / "run.mcap", topics=["/robot_description", "/joint_states", "/reference"]):
        recorded.setdefault(m.topic, []).append(m.message)
    [description] = recorded["/robot_description"]
    assert [e["msg"]["data"] for e in client.messages("/robot_description")] == [description.data]
    joints = {j.get("name"): j for j in ET.fromstring(description.data).findall("joint")}
    if profile == "sim":  # the sim limits no position
        assert [joints[n].get("type") for n in ("joint1", "joint2")] == ["continuous", "continuous"]
    else:  # the driver's limits, config/driver.yaml's
        driver = yaml.safe_load((root / "config" / "driver.yaml").read_text())["driver_node"]["ros__parameters"]
        lower = [float(joints[n].find("limit").get("lower")) for n in ("joint1", "joint2")]
        assert lower == driver["limits"]["position_min"], lower
    arm = ArmParams.from_file(root / "config" / "arm.yaml")
    for tree, topic in ((MEASURED, "/joint_states"), (GHOST, "/reference")):
        stamped = {m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec: list(m.position)
                   for m in recorded[topic]}
        seen = client.messages(tree.channel)
        assert all(e["error"] is None for e in seen), seen[:1]
        assert _check_tips(seen, stamped, tree.prefix, arm) >= max(40, 0.9 * len(seen)), (tree.channel, len(seen))


@pytest.mark.timeout(120)
def test_replay_shows_a_past_run_on_its_own_clock(ros_workspace, domain, tmp_path):
    """uwarm replay --clock with the bridge up: the client gets the bag's /joint_states, and the server's
    time is the bag's (a clock far from today's wall time, so following it cannot be a coincidence). The
    arm moves in 3D: the links' transforms computed from the replayed states and the bag's own
    /robot_description (an arm of other lengths than config/arm.yaml's), at the states' stamps."""
    _need_client()
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from uwarm_tools.bag import BagWriter

    t0 = 1_000_000_000_000  # 1000 s: the bag's clock (1970), not today's
    period = 50_000_000
    sent = {}
    bag_path = tmp_path / "past.mcap"
    arm = ArmParams(link_length=(0.41, 0.23))
    description = urdf.to_xml(urdf.describe(arm, urdf.JointLimits(effort=(28.0, 11.0))))
    with BagWriter(bag_path) as w:
        w.add_topic("/robot_description", "std_msgs/msg/String", {"reliability": "reliable",
                                                                  "durability": "transient_local"})
        w.write("/robot_description", serialize_message(String(data=description)), t0, t0)
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState", {"reliability": "reliable",
                                                                    "durability": "volatile"})
        for k in range(60):
            t = t0 + k * period
            msg = JointState(name=["joint1", "joint2"], position=[0.01 * k, -0.02 * k], velocity=[0.5, k * 0.1],
                             effort=[1.0 + k, 2.0])
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
            sent[t] = msg
            w.write("/joint_states", serialize_message(msg), t, t)
    port = free_port()
    bridge = start_module(domain, "uwarm_tools.live_node", "--ros-args", "-p", f"port:={port}",
                          "-p", "time_period_s:=0.05")
    client = replay = None
    try:
        client = connect(f"ws://127.0.0.1:{port}", timeout=60)
        replay = start_module(domain, "uwarm_tools.cli", "replay", str(bag_path), "--clock",
                              "--wait-for-subscribers", "30", "--no-progress")
        # the bridge subscribes once the topic exists and a client asks for it
        client.send(op="subscribe", topics=["/joint_states", "/robot_description", MEASURED.channel])
        client.wait_for(lambda: len(client.messages("/joint_states")) >= 20, 60, "20 replayed /joint_states")
        client.wait_for(lambda: len(client.messages(MEASURED.channel)) >= 20, 30, "20 replayed states' transforms")
        code, out = stop(replay, timeout=60)
        replay = None
        assert code == 0, out
    finally:
        if replay is not None:
            stop(replay)
        if client is not None:
            client.close()
        _, bridge_out = stop(bridge)
    for i, e in enumerate(client.messages("/joint_states")):
        t = _stamp_ns(e["msg"])
        assert t in sent, t
        assert e["msg"]["position"] == list(sent[t].position) and e["msg"]["effort"] == list(sent[t].effort)
        if i > 0:  # the first may come before the bridge took the first /clock
            assert t0 <= e["logTime"] <= t0 + 59 * period  # relayed at the bag's time
    in_bag = [e["timestamp"] for e in client.of("time") if t0 <= e["timestamp"] <= t0 + 59 * period]
    assert len(in_bag) >= 10, (client.of("time")[:5], bridge_out[-2000:])
    assert in_bag == sorted(in_bag)
    assert [e["msg"]["data"] for e in client.messages("/robot_description")] == [description]
    decoded = client.messages(MEASURED.channel)
    assert _check_tips(decoded, {t: list(m.position) for t, m in sent.items()}, "", arm) == len(decoded) >= 20


# --------------------------------------------------------------------------- who may operate (issue 22, item 12)


@pytest.mark.timeout(90)
def test_the_bridge_is_read_only_unless_operating(ros_workspace, domain, live_token_file):
    """By default no service is advertised and a parameter write is refused, told to the client as a
    status and logged at WARN; no token is made."""
    _need_client()
    port = free_port()
    bridge = start_module(domain, "uwarm_tools.live_node", "--ros-args", "-p", f"port:={port}",
                          "-p", "command_wait_s:=0.5")
    client = None
    try:
        client = connect(f"ws://127.0.0.1:{port}", timeout=60)
        assert "services" not in client.of("serverInfo")[0]["capabilities"]
        client.send(op="setParameters", parameters=[{"name": "/adrc_node.rho", "value": 1.1}], id="set")
        client.wait_for(lambda: client.of("parameterValues", id="set"), 30, "refused setParameters answer")
        status = client.wait_for(lambda: [s for s in client.of("status") if "read-only" in s["message"]], 10,
                                 "status: read-only")
        assert "/adrc_node.rho" in status[0]["message"] and "--arg live_operate=true" in status[0]["message"]
        assert not client.of("services")  # a server's advertisements come before its answers
    finally:
        if client is not None:
            client.close()
        _, out = stop(bridge)
    assert any("[WARN]" in line and "read-only" in line and "/adrc_node.rho" in line for line in out.splitlines()), out
    assert not live_token_file.exists()


@pytest.mark.timeout(60)
def test_an_operating_bridge_with_a_token_open_to_others_does_not_start(ros_workspace, domain, live_token_file):
    """The token file made wider than 0600 by hand: the bridge stops at start-up naming the file and the
    chmod, and serves nothing (the rest of a graph runs on: it is not a required node)."""
    from uwarm_tools.live_token import load_or_create

    load_or_create(live_token_file)
    live_token_file.chmod(0o644)
    bridge = start_module(domain, "uwarm_tools.live_node", "--ros-args", "-p", f"port:={free_port()}",
                          "-p", "operate:=true")
    out = bridge.communicate(timeout=50)[0]
    assert bridge.returncode != 0 and f"chmod 600 {live_token_file}" in out and "serving" not in out, out


def _self_signed(tmp_path: Path) -> tuple[Path, Path]:
    """A certificate for 127.0.0.1 and its PKCS#8 key (openssl), the key owner-only."""
    if shutil.which("openssl") is None:
        pytest.fail("openssl is not on PATH: the TLS test makes its certificate with it (apt-get install openssl)")
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
                    "-keyout", str(key), "-out", str(cert), "-days", "1", "-subj", "/CN=127.0.0.1",
                    "-addext", "subjectAltName=IP:127.0.0.1"], check=True, capture_output=True)
    key.chmod(0o600)
    return cert, key


@pytest.mark.timeout(90)
def test_operating_over_tls_the_token_reaches_the_command(ros_workspace, domain, tmp_path, live_token_file):
    """Operating with a certificate: wss:// only (a plain ws:// client gets no server), the operator's
    services advertised; a command with the token reaches the graph's service (none on this domain),
    disarm (a stop) goes through without one."""
    _need_client()
    from live_support import LiveClient

    cert, key = _self_signed(tmp_path)
    port = free_port()
    bridge = start_module(domain, "uwarm_tools.live_node", "--ros-args", "-p", f"port:={port}", "-p", "operate:=true",
                          "-p", f"tls_cert:={cert}", "-p", f"tls_key:={key}", "-p", "command_wait_s:=0.5")
    client = plain = None
    try:
        client = connect(f"wss://127.0.0.1:{port}", timeout=60, ca=cert)
        assert "services" in client.of("serverInfo")[0]["capabilities"]
        ads = client.wait_for(lambda: client.of("services"), 10, "advertised services")
        assert {s["name"] for e in ads for s in e["services"]} == {s.name for s in live.SERVICES}
        token = live_token_file.read_text().strip()
        client.send(op="call", service="/reference/hold", request={"token": token}, callId=1)
        res = client.wait_for(lambda: client.of("serviceCallResponse", callId=1), 30, "hold answer")[0]["response"]
        assert not res["success"] and "/reference/hold: no such service" in res["message"], res
        client.send(op="call", service="/plant/disarm", request={}, callId=2)
        res = client.wait_for(lambda: client.of("serviceCallResponse", callId=2), 30, "disarm answer")[0]["response"]
        assert "/plant/disarm: no such service" in res["message"], res
        plain = LiveClient(f"ws://127.0.0.1:{port}")
        plain.proc.wait(timeout=30)  # the TLS server drops a plain handshake: the client closes
    finally:
        for c in (client, plain):
            if c is not None:
                c.close()
        _, out = stop(bridge)
    assert plain.of("close") and not plain.of("serverInfo"), plain.tail()
    assert f"serving wss://127.0.0.1:{port}" in out, out
    assert token not in out


# --------------------------------------------------------------------------- the pool layout


def _msg_fields(type_name: str) -> dict[str, str]:
    """A .msg's fields, name -> type (constants left out), from the definition ROS installs."""
    fields = {}
    for raw in msgdefs.find_msg_file(type_name).read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if line and "=" not in line:
            ftype, name = line.split()[:2]
            fields[name] = ftype
    return fields


def _resolve(type_name: str, path: list[str], where: str) -> None:
    """Every step of a message path (``position[0]``, ``header.stamp``) is a field of its message."""
    pkg = msgdefs.split_type_name(type_name)[0]
    for i, step in enumerate(path):
        name, _, index = step.partition("[")
        fields = _msg_fields(type_name)
        assert name in fields, f"{where}: {type_name} has no field {name!r} (fields: {sorted(fields)})"
        ftype = fields[name]
        assert bool(index) == ftype.endswith("]"), f"{where}: {name} is {ftype}: index it if and only if an array"
        base = ftype.split("[")[0]
        if i + 1 < len(path):
            type_name = base if "/" in base else ("std_msgs/Header" if base == "Header" else f"{pkg}/{base}")
            pkg = msgdefs.split_type_name(type_name)[0]


def test_pool_layout_paths_are_real_topics_and_fields():
    from uwarm_core import engagement, names
    from uwarm_tools import live_layout

    path = ROOT / "config" / live_layout.LAYOUT
    assert path.read_text() == live_layout.render(ROOT / "config"), "python -m uwarm_tools.live_layout"
    layout = yaml.safe_load(path.read_text())
    types = {names.JOINT_STATES: "sensor_msgs/msg/JointState", names.JOINT_COMMAND: "uwarm_msgs/msg/JointTorqueCommand",
             names.REFERENCE: "uwarm_msgs/msg/JointReference", names.ADRC_STATE: "uwarm_msgs/msg/AdrcState",
             names.GROUND_TRUTH: "uwarm_msgs/msg/SimGroundTruth", names.DRIVER_STATUS: "uwarm_msgs/msg/ActuatorStatus",
             names.DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
             engagement.ENGAGEMENT_TOPIC: "uwarm_msgs/msg/Engagement", names.ROBOT_DESCRIPTION: "std_msgs/msg/String"}
    lines: dict[str, list[float]] = {}  # panel -> its reference lines (a series whose path is a number)
    kinds: dict[str, int] = {}
    topics_shown = set()
    for pid, cfg in layout["configById"].items():
        kind = pid.split("!")[0]
        kinds[kind] = kinds.get(kind, 0) + 1
        paths = [s["value"] for s in cfg.get("paths", [])]
        paths += [cfg[k] for k in ("topicPath", "topicToRender") if k in cfg]
        paths += [layer["topic"] for layer in cfg.get("layers", {}).values() if "topic" in layer]
        for p in paths:
            try:
                value = float(p)
            except ValueError:
                value = None
            if value is not None:
                lines.setdefault(pid, []).append(value)
                continue
            topic, *steps = p.split(".")
            topics_shown.add(topic)
            assert topic in types, f"{pid}: {topic} is not a topic of the graph"
            _resolve(types[topic], steps, f"{pid} {p}")
        if kind == "CallService":
            assert cfg["serviceName"] in {s.name for s in live.SERVICES}, pid
    assert kinds["Plot"] == 6 and kinds["CallService"] == 4 and kinds["DiagnosticSummary"] == 1, kinds
    # The 3D panel: the plant's URDF twice, at the measured frames and at the ghost's (live_node's trees).
    [arm] = [cfg for pid, cfg in layout["configById"].items() if pid.startswith("3D!")]
    robots = {layer["framePrefix"]: layer for layer in arm["layers"].values() if layer["layerId"] == "foxglove.Urdf"}
    assert set(robots) == {MEASURED.prefix, GHOST.prefix} and robots[GHOST.prefix]["opacity"] < 1
    assert all(r["sourceType"] == "topic" and r["controlMode"] == "transforms" for r in robots.values())
    assert arm["followTf"] == urdf.WORLD
    assert set(types) <= topics_shown
    # the constants the plots draw are the report's band and the arm's limits
    from uwarm_core.model import ArmParams
    from uwarm_tools.report.metrics import SETTLE_BAND_RAD

    limit = ArmParams.from_file(ROOT / "config" / "arm.yaml").torque_limit
    assert lines == {"Plot!error": [SETTLE_BAND_RAD, -SETTLE_BAND_RAD],
                     "Plot!torque1": [limit[0], -limit[0]], "Plot!torque2": [limit[1], -limit[1]]}
    # every panel is placed in the mosaic exactly once
    placed: list[str] = []

    def walk(node):
        if isinstance(node, str):
            placed.append(node)
        else:
            walk(node["first"])
            walk(node["second"])
    walk(layout["layout"])
    assert sorted(placed) == sorted(layout["configById"])


def test_the_engagement_does_not_wait_for_the_bridge():
    """The bridge is optional: an engagement (launch --engage) waits for the required nodes only."""
    prof = load_profile("hil")
    assert "live_node" in [n.name for n in prof.nodes] and "live_node" not in prof.engage_nodes
    assert {"driver_node", "adrc_node", "reference_node", "recorder_node"} <= set(prof.engage_nodes)


def test_the_tables_load_neither_ros_nor_the_sdk():
    """The pure parts of the bridge, in a fresh interpreter: no rclpy, no Foxglove SDK, no messages."""
    code = ("import sys, uwarm_tools.live, uwarm_tools.live_frames, uwarm_tools.live_layout; "
            "print(sorted(m for m in ('rclpy', 'foxglove', 'uwarm_msgs', 'sensor_msgs') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


def test_a_machine_without_node_is_told_what_is_missing(monkeypatch, tmp_path):
    """No Node.js on PATH: the live tests fail with what to install, they do not skip."""
    import live_support

    monkeypatch.setenv("PATH", str(tmp_path))
    why = live_support.client_missing()
    assert why is not None and "Node.js (node) is not on PATH" in why and "scripts/setup.sh" in why
    with pytest.raises(pytest.fail.Exception, match=r"Node\.js \(node\) is not on PATH"):
        _need_client()
