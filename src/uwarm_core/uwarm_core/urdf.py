"""The arm's URDF, generated from its parameters, and the links' transforms read back from it. Pure.

One kinematic description, three uses:

- ``describe(arm, limits)`` builds the ``Robot`` (links with their inertias, joints with their
  origins, axes and limits) from ``ArmParams`` and the plant's joint limits; ``to_xml`` writes it as
  URDF, what sim_node and driver_node publish on ``/robot_description``;
- ``from_xml`` reads the joints of any URDF back (the live bridge has only the plant's
  ``/robot_description``, as robot_state_publisher has only its ``robot_description``);
- ``Chain.transforms(positions)`` gives each joint's parent -> child transform at given joint
  positions: the joint's fixed origin, then its rotation about its axis, as a URDF reader does.

Frames (REP 103: x forward, z up): ``world`` is the mounting, z against gravity; ``base_link`` is the
model's base frame (uwarm_core.model: the arm's vertical plane is its x-y plane, gravity along
``arm.gravity_direction``), fixed to ``world`` by the rotation that takes -gravity_direction to +z;
``link1`` and ``link2`` turn about their joints' z axes (q1 from base x, q2 relative to link 1, D-H
alpha = 0), each link along its own x; ``tip`` is fixed at the end of link 2. So the tip's origin in
``base_link`` is ``ArmModel.forward_kinematics`` (tests/test_urdf.py checks it).

What a URDF has no field for is said in XML comments: the rotors' reflected inertia (the model adds
it to M's diagonal) and the water (buoyancy, drag and added mass are uwarm_core.model's; the URDF's
dynamics are the arm in air). Links have visuals only (cylinders of ``water.link_diameter``, no
material: a viewer's layer colours them, the live view's ghost apart from the measured arm), no
collision geometry. The transverse inertias, which a planar arm never feels, are a solid cylinder's:
axial m D^2 / 8, the other equal to ``link_izz``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from . import catalog
from .model import ArmParams

WORLD, BASE, TIP = "world", "base_link", "tip"
LINKS = ("link1", "link2")
MOUNT_JOINT, TIP_JOINT = "base_mount", "tip_joint"
ROBOT_NAME = "uwarm_arm"
MOVING = ("revolute", "continuous")  # joint types that have a position
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # x, y, z, w (ROS's and Foxglove's order)
IDENTITY: Quat = (0.0, 0.0, 0.0, 1.0)
ZERO: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class JointLimits:
    """A plant's joint limits: torque [N m] and speed [rad/s] per joint; position [rad] where the
    plant enforces one (None: continuous joints, as in the simulator, which turns them freely).

    The speed is the actuators' catalog maximum (the drives limit it themselves; no uwarm node does)."""

    effort: tuple[float, ...]
    velocity: tuple[float, ...] = catalog.MAX_SPEED_RAD_S
    lower: tuple[float, ...] | None = None
    upper: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if (self.lower is None) != (self.upper is None):
            raise ValueError("joint limits: give both lower and upper, or neither")
        n = len(self.effort)
        for name in ("velocity", "lower", "upper"):
            values = getattr(self, name)
            if values is not None and len(values) != n:
                raise ValueError(f"joint limits: {name} needs {n} values, got {list(values)}")
        if any(not (math.isfinite(v) and v > 0) for v in (*self.effort, *self.velocity)):
            raise ValueError(f"joint limits: effort and velocity must be finite and > 0, got "
                             f"{list(self.effort)}, {list(self.velocity)}")
        if self.lower is not None and self.upper is not None and any(
                not lo < hi for lo, hi in zip(self.lower, self.upper, strict=True)):
            raise ValueError(f"joint limits: lower {list(self.lower)} must be below upper {list(self.upper)}")


@dataclass(frozen=True)
class Inertial:
    mass: float
    com: Vec3  # in the link's frame
    ixx: float  # about the centre of mass, in the link's axes
    iyy: float
    izz: float


@dataclass(frozen=True)
class Cylinder:
    """A visual along the link's x axis, from its origin."""

    radius: float
    length: float


@dataclass(frozen=True)
class Link:
    name: str
    inertial: Inertial | None = None
    visual: Cylinder | None = None


@dataclass(frozen=True)
class Joint:
    name: str
    type: str  # revolute | continuous | fixed
    parent: str
    child: str
    xyz: Vec3 = ZERO
    rpy: Vec3 = ZERO
    axis: Vec3 = (0.0, 0.0, 1.0)
    limit: tuple[float, float, float, float] | None = None  # lower, upper, effort, velocity
    note: str = ""  # what URDF has no field for (an XML comment)


@dataclass(frozen=True)
class Transform:
    """A child frame in its parent: a point p of the child is ``rotation * p + translation`` there."""

    parent: str
    child: str
    translation: Vec3
    rotation: Quat


@dataclass(frozen=True)
class Chain:
    """The joints of a URDF, parents before children."""

    joints: tuple[Joint, ...]

    @property
    def root(self) -> str:
        children = {j.child for j in self.joints}
        return next(j.parent for j in self.joints if j.parent not in children)

    @property
    def moving(self) -> tuple[str, ...]:
        """The joints that have a position, in order (a JointState's names)."""
        return tuple(j.name for j in self.joints if j.type in MOVING)

    def transforms(self, positions: Mapping[str, float], prefix: str = "") -> list[Transform]:
        """Every joint's parent -> child transform; a moving joint at ``positions[name]``. With a
        ``prefix``, every frame is renamed ``prefix + frame`` and the prefixed root is tied to the
        unprefixed one by an identity: a second tree (a ghost) drawn in the first's space."""
        out = [Transform(self.root, prefix + self.root, ZERO, IDENTITY)] if prefix else []
        for j in self.joints:
            rotation = quat_from_rpy(*j.rpy)
            if j.type in MOVING:
                rotation = quat_mul(rotation, quat_about(j.axis, positions[j.name]))
            out.append(Transform(prefix + j.parent, prefix + j.child, j.xyz, rotation))
        return out


@dataclass(frozen=True)
class Robot:
    name: str
    links: tuple[Link, ...]
    chain: Chain
    notes: tuple[str, ...] = ()


# ----------------------------------------------------------------------------- rotations


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> Quat:
    """URDF's rpy (fixed axes x, y, z: R = Rz(yaw) Ry(pitch) Rx(roll)) as a unit quaternion."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def quat_about(axis: Vec3, angle: float) -> Quat:
    norm = math.sqrt(sum(a * a for a in axis))
    s = math.sin(angle / 2) / norm
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2))


def quat_mul(a: Quat, b: Quat) -> Quat:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def rotate(q: Quat, v: Vec3) -> Vec3:
    """``v`` turned by the unit quaternion ``q``."""
    x, y, z, w = q
    tx, ty, tz = 2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])
    return (v[0] + w * tx + y * tz - z * ty, v[1] + w * ty + z * tx - x * tz, v[2] + w * tz + x * ty - y * tx)


def pose_in(transforms: Sequence[Transform], frame: str, root: str) -> tuple[Vec3, Quat]:
    """``frame``'s origin and orientation in ``root``, composing ``transforms`` (a tree) up to it."""
    by_child = {t.child: t for t in transforms}
    p, q = ZERO, IDENTITY
    while frame != root:
        if frame not in by_child:
            raise KeyError(f"no transform to {frame!r} on the way to {root!r}")
        t = by_child[frame]
        turned = rotate(t.rotation, p)
        p = (turned[0] + t.translation[0], turned[1] + t.translation[1], turned[2] + t.translation[2])
        q = quat_mul(t.rotation, q)
        frame = t.parent
    return p, q


# ----------------------------------------------------------------------------- the arm


def mount_rpy(gravity_direction: Sequence[float]) -> Vec3:
    """``base_link`` in ``world``: roll 90 deg puts the base's y up (gravity along -y, the default),
    then pitch phi, the angle gravity_direction is turned from -y about the base's z."""
    gx, gy = float(gravity_direction[0]), float(gravity_direction[1])
    return (math.pi / 2, math.atan2(gx, -gy), 0.0)


def describe(arm: ArmParams, limits: JointLimits) -> Robot:
    """The arm's links and joints from its parameters; ``limits`` from the plant that publishes it."""
    if len(limits.effort) != len(arm.joint_names):
        raise ValueError(f"joint limits for {len(limits.effort)} joints, the arm has {len(arm.joint_names)}")
    lengths, masses = arm.link_length.tolist(), arm.link_mass.tolist()
    coms, izz, diameters = arm.link_com.tolist(), arm.link_izz.tolist(), arm.link_diameter.tolist()
    links = [Link(WORLD), Link(BASE)]
    joints = [Joint(MOUNT_JOINT, "fixed", WORLD, BASE, rpy=mount_rpy(arm.gravity_direction.tolist()))]
    parent, origin = BASE, 0.0
    for i, (name, link) in enumerate(zip(arm.joint_names, LINKS, strict=True)):
        radius = diameters[i] / 2
        links.append(Link(link, Inertial(masses[i], (coms[i], 0.0, 0.0), masses[i] * radius * radius / 2, izz[i],
                                         izz[i]), Cylinder(radius, lengths[i])))
        if limits.lower is not None and limits.upper is not None:
            kind, limit = "revolute", (limits.lower[i], limits.upper[i], limits.effort[i], limits.velocity[i])
        else:
            kind, limit = "continuous", (0.0, 0.0, limits.effort[i], limits.velocity[i])
        note = (f"rotor inertia {arm.rotor_inertia[i]:g} kg m^2 (output side): no URDF field; uwarm_core.model "
                "adds it to M's diagonal")
        joints.append(Joint(name, kind, parent, link, xyz=(origin, 0.0, 0.0), limit=limit, note=note))
        parent, origin = link, lengths[i]
    links.append(Link(TIP))
    joints.append(Joint(TIP_JOINT, "fixed", parent, TIP, xyz=(origin, 0.0, 0.0)))
    notes = ("Generated by uwarm_core.urdf from the arm's parameters (config/arm.yaml) and the publishing plant's "
             "limits. Dynamics in air: buoyancy, drag and added mass (water.*) are uwarm_core.model's, not here.",)
    return Robot(ROBOT_NAME, tuple(links), Chain(tuple(joints)), notes)


# ----------------------------------------------------------------------------- XML


def _num(x: float) -> str:
    return repr(float(x))  # round-trips: the same doubles come back from the text


def _vec(v: Sequence[float]) -> str:
    return " ".join(_num(x) for x in v)


def _origin(parent: ET.Element, xyz: Sequence[float], rpy: Sequence[float]) -> None:
    ET.SubElement(parent, "origin", xyz=_vec(xyz), rpy=_vec(rpy))


def to_xml(robot: Robot) -> str:
    """The robot as a URDF document (UTF-8 text)."""
    root = ET.Element("robot", name=robot.name)
    for note in robot.notes:
        root.append(ET.Comment(f" {note} "))
    for link in robot.links:
        el = ET.SubElement(root, "link", name=link.name)
        if link.inertial is not None:
            inertial = ET.SubElement(el, "inertial")
            _origin(inertial, link.inertial.com, ZERO)
            ET.SubElement(inertial, "mass", value=_num(link.inertial.mass))
            ET.SubElement(inertial, "inertia", ixx=_num(link.inertial.ixx), ixy="0.0", ixz="0.0",
                          iyy=_num(link.inertial.iyy), iyz="0.0", izz=_num(link.inertial.izz))
        if link.visual is not None:
            visual = ET.SubElement(el, "visual")
            # URDF's cylinder lies along z: turned onto the link's x, centred on the link
            _origin(visual, (link.visual.length / 2, 0.0, 0.0), (0.0, math.pi / 2, 0.0))
            ET.SubElement(ET.SubElement(visual, "geometry"), "cylinder", radius=_num(link.visual.radius),
                          length=_num(link.visual.length))
    for j in robot.chain.joints:
        if j.note:
            root.append(ET.Comment(f" {j.name}: {j.note} "))
        el = ET.SubElement(root, "joint", name=j.name, type=j.type)
        ET.SubElement(el, "parent", link=j.parent)
        ET.SubElement(el, "child", link=j.child)
        _origin(el, j.xyz, j.rpy)
        if j.type in MOVING:
            ET.SubElement(el, "axis", xyz=_vec(j.axis))
        if j.limit is not None:
            lower, upper, effort, velocity = j.limit
            bounds = {"lower": _num(lower), "upper": _num(upper)} if j.type == "revolute" else {}
            ET.SubElement(el, "limit", **bounds, effort=_num(effort), velocity=_num(velocity))
    ET.indent(root)
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _floats(el: ET.Element | None, attr: str, default: Vec3) -> Vec3:
    text = el.get(attr) if el is not None else None
    if text is None:
        return default
    values = [float(v) for v in text.split()]
    if len(values) != 3:
        raise ValueError(f"URDF: {attr}={text!r} needs 3 numbers")
    return values[0], values[1], values[2]


def from_xml(text: str) -> Chain:
    """The joints of a URDF document, parents before children (``ValueError``: not a URDF tree)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"URDF: not XML: {exc}") from exc
    if root.tag != "robot":
        raise ValueError(f"URDF: the root element is <{root.tag}>, not <robot>")
    joints = {}
    for el in root.findall("joint"):
        parent, child = el.find("parent"), el.find("child")
        if parent is None or child is None:
            raise ValueError(f"URDF: joint {el.get('name')!r} needs a parent and a child")
        origin = el.find("origin")
        j = Joint(el.get("name", ""), el.get("type", ""), parent.get("link", ""), child.get("link", ""),
                  _floats(origin, "xyz", ZERO), _floats(origin, "rpy", ZERO), _floats(el.find("axis"), "xyz",
                                                                                       (1.0, 0.0, 0.0)))
        if j.type not in (*MOVING, "fixed"):
            raise ValueError(f"URDF: joint {j.name!r} of type {j.type!r}: only revolute, continuous and fixed here")
        joints[j.child] = j
    if not joints:
        raise ValueError("URDF: no joints")
    ordered: list[Joint] = []
    roots = {j.parent for j in joints.values()} - set(joints)
    if len(roots) != 1:
        raise ValueError(f"URDF: one root link expected, found {sorted(roots)}")
    frontier = list(roots)
    while frontier:
        link = frontier.pop(0)
        for j in joints.values():
            if j.parent == link:
                ordered.append(j)
                frontier.append(j.child)
    if len(ordered) != len(joints):
        raise ValueError("URDF: the joints do not form one tree")
    return Chain(tuple(ordered))
