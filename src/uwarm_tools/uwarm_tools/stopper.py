"""The launcher's stop helper: the plant disarmed through its own service before any node stops.

    python -m uwarm_tools.stopper [--wait S]

``uwarm launch`` starts it with every graph that has a plant (``plant: true`` in the profile, on this
host or another), so that at the stop it already holds the plant's latched ``/plant/engagement`` and
has matched ``/plant/disarm``: the disarm is one call, not a process start and a discovery. It waits
for one line on stdin (the launcher's stop); then, if the plant is ARMED, it calls ``/plant/disarm``
and waits until the engagement says the plant left ARMED, all within ``--wait``. It prints one line,
``RESULT_PREFIX`` and a JSON object (``outcome``: disarmed, not armed or failed; ``state``,
``seconds``, ``detail``), then leaves the graph (its node destroyed, which the plant hears) and
exits 0. The ros2 launch file runs it with ``--now``: no line to wait for.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

DISARM_WAIT_S = 1.5  # s: the disarm's call and the engagement's answer; the stop goes on after it regardless
STARTUP_MARGIN_S = 5.0  # s: a stop that comes while the helper is still starting (rclpy's import, under load)
EXIT_WAIT_S = 2.0  # s: after its answer, for it to leave the graph (its node destroyed, announced) before a kill
NICE = 10  # the helper's nice value: an observer until the stop, as the live bridge (profiles' live_node)
RESULT_PREFIX = "uwarm-stopper-result "
DISARMED, NOT_ARMED, FAILED = "disarmed", "not armed", "failed"


def parse_result(line: str) -> dict[str, Any] | None:
    """The helper's result from one line of its output, or None for any other line."""
    if not line.startswith(RESULT_PREFIX):
        return None
    try:
        said = json.loads(line[len(RESULT_PREFIX):])
    except ValueError:
        return None
    return said if isinstance(said, dict) and "outcome" in said else None


def disarm_if_armed(op: Any, wait_s: float) -> dict[str, Any]:
    """Disarm the plant if it is ARMED, and wait until it says it left ARMED (``op``: operate.Operator)."""
    from uwarm_core.engagement import ARMED, DISARM_SERVICE

    t0 = time.monotonic()
    t_end = t0 + wait_s

    def result(outcome: str, detail: str = "") -> dict[str, Any]:
        state = str(op.engagement.state) if op.engagement is not None else "unknown"
        return {"outcome": outcome, "state": state, "seconds": round(time.monotonic() - t0, 3), "detail": detail}

    if op.engagement is None:
        return result(NOT_ARMED, "no /plant/engagement heard: no plant up")
    if op.engagement.state != ARMED:
        return result(NOT_ARMED)
    ok, msg = op.call(DISARM_SERVICE, max(0.1, t_end - time.monotonic()))
    if not ok:
        return result(FAILED, msg if ok is None else f"refused: {msg}")
    if not op.spin_until(lambda: op.engagement.state != ARMED, max(0.0, t_end - time.monotonic())):
        return result(FAILED, f"accepted ({msg}) but /plant/engagement still says ARMED after {wait_s:g} s")
    return result(DISARMED, msg)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m uwarm_tools.stopper", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--wait", type=float, default=DISARM_WAIT_S, help="the disarm's bound, s")
    parser.add_argument("--now", action="store_true", help="disarm at once (after --wait s of discovery)")
    ns = parser.parse_args(argv)
    from uwarm_core.engagement import DISARM_SERVICE

    from .cli_exit import run_bounded
    from .operate import Operator

    op = Operator("uwarm_stopper")

    def stop() -> int:
        op.trigger_client(DISARM_SERVICE)  # matched while the graph runs, not at the stop
        if ns.now:
            op.spin_until(lambda: op.engagement is not None, ns.wait)
        else:
            asked = threading.Event()
            threading.Thread(target=lambda: (sys.stdin.readline(), asked.set()), daemon=True).start()
            op.spin_until(asked.is_set, float("inf"))
        said = disarm_if_armed(op, ns.wait)
        print(RESULT_PREFIX + json.dumps(said), flush=True)
        return 0

    return run_bounded(op, stop)

if __name__ == "__main__":
    sys.exit(main())
