"""One writer per arming: the plant applies commands from one publisher only. Pure, no ROS.

As ros2_control grants a command interface to one controller, the plant grants its command input
to one publisher per arming epoch. Who binds: the publisher of the first valid command the plant
takes while armed in an epoch (the arming does not know the controller; the first to command
after it is the one that answered it). From then on a command from any other publisher is
refused: not applied, not refreshing the command deadline, counted per publisher. A new epoch
(a disarm, then an arming) binds afresh. A hand-over (``release``, ``uwarm arm --take-over``)
unbinds the writer while the plant stays armed, and the next command from any other publisher
binds; the one released stays refused in this epoch, so it cannot take the arm straight back,
and with nobody else commanding the command deadline disarms as usual. The controller's own
run-time switch (adrc_node's ``controller``) is the same publisher: it keeps the writer.

A publisher is its GID (bytes: what a copy of the same node under the same name does not share);
the node behind it is named by the ROS side when the graph knows it (``name``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

BOUND = "bound"        # this command's publisher became the writer
WRITER = "writer"      # from the writer: apply
REFUSED = "refused"    # from another publisher: not applied
FIRST_REFUSED = "first refused"  # the same, and the first from this publisher: say so once


@dataclass
class WriterGate:
    """The writer of the current epoch and what was refused, by publisher GID."""

    epoch: int = 0                 # the arming epoch ``writer`` is bound for (0: none yet)
    writer: bytes | None = None    # None: unbound (the next command from anyone but ``released`` binds)
    released: bytes | None = None  # handed over from in this epoch: refused until the next epoch
    refused: dict[bytes, int] = field(default_factory=dict)  # per publisher, over the plant's life
    names: dict[bytes, str] = field(default_factory=dict)    # GID -> node, as the graph named it
    last_refused: bytes | None = None
    bindings: int = 0              # writers bound (armings commanded, plus hand-overs taken)

    def admit(self, gid: bytes, epoch: int) -> str:
        """A valid command from ``gid`` while the plant is armed in ``epoch``: BOUND, WRITER, REFUSED
        or FIRST_REFUSED (only the first two may drive the arm)."""
        if epoch != self.epoch:
            self.epoch, self.writer, self.released = epoch, None, None
        if self.writer is None and gid != self.released:
            self.writer = gid
            self.bindings += 1
            return BOUND
        if gid == self.writer:
            return WRITER
        first = gid not in self.refused
        self.refused[gid] = self.refused.get(gid, 0) + 1
        self.last_refused = gid
        return FIRST_REFUSED if first else REFUSED

    def release(self, epoch: int) -> str:
        """Hand over in ``epoch``: the writer is unbound; the next command from another publisher binds."""
        if epoch != self.epoch or self.writer is None:
            self.epoch, self.writer = epoch, None
            return "no writer bound yet: the next command's publisher binds"
        was, self.writer, self.released = self.writer, None, self.writer
        return f"writer {self.label(was)} released: the next command from another publisher takes over"

    def name(self, gid: bytes, node: str) -> None:
        self.names[gid] = node

    def unnamed(self) -> list[bytes]:
        """The GIDs seen that the graph has not named yet."""
        seen = [g for g in (self.writer, self.released, *self.refused) if g is not None]
        return [g for g in dict.fromkeys(seen) if g not in self.names]

    def label(self, gid: bytes | None) -> str:
        """The node behind ``gid``, or its GID while the graph has not named it."""
        if gid is None:
            return ""
        node = self.names.get(gid)
        if node is None:
            return f"gid {gid.hex()}"
        twin = any(n == node for g, n in self.names.items() if g != gid)  # a copy under the same name
        return f"{node} (gid {gid.hex()[-8:]})" if twin else node

    @property
    def writer_label(self) -> str:
        return self.label(self.writer)

    @property
    def total_refused(self) -> int:
        return sum(self.refused.values())

    def others(self) -> list[str]:
        """Every publisher refused, in the order first refused: 'node: n refused'."""
        return [f"{self.label(g)}: {n} refused" for g, n in self.refused.items()]

    def refused_names(self) -> list[str]:
        return [self.label(g) for g in self.refused]
