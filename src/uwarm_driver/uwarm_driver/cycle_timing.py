"""How long driver_node's cycle waits for the drives' answer, and what a slower answer does to the loop. Pure.

Each cycle writes its command, waits up to ``feedback_wait_s`` for the answer (the state sampled as the
command arrived) and publishes the state it has; the controller's next command must be back before the
next cycle. An answer that takes longer than the wait (``Transport.answer_s``: both RS232 frames' wire
time, 37.5 ms at the paper's 9600 bps, 75 ms at 4800) comes after it and goes out with the next cycle:
every state a cycle late, so the loop's delay from sample to torque is the link's plus one period, and the
controller must be commissioned for that (docs/commissioning.md).
"""

from __future__ import annotations

# Of a period: 42.5 ms at 20 Hz holds the 37.5 ms answer of 9600 bps with 5 ms for its jitter, and leaves
# 7.5 ms for the state's publish, the controller and its command back (~3 ms on this machine's HIL graph).
FEEDBACK_WAIT_FRACTION = 0.85


def feedback_wait_s(period: float) -> float:
    """How long the cycle waits for the answer to its command [s]."""
    return FEEDBACK_WAIT_FRACTION * period


def states_a_cycle_late(period: float, answer_s: float) -> bool:
    """Whether the answer (``answer_s`` after the command) comes after the cycle's wait."""
    return answer_s > feedback_wait_s(period)


def late_warning(link: str, period: float, answer_s: float) -> str | None:
    """The start-up warning for a link whose answer comes after the wait, or None."""
    if not states_a_cycle_late(period, answer_s):
        return None
    return (f"{link}: the drives' answer comes {answer_s * 1e3:.1f} ms after each command, after the cycle's "
            f"{feedback_wait_s(period) * 1e3:.1f} ms wait, so every state goes out a cycle late: the loop's delay "
            f"is the link's plus {period * 1e3:.0f} ms; run a controller commissioned for it (uwarm identify on a "
            "commissioning run, then the tuning with --delay-known: docs/commissioning.md)")
