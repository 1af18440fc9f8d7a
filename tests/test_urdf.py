"""uwarm_core.urdf: the generated URDF against the model's kinematics and an independent URDF reader
(Pinocchio), read back as the live bridge reads /robot_description. The dynamics are tests/test_model.py's."""

from __future__ import annotations

import math

import numpy as np
import pytest
from uwarm_core.model import ArmModel, ArmParams

from uwarm_core import urdf

RNG = np.random.default_rng(24)
DRIVER = urdf.JointLimits(effort=(8.0, 3.0), lower=(-0.6, -2.4), upper=(2.2, 2.4))  # a stricter rig's
SIM = urdf.JointLimits(effort=(28.0, 11.0))
TILTED = ArmParams(link_length=(0.3, 0.25), gravity_direction=(0.6, 0.8))


def _chain(arm: ArmParams, limits: urdf.JointLimits = DRIVER) -> urdf.Chain:
    return urdf.from_xml(urdf.to_xml(urdf.describe(arm, limits)))


@pytest.mark.parametrize("arm", [ArmParams(), TILTED], ids=["paper", "tilted"])
def test_the_tip_read_back_from_the_urdf_is_the_models_forward_kinematics(arm):
    chain = _chain(arm)
    assert chain.moving == arm.joint_names and chain.root == urdf.WORLD
    model = ArmModel(arm)
    for q in RNG.uniform(-math.pi, math.pi, (20, 2)):
        tf = chain.transforms(dict(zip(chain.moving, q, strict=True)))
        elbow, tip = model.forward_kinematics(q)
        for frame, xy in (("link2", elbow), (urdf.TIP, tip)):
            p, _ = urdf.pose_in(tf, frame, urdf.BASE)
            np.testing.assert_allclose(p, [*xy, 0.0], rtol=0, atol=1e-12)
        # the ghost: the same tree under a prefix, tied to the measured one's root
        ghost = chain.transforms(dict(zip(chain.moving, q, strict=True)), prefix="reference/")
        np.testing.assert_allclose(urdf.pose_in(ghost, "reference/tip", urdf.WORLD)[0],
                                   urdf.pose_in(tf, urdf.TIP, urdf.WORLD)[0], rtol=0, atol=1e-15)


@pytest.mark.parametrize("gravity", [(0.0, -1.0), (0.6, 0.8), (-1.0, 0.0), (0.0, 2.0), (0.3, -0.1)])
def test_the_mounting_puts_gravity_down(gravity):
    """REP 103's z up in the world: base_link's gravity direction, turned by the mounting, is -z."""
    rotation = urdf.quat_from_rpy(*urdf.mount_rpy(gravity))
    down = urdf.rotate(rotation, (*(np.asarray(gravity) / np.hypot(*gravity)), 0.0))
    np.testing.assert_allclose(down, [0.0, 0.0, -1.0], rtol=0, atol=1e-15)


def test_pinocchio_places_every_frame_where_the_transforms_do():
    """An independent URDF reader's forward kinematics (rpy, axes, origins) against ``Chain.transforms``."""
    import pinocchio as pin

    xml = urdf.to_xml(urdf.describe(TILTED, DRIVER))
    model = pin.buildModelFromXML(xml)
    data = model.createData()
    chain = urdf.from_xml(xml)
    for q in RNG.uniform(-2.0, 2.0, (10, 2)):
        pin.framesForwardKinematics(model, data, q)
        tf = chain.transforms(dict(zip(chain.moving, q, strict=True)))
        for frame in (urdf.BASE, *urdf.LINKS, urdf.TIP):
            placement = data.oMf[model.getFrameId(frame)]
            p, rotation = urdf.pose_in(tf, frame, urdf.WORLD)
            np.testing.assert_allclose(p, placement.translation, rtol=0, atol=1e-12)
            x, y, z, w = rotation
            np.testing.assert_allclose(pin.Quaternion(w, x, y, z).matrix(), placement.rotation, rtol=0, atol=1e-12)


def test_the_limits_are_the_plants():
    """A driver's URDF: revolute joints with its position and torque limits; the sim's: continuous (it
    limits no position). Velocity: the actuators' catalog speed. Rotor inertia and the water as notes."""
    from xml.etree import ElementTree as ET

    from uwarm_core import catalog

    def limits(limits: urdf.JointLimits) -> dict[str, tuple[str, dict[str, float]]]:
        root = ET.fromstring(urdf.to_xml(urdf.describe(ArmParams(), limits)))
        return {j.get("name"): (j.get("type"), {k: float(v) for k, v in j.find("limit").attrib.items()})
                for j in root.findall("joint") if j.find("limit") is not None}

    speed = catalog.MAX_SPEED_RAD_S
    assert limits(DRIVER) == {
        "joint1": ("revolute", {"lower": -0.6, "upper": 2.2, "effort": 8.0, "velocity": speed[0]}),
        "joint2": ("revolute", {"lower": -2.4, "upper": 2.4, "effort": 3.0, "velocity": speed[1]})}
    assert limits(SIM) == {"joint1": ("continuous", {"effort": 28.0, "velocity": speed[0]}),
                           "joint2": ("continuous", {"effort": 11.0, "velocity": speed[1]})}
    text = urdf.to_xml(urdf.describe(ArmParams(), SIM))
    assert "rotor inertia 0.2 kg m^2" in text and "rotor inertia 0.067 kg m^2" in text and "added mass" in text
    assert "<collision" not in text and text.count("<cylinder") == 2
    for bad, words in [(dict(effort=(1.0,), lower=(0.0,)), "both lower and upper"),
                       (dict(effort=(1.0, 0.0)), "finite and > 0"),
                       (dict(effort=(1.0, 2.0), velocity=(1.0,)), "velocity"),
                       (dict(effort=(1.0, 1.0), lower=(0.0, 1.0), upper=(1.0, 1.0)), "below upper")]:
        with pytest.raises(ValueError, match=words):
            urdf.JointLimits(**bad)


@pytest.mark.parametrize(("text", "words"), [
    ("<robot", "not XML"), ("<sdf/>", "not <robot>"), ("<robot name='r'/>", "no joints"),
    ("<robot><joint name='j' type='prismatic'><parent link='a'/><child link='b'/></joint></robot>", "prismatic"),
    ("<robot><joint name='j' type='fixed'><parent link='a'/><child link='b'/></joint>"
     "<joint name='k' type='fixed'><parent link='c'/><child link='d'/></joint></robot>", "one root link"),
])
def test_a_bad_description_is_refused_saying_why(text, words):
    with pytest.raises(ValueError, match=words):
        urdf.from_xml(text)
