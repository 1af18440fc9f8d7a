"""A parameter flood: set_parameters on a node at a fixed rate until killed (or --seconds).

    python bench/_param_flood.py [--node /adrc_node] [--rate 100] [--seconds 0] [--start-after 5]

Alternates ``rho`` between 1.0 and 1.01 (harmless, and every change is a full validation in
adrc_node: all hosted controllers rebuilt). Requests are sent without waiting for the answers,
as a careless tuning script would; at exit it prints how many were sent and accepted.
Used by bench/loop_timing.py (the flood configuration) on the graph's ROS domain.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--node", default="/adrc_node")
    ap.add_argument("--rate", type=float, default=100.0, help="updates per second")
    ap.add_argument("--seconds", type=float, default=0.0, help="0: until SIGINT/SIGTERM")
    ap.add_argument("--start-after", type=float, default=0.0, help="s to wait before the first update")
    ns = ap.parse_args(argv)

    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from uwarm_ros.rosutil import init_rclpy

    stop = False

    def on_signal(*_: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    init_rclpy(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("param_flood")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    client = node.create_client(SetParameters, f"{ns.node}/set_parameters")
    if not client.wait_for_service(timeout_sec=30.0):
        print(f"param_flood: no service {ns.node}/set_parameters", file=sys.stderr)
        return 2
    t_end = time.monotonic() + ns.start_after
    while not stop and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    futures = []
    t_next = time.monotonic()
    t_stop = t_next + ns.seconds if ns.seconds > 0 else float("inf")
    while not stop and time.monotonic() < t_stop:
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=1.01 if len(futures) % 2 else 1.0)
        futures.append(client.call_async(SetParameters.Request(parameters=[Parameter(name="rho", value=pv)])))
        t_next += 1.0 / ns.rate
        while not stop and time.monotonic() < t_next:
            ex.spin_once(timeout_sec=max(0.0, t_next - time.monotonic()))
    for _ in range(40):  # collect the last answers
        ex.spin_once(timeout_sec=0.05)
    accepted = sum(1 for f in futures if f.done() and f.result().results[0].successful)
    print(f"param_flood: {len(futures)} sent, {sum(f.done() for f in futures)} answered, {accepted} accepted")
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
