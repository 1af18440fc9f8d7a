"""One plant per controller: the writer rule (uwarm_core.writer) seen from the other side. Pure, no ROS.

A second plant on the domain (``ros2 run uwarm_sim sim_node`` typed into the rig's terminal, another
user's graph, another host) puts its ``/plant/engagement`` and ``/joint_states`` beside the rig's.
A controller or reference that followed both would flip between their engagements and compute on
mixed states: torque steps on the real arm. So a node follows one plant (:class:`PlantFollower`):

- **Engagement**: by the plant's ``instance`` (uwarm_msgs/Engagement, one per plant process). The
  first plant heard is followed; another one's engagement is refused while the followed one is alive
  (heard within ``silence_s``: its heartbeat is 1 Hz), except that an armed plant is followed in place
  of one that is not (the arming the operator made). A plant that fell silent (it died) is replaced by
  the next one heard.
- **States**: only those of the followed plant's own ``/joint_states`` publisher, by the GID its
  engagement announces (``states_gid``); any other publisher's are refused, counted by GID. A plant
  that announces none (empty) has all states used.

The plant itself refuses an arming while it hears another plant's engagement (:class:`PlantsHeard`,
in uwarm_ros.engagement_ros), so an arming begins with one plant on the domain.
"""

from __future__ import annotations

import os
import secrets
import socket
from dataclasses import dataclass, field

FOLLOW = "follow"                # from the followed plant (or it now is)
REFUSED = "refused"              # another plant's, not followed
FIRST_REFUSED = "first refused"  # the same, the first from that plant (or publisher): say so once
HEARTBEAT_S = 1.0                # the plant's engagement heartbeat (uwarm_ros.engagement_ros)
SILENCE_S = 3.0 * HEARTBEAT_S    # no engagement for this long: that plant is gone


def plant_instance() -> str:
    """A name for this plant process, unique on the domain: host and pid (what an operator can find),
    and a token (two containers may share a host name and a pid)."""
    return f"{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(3)}"


def _count(seen: dict, key: object) -> str:
    first = key not in seen
    seen[key] = seen.get(key, 0) + 1
    return FIRST_REFUSED if first else REFUSED


@dataclass
class PlantFollower:
    """Which plant's engagement and states a node follows, on a steady clock in seconds."""

    silence_s: float = SILENCE_S
    instance: str | None = None   # the plant followed (None: none heard yet)
    states_gid: bytes = b""       # its /joint_states publisher (b"": not announced: all used)
    armed: bool = False           # the followed plant's last word
    heard_s: float = float("-inf")
    refused: dict[str, int] = field(default_factory=dict)            # engagements, per other instance
    refused_states: dict[bytes, int] = field(default_factory=dict)   # states, per other publisher
    switches: int = 0             # times another plant was followed in place of one heard before

    def admit(self, instance: str, armed: bool, now_s: float, states_gid: bytes = b"") -> str:
        """An engagement message of plant ``instance``: FOLLOW (act on it), REFUSED or FIRST_REFUSED."""
        if instance != self.instance:
            gone = now_s - self.heard_s > self.silence_s
            if not (self.instance is None or gone or (armed and not self.armed)):
                return _count(self.refused, instance)
            self.switches += self.instance is not None
            self.instance = instance
        self.armed, self.heard_s, self.states_gid = armed, now_s, bytes(states_gid)
        return FOLLOW

    def admit_state(self, gid: bytes) -> str:
        """A state from publisher ``gid``: FOLLOW (use it), REFUSED or FIRST_REFUSED. Before any plant
        is followed nothing is used (not counted: no plant is known to refuse for)."""
        if self.instance is None:
            return REFUSED
        if not self.states_gid or gid == self.states_gid:
            return FOLLOW
        return _count(self.refused_states, gid)

    @property
    def total_refused(self) -> int:
        return sum(self.refused.values())

    @property
    def total_refused_states(self) -> int:
        return sum(self.refused_states.values())

    def others(self) -> list[str]:
        """The other plants refused, each with its count, in the order first refused."""
        return [f"{i}: {n}" for i, n in self.refused.items()]


@dataclass
class PlantsHeard:
    """The other plants a plant hears on the domain, by instance: when each was last heard."""

    own: str
    silence_s: float = SILENCE_S
    last: dict[str, tuple[float, str]] = field(default_factory=dict)  # instance -> (steady s, kind)

    def heard(self, instance: str, kind: str, now_s: float) -> None:
        if instance != self.own:
            self.last[instance] = (now_s, kind)

    def alive(self, now_s: float) -> list[str]:
        """The others heard within ``silence_s``: 'kind plant instance'."""
        return [f"{kind} plant {i}" for i, (t, kind) in self.last.items() if now_s - t <= self.silence_s]
