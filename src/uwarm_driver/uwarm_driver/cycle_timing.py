"""How long driver_node's cycle waits for the drives' answer, and what a slower answer does to the loop. Pure.

Each cycle writes its command, waits up to ``feedback_wait_s`` for the answer (the state sampled as the
command arrived) and publishes the state it has. An answer that takes longer (``Transport.answer_s``:
at the paper's 9600 bps the two RS232 frames alone are 45.8 ms) comes after the wait and goes out with
the next cycle: every state a cycle late, so the loop's delay from sample to torque is the link's plus
one period (96 ms at 9600 bps, bench/results/hil_delay.md), and the controller must be commissioned for
that (docs/commissioning.md).
"""

from __future__ import annotations

# Of a period: long enough for a CAN or fast serial answer, short enough that a late one leaves the rest
# of the period for the publish and the controller's answer.
FEEDBACK_WAIT_FRACTION = 0.5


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
            f"{feedback_wait_s(period) * 1e3:.0f} ms wait, so every state goes out a cycle late: the loop's delay is "
            f"the link's plus {period * 1e3:.0f} ms (96 ms at 9600 bps); run a controller commissioned for it "
            "(config/commissioned/adrc_96ms.yaml at 9600 bps, docs/commissioning.md)")
