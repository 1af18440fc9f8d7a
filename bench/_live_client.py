"""A Foxglove client on the live bridge, subscribed to every channel, until SIGTERM (bench/loop_timing.py).

    python bench/_live_client.py --port 8765 [--freeze-after S]

Runs the tests' independent client (tests/live_client/client.js: npm's @foxglove/ws-protocol, Node.js),
retrying until the bridge serves, subscribes to every channel (the messages are counted, not printed).
``--freeze-after S``: S s after subscribing, SIGSTOP the client, a client that stops reading (a laptop
asleep, a stalled browser tab): the bridge's per-client queue fills and drops, the graph must not notice.
At exit it prints what it received per topic.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

CLIENT = Path(__file__).resolve().parents[1] / "tests" / "live_client" / "client.js"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--freeze-after", type=float, default=0.0,
                    help="s after subscribing to SIGSTOP the client (0: never)")
    ap.add_argument("--connect-timeout", type=float, default=60.0)
    ns = ap.parse_args(argv)
    stop = False

    def on_signal(*_: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    t_end = time.monotonic() + ns.connect_timeout
    while True:
        node = subprocess.Popen(["node", str(CLIENT), f"ws://127.0.0.1:{ns.port}"], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, text=True, cwd=CLIENT.parent)
        first = node.stdout.readline()  # {"event":"open"} or an error, then close
        if '"open"' in first:
            break
        node.wait()
        if stop or time.monotonic() > t_end:
            print(f"live client: no server on port {ns.port}")
            return 1
        time.sleep(0.2)
    node.stdin.write(json.dumps({"op": "subscribe", "all": True, "print": False}) + "\n")
    node.stdin.flush()
    subscribed = time.monotonic()
    frozen = False
    while not stop:
        if ns.freeze_after > 0 and not frozen and time.monotonic() - subscribed >= ns.freeze_after:
            node.send_signal(signal.SIGSTOP)
            frozen = True
        time.sleep(0.1)
    if frozen:
        node.send_signal(signal.SIGCONT)
    # The client reports its counts when asked, and by itself when the server goes (the graph stopped first).
    counts: dict[str, int] = {}
    time.sleep(0.5)  # a server that went with the graph: the client's close has come by now
    closed = node.poll() is not None
    try:
        node.stdin.write(json.dumps({"op": "counts"}) + "\n")
        node.stdin.flush()
    except OSError:
        pass  # it has exited: its last words are in its output
    for line in node.stdout:
        try:
            event = json.loads(line)
        except ValueError:
            continue
        if event["event"] == "counts":
            counts = event["counts"]
            break
    node.kill()
    node.wait()
    total = sum(counts.values())
    what = (f", frozen {ns.freeze_after:g} s after subscribing" if frozen else "") + \
        (", until the server closed" if closed else "")
    print(f"live client: {total} messages on {len(counts)} channels{what}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
