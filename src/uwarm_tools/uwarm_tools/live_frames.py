"""The links' transforms the live bridge publishes, without ROS or the SDK (live_tf adapts them).

Two trees, each from a topic of joint positions and each at its messages' header stamps, so a 3D
panel places the arm where it was at that instant:

- **measured** (``MEASURED``): ``/joint_states``, the URDF's own frame names (``world``,
  ``base_link``, ``link1``, ``link2``, ``tip``);
- **the ghost** (``GHOST``): ``/reference``, the same frames under the prefix ``reference/``, its
  root tied to the measured root by an identity, so both draw in one space.

The kinematics are the plant's URDF, read from ``/robot_description`` (uwarm_core.urdf): the
bridge needs no arm parameters of its own, and a replayed bag carries its run's arm. As
robot_state_publisher splits them, ``static_frames`` are the fixed joints (``/tf_static``) and
``moving_frames`` the ones a joint state moves (``/tf``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from uwarm_core.names import JOINT_STATES, REFERENCE, joint_order
from uwarm_core.urdf import MOVING, Chain, Transform


@dataclass(frozen=True)
class Tree:
    channel: str  # the Foxglove channel of its FrameTransforms
    source: str  # the ROS topic whose header stamp and positions (per joint name) move it
    prefix: str  # put before every frame's name


MEASURED = Tree("/uwarm/transforms", JOINT_STATES, "")
GHOST = Tree("/uwarm/transforms/reference", REFERENCE, "reference/")
TREES = (MEASURED, GHOST)


def positions(chain: Chain, names: Sequence[str], values: Sequence[float]) -> dict[str, float] | None:
    """The chain's joint positions from a message's names and positions (None: a joint missing)."""
    order = joint_order(names, chain.moving)
    if order is None or len(values) != len(names):
        return None
    return {joint: float(values[i]) for joint, i in zip(chain.moving, order, strict=True)}


def frames(chain: Chain, names: Sequence[str], values: Sequence[float], prefix: str = "") -> list[Transform] | None:
    """Every link's transform at a message's positions (None: its joints are not the chain's)."""
    q = positions(chain, names, values)
    return None if q is None else chain.transforms(q, prefix)


def _split(chain: Chain, transforms: list[Transform], moving: bool) -> list[Transform]:
    children = {j.child for j in chain.joints if (j.type in MOVING) == moving}
    return [t for t in transforms if t.child in children]


def static_frames(chain: Chain) -> list[Transform]:
    """The fixed joints' transforms (robot_state_publisher's /tf_static)."""
    return _split(chain, chain.transforms(dict.fromkeys(chain.moving, 0.0)), moving=False)


def moving_frames(chain: Chain, names: Sequence[str], values: Sequence[float]) -> list[Transform] | None:
    """The moving joints' transforms at a joint state (robot_state_publisher's /tf)."""
    out = frames(chain, names, values)
    return None if out is None else _split(chain, out, moving=True)
