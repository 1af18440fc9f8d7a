"""When driver_node's cycle waits for the drives' answer, and whether the controller answered in time. Pure.

Each cycle writes the command it holds, waits for the answer (the state sampled as that command arrived),
publishes it, and the controller's answer to that state is written by the next cycle. The loop closes in one
period only if the wire's round trip and the controller's turnaround fit in it: at the paper's 9600 bps the
frames alone take 45.8 ms of the 50 (uwarm_driver.rs232.answer_time), leaving a controller 4.2 ms.
"""

from __future__ import annotations

# Assumptions, not measured on the rig: the box answers within 3 ms of a frame's last byte (its handling and the
# host's wake-up); the cycle needs 1 ms after the answer to publish it before the next cycle begins.
ANSWER_MARGIN_S = 0.003
CYCLE_END_S = 0.001


def feedback_wait_s(period: float, answer_s: float) -> float:
    """How long the cycle waits for the answer to its command before it publishes what it has.

    Half a period at least: a host stalled past it publishes the last state and keeps its rhythm. Longer when
    the wire needs it (``answer_s``, the transport's), up to the end of the cycle: at 9600 bps the box's answer
    comes 45.8 ms after the command, and a half-period wait published every state one cycle late (96 ms from
    sample to torque instead of 46: bench/results/hil_delay.md). A state published that late still beats a
    stale one: were the controller's answer to miss the next cycle, the drives keep the command before it (a
    period more for that command alone; ``CycleCounts`` counts it), where a stale state misleads the observer."""
    return max(0.5 * period, min(answer_s + ANSWER_MARGIN_S, period - CYCLE_END_S))


class CycleCounts:
    """What each cycle's timing gave, for /diagnostics: states published that are not their cycle's answer (the
    wait ran out: the readings are an older cycle's, sent again with a new stamp), and cycles whose command does
    not answer the last state published (the controller's answer came after the cycle, or not at all: the drives
    got the command before it again, a period later than the loop's delay model says). Commands are judged only
    while armed and once the controller has answered at all since the arming."""

    def __init__(self) -> None:
        self.published_ns: int | None = None  # the stamp of the last state published
        self.answered_ns: int | None = None   # the state stamp the last accepted command answers
        self.states = 0
        self.stale = 0
        self.cycles = 0
        self.late = 0

    def published(self, stamp_ns: int, fresh: bool) -> None:
        """A state out, stamped ``stamp_ns``; ``fresh``: it is this cycle's answer."""
        self.published_ns = stamp_ns
        self.states += 1
        self.stale += not fresh

    def answered(self, stamp_ns: int) -> None:
        self.answered_ns = stamp_ns

    def cycle(self, armed: bool) -> bool:
        """A cycle about to write its command: True (and counted) if that command is not the last state's answer."""
        if not armed:
            self.answered_ns = None  # a new arming: nothing to answer until its controller does
            return False
        if self.answered_ns is None or self.published_ns is None:
            return False
        self.cycles += 1
        late = self.answered_ns < self.published_ns
        self.late += late
        return late

    def values(self) -> dict[str, int]:
        return {"states_stale": self.stale, "states_out": self.states, "commands_late": self.late,
                "commands_judged": self.cycles}
