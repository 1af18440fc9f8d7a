"""``uwarm status``: one screen of a running graph's health, from /diagnostics.

    uwarm status [--wait S] [--json]

Listens to /diagnostics for ``--wait`` seconds (default 2.5: every node reports at 1 Hz), keeps
each node's newest status and prints node, level, rate, deadline misses, latency and last error.
The first line is the plant's engagement (``/plant/engagement``, latched): state, epoch, reason
(of the plant the controller follows); then, if more than one plant is heard on the domain, each
of them and what the controller refused of the others (uwarm_core.plant_source); then its writer
(the one publisher whose commands drive the arm, uwarm_core.writer) and any other publisher whose
commands it refused; then the control loop's guard (``guard.*`` on the loop's
/diagnostics: adrc_node, or driver_node composed): watching or the reaction in force, and why.
Exit 0 if any node was heard, 2 if none (nothing running on this ROS_DOMAIN_ID).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from uwarm_core.loop_stats import LEVEL_NAMES


def collect(wait_s: float, engagement: dict[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    """Newest status per node name heard within ``wait_s``: level, message, hardware_id, values.

    ``engagement``, if given, receives the plant's latest engagement state (state, epoch, reason, ...)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
    from uwarm_core.engagement import ENGAGEMENT_TOPIC
    from uwarm_core.names import DIAGNOSTICS
    from uwarm_ros.engagement_ros import ENGAGEMENT_QOS
    from uwarm_ros.rosutil import init_rclpy

    from uwarm_msgs.msg import Engagement

    seen: dict[str, dict[str, Any]] = {}

    def on_engagement(msg: Engagement) -> None:
        if engagement is None:
            return
        word = dict(state=msg.state, epoch=int(msg.epoch), reason=msg.reason, plant=msg.plant,
                    instance=msg.instance, faults=list(msg.active_faults), deadline_trips=int(msg.deadline_trips),
                    hold_left_s=float(msg.hold_left_s), writer=msg.writer,
                    writer_refused=int(msg.writer_refused), refused_writers=list(msg.refused_writers))
        plants = engagement.setdefault("plants", {})  # every plant heard, by instance (one, by the book)
        plants[msg.instance] = word
        if engagement.get("instance", msg.instance) == msg.instance:  # the first plant heard, until followed()
            engagement.update(word)

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
            seen[st.name] = {"level": LEVEL_NAMES.get(level, str(level)), "message": st.message,
                             "hardware_id": st.hardware_id, "values": {kv.key: kv.value for kv in st.values}}

    init_rclpy()
    try:
        node = rclpy.create_node("uwarm_status")
        # Volatile: the current health, not a publisher's history of it.
        node.create_subscription(DiagnosticArray, DIAGNOSTICS, on_diag, QoSProfile(
            depth=100, reliability=QoSReliabilityPolicy.RELIABLE, durability=QoSDurabilityPolicy.VOLATILE))
        node.create_subscription(Engagement, ENGAGEMENT_TOPIC, on_engagement, ENGAGEMENT_QOS)
        t_end = time.monotonic() + wait_s
        while time.monotonic() < t_end:
            rclpy.spin_once(node, timeout_sec=0.05)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    return seen


def _num(values: dict[str, str], key: str, scale: str = "{:.1f}") -> str:
    v = values.get(key)
    if v is None:
        return "-"
    try:
        return scale.format(float(v))
    except ValueError:
        return v


def engagement_line(e: dict[str, Any]) -> str:
    """The status's first line: what the plant is doing with torque."""
    if not e:
        return "plant: no engagement state heard (no sim_node or driver_node on this ROS_DOMAIN_ID?)"
    faults = f"; faults: {'; '.join(e['faults'])}" if e.get("faults") else ""
    left = f", torque off in {e.get('hold_left_s', 0.0):.0f} s unless armed" if e["state"] == "HOLDING" else ""
    return (f"plant: {e['state']} ({e['plant']}, arming epoch {e['epoch']}, deadline trips {e['deadline_trips']}"
            f"{left}): {e['reason']}{faults}")


def writer_line(e: dict[str, Any], seen: dict[str, dict[str, Any]]) -> str | None:
    """The plant's writer and the publishers it refused (None: a plant that gates none: composed, lockstep)."""
    plant = next((v["values"] for v in seen.values() if "writer" in v["values"]), {})
    if not plant and not e.get("writer") and not e.get("refused_writers"):
        return None
    line = f"writer: {e.get('writer') or plant.get('writer') or 'none'}"
    refused = int(plant.get("writer.refused", e.get("writer_refused", 0)))
    others = plant.get("writer.others", "none")
    if others == "none" and e.get("refused_writers"):  # the plant's /diagnostics not heard: its latched word
        others = ", ".join(e["refused_writers"])
    if refused:
        line += (f"; REFUSED {refused} command(s) from other publishers, not applied: {others} "
                 "(uwarm arm --take-over hands over)")
    return line


def followed(e: dict[str, Any], seen: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The engagement of the plant the controller follows (``plant.instance`` on its /diagnostics), where
    more than one plant was heard; else ``e`` as it is."""
    loop = _loop_plant(seen)
    word = e.get("plants", {}).get(loop.get("plant.instance"))
    return {**e, **word} if word else e


def _loop_plant(seen: dict[str, dict[str, Any]]) -> dict[str, str]:
    return next((v["values"] for v in seen.values() if "plant.refused_states" in v["values"]), {})


def plants_line(e: dict[str, Any], seen: dict[str, dict[str, Any]]) -> str | None:
    """The plants on the domain and what the controller refused of the others (None: one plant, none refused)."""
    plants = e.get("plants", {})
    loop = _loop_plant(seen)
    refused = int(loop.get("plant.refused", 0)), int(loop.get("plant.refused_states", 0))
    if len(plants) <= 1 and not any(refused):
        return None
    heard = ", ".join(f"{w['plant']} plant {i} ({w['state']})" for i, w in plants.items())
    line = f"PLANTS: {len(plants)} heard on this ROS domain: {heard}"
    if loop:
        line += (f"; the controller follows {loop.get('plant.instance', 'none')} and REFUSED {refused[0]} "
                 f"engagement(s) and {refused[1]} joint state(s) of the others")
    return line + "; stop the other plant, or give one of the graphs another ROS_DOMAIN_ID"


def guard_line(seen: dict[str, dict[str, Any]]) -> str | None:
    """The loop's guard in one line (None: no loop reports one)."""
    for name in sorted(seen):
        v = seen[name]["values"]
        if "guard" not in v:
            continue
        head = (f"guard ({name}): {v['guard']}, {v.get('guard.detections', '0')} detection(s); rule "
                f"{v.get('guard.threshold', '-')} reversals in {_num(v, 'guard.window_s', '{:g}')} s, now "
                f"{v.get('guard.reversals', '-')}; reaction {v.get('guard.reaction', '-')}")
        last = v.get("guard.last", "")
        return head + (f"; last: {last}" if last else "")
    return None


def link_line(seen: dict[str, dict[str, Any]]) -> str | None:
    """A driver whose link answers after its cycle's wait, in one line (None: every link answers in time)."""
    for name in sorted(seen):
        v = seen[name]["values"]
        if v.get("link.late") == "True":
            return f"LINK ({name}): {v.get('link', '')}"
    return None


def render(seen: dict[str, dict[str, Any]]) -> str:
    rows = [("node", "level", "rate Hz", "misses", "lat p99 ms", "jit p99 ms", "message / last error")]
    for name in sorted(seen):
        s = seen[name]
        v = s["values"]
        rate = _num(v, "rate_hz") if "rate_hz" in v else _num(v, "messages_per_s", "{:.0f}/s")
        misses = v.get("misses", v.get("dropped", "-"))
        note = s["message"]
        if v.get("last_error") and v["last_error"] != note:
            said = "last error, cleared" if v.get("last_error_cleared") == "True" else "last error"
            note = f"{note} ({said}: {v['last_error']})"
        rows.append((name, s["level"], rate, misses, _num(v, "latency_p99_ms", "{:.2f}"),
                     _num(v, "jitter_p99_ms", "{:.2f}"), note[:70]))
    widths = [max(len(str(r[i])) for r in rows) for i in range(len(rows[0]) - 1)]
    return "\n".join("  ".join(str(c).ljust(w) for c, w in zip(r[:-1], widths, strict=True)) + "  " + str(r[-1])
                     for r in rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uwarm status", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--wait", type=float, default=2.5, help="listen this long, s (nodes report at 1 Hz)")
    parser.add_argument("--json", action="store_true", help="print the statuses as JSON")
    ns = parser.parse_args(argv)
    engagement: dict[str, Any] = {}
    seen = collect(ns.wait, engagement)
    engagement = followed(engagement, seen)
    if not seen and not engagement:
        print(f"uwarm status: no /diagnostics heard in {ns.wait:g} s (nothing running on this ROS_DOMAIN_ID?)",
              file=sys.stderr)
        return 2
    if ns.json:
        print(json.dumps({"engagement": engagement, "nodes": seen}, indent=1, sort_keys=True))
    else:
        print(engagement_line(engagement))
        if (line := plants_line(engagement, seen)) is not None:
            print(line)
        if (line := writer_line(engagement, seen)) is not None:
            print(line)
        if (line := guard_line(seen)) is not None:
            print(line)
        if (line := link_line(seen)) is not None:
            print(line)
        print(render(seen))
    return 0


if __name__ == "__main__":
    sys.exit(main())
