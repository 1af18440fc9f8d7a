"""The one-writer rule (uwarm_core.writer) on ROS: names from the graph, one WARN per other writer.

A plant that takes ``/joint_command`` with its publishers' GIDs (ControlThread.subscribe with
``publisher_gid=True``) asks :meth:`WriterGuard.admit` before it applies a command; the
engagement adapter (uwarm_ros.engagement_ros) puts the writer on ``/plant/engagement`` and
/diagnostics and offers the hand-over. The graph names a publisher only once its node's
announcement arrived, which may come after its first message: a GID not yet named is named at
the next ``resolve`` (once a second, from the engagement's heartbeat).
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node
from uwarm_core.writer import BOUND, FIRST_REFUSED, WRITER, WriterGate

from .publisher_gid import publisher_nodes


class WriterGuard:
    """The gate of ``node``'s command ``topic``; call under the plant's lock."""

    def __init__(self, node: Node, topic: str) -> None:
        self.node, self.topic = node, topic
        self.gate = WriterGate()
        self._unwarned: list[bytes] = []  # refused, not yet said with a name

    def admit(self, gid: bytes, epoch: int) -> bool:
        """True: ``gid`` is (now) the writer of ``epoch``, apply its command; False: refused."""
        verdict = self.gate.admit(gid, epoch)
        if verdict == WRITER:
            return True
        if verdict in (BOUND, FIRST_REFUSED):
            self.resolve()
        if verdict == BOUND:
            self.node.get_logger().info(f"writer: {self.gate.writer_label} commands the arm in arming epoch {epoch}")
            return True
        if verdict == FIRST_REFUSED:
            self._unwarned.append(gid)
            self._warn()
        return False

    def release(self, epoch: int) -> str:
        return self.gate.release(epoch)

    def resolve(self) -> None:
        """Name the GIDs the graph knows now; say a refused writer once it is named (or at once if
        the graph does not know it within two tries: its GID then)."""
        if self.gate.unnamed():
            for gid, name in publisher_nodes(self.node, self.topic).items():
                self.gate.name(gid, name)
        self._warn()

    def _warn(self, force: bool = False) -> None:
        g = self.gate
        for gid in list(self._unwarned):
            if gid in g.names or force:
                self._unwarned.remove(gid)
                self.node.get_logger().warning(
                    f"commands from {g.label(gid)} on {self.topic} refused (not applied): the writer of arming "
                    f"epoch {g.epoch} is {g.writer_label or 'being handed over'}; `uwarm arm --take-over` hands over")

    def heartbeat(self) -> None:
        """Once a second: name what the graph knows now; a refused writer still unnamed is said by GID."""
        pending = list(self._unwarned)
        self.resolve()
        if pending and pending == self._unwarned:
            self._warn(force=True)

    def values(self) -> dict[str, Any]:
        """For /diagnostics."""
        g = self.gate
        return {"writer": g.writer_label or "none", "writer.epoch": g.epoch, "writer.refused": g.total_refused,
                "writer.others": "; ".join(g.others()) or "none", "writer.last_refused": g.label(g.last_refused)}
