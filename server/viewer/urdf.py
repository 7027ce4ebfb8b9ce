"""URDF of each exoskeleton-with-leg, generated from the model the session runs.

One source of truth: the link lengths, masses, centres of mass and inertias come from the
session's own plan (:func:`exocore.session.build_session`, i.e. the lumped exoskeleton +
patient model of :mod:`exocore.models.patient`), the joint limits from the device's ROM
(:mod:`exocore.models.device`), so the 3D view cannot drift from what the controller drives.

Frames. The model is planar (:mod:`exocore.models.two_link`): the patient faces +x, gravity
is −y, angles are counter-clockwise positive. The URDF (and viser) world is z-up, so the
sagittal plane is x–z and the model's counter-clockwise rotation (from +x toward up) is a
rotation about −y: every joint's axis is ``0 -1 0``. Each link's longitudinal axis is its
local −z, so at q = 0 link 1 continues the base's axis and link 2 continues link 1's (the
papers' definitions of q1 and q2). The base's axis is pitched by the plan's ``base_pitch``
from the downward vertical (seated knee–ankle: π/2, the thigh forward).

Joint angles in the URDF are the model's coordinates, the same as the recorded samples'
``q`` and ``q_ref`` (:mod:`exocore.runtime.samples`), so a sample drives the view as is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.etree import ElementTree as ET

from exocore.anthropometry import segment
from exocore.models import gait_hip_knee
from exocore.models.device import DeviceSpec
from exocore.models.two_link import TwoLinkParams
from exocore.session import SessionConfig, build_session
from exocore.validation import ConfigError, check_range

#: Link radius drawn [m]: a visual choice (the model is planar and has no thickness).
LINK_RADIUS = 0.025
#: Joint speed limit written into the URDF [rad/s]: the supervisor's start-refusal speed is
#: 0.5 rad/s, the routines peak near 3 rad/s in gait; URDF needs a number, this one is the
#: actuators' (FHA-14C-100 at 6000 rpm input / 100 ≈ 6.3 rad/s).
JOINT_SPEED_LIMIT = 6.3
#: Height of joint 1 above the floor [m]: seated knee (a chair) and standing hip.
SEAT_HEIGHT = 0.55


@dataclass(frozen=True, slots=True)
class LegGeometry:
    """What the URDF of one leg is built from (SI, model coordinates)."""

    device: DeviceSpec
    plant: TwoLinkParams  # the lumped model the session simulates / controls
    link2_length: float  # [m] link 2 (foot on the knee–ankle device, shank on the gait one)
    base_length: float  # [m] the base segment drawn (thigh, or the pelvis's height)
    leg: str  # "left" or "right"

    def __post_init__(self) -> None:
        check_range("link2_length", self.link2_length, 0.05, 1.5, "m")
        check_range("base_length", self.base_length, 0.05, 1.5, "m")
        if self.leg not in ("left", "right"):
            raise ConfigError("leg", f"leg must be 'left' or 'right', got {self.leg!r}")

    @property
    def link_names(self) -> tuple[str, str]:
        return (self.device.links[0].name, self.device.links[1].name)

    @property
    def link_lengths(self) -> tuple[float, float]:
        return (self.plant.l1, self.link2_length)

    @property
    def joint1_height(self) -> float:
        """Joint 1 above the floor: a standing hip clears the leg, a seated knee a chair."""
        if self.device.name == gait_hip_knee.NAME:
            return self.plant.l1 + self.link2_length + 0.05
        return SEAT_HEIGHT


def session_link_lengths(config: SessionConfig) -> tuple[float, float]:
    """The device's two link adjustments [m] as the session sets them.

    Mirrors :func:`exocore.session.build_session`: the patient's measured lengths, else de
    Leva's estimate from height; the tests check link 1 against the plan's ``l1``.
    """
    if config.paper_conditions and config.routine == "gait":
        plan_l1 = gait_hip_knee.PAPER_PARAMS.l1
        return (plan_l1, gait_hip_knee.PAPER_SHANK_LENGTH)
    if config.patient.link_lengths is not None:
        return config.patient.link_lengths
    body = config.patient.body
    if config.routine == "acl":
        return segment(body, "shank").length, segment(body, "foot").length
    return segment(body, "thigh").length, segment(body, "shank").length


def session_geometries(config: SessionConfig) -> dict[str, LegGeometry]:
    """Each leg's geometry from the session's own plan (the model it runs), by leg."""
    plan = build_session(config)
    _, link2 = session_link_lengths(config)
    base = (segment(config.patient.body, "thigh").length if config.routine == "acl"
            else PELVIS_HEIGHT)
    return {leg.leg: LegGeometry(plan.device, leg.plant, link2, base, leg.leg)
            for leg in plan.legs}


#: Pelvis block drawn above the hip on the gait device [m] (visual only).
PELVIS_HEIGHT = 0.2


def _fmt(*values: float) -> str:
    return " ".join(f"{v + 0.0:.12g}" for v in values)  # + 0.0: no "-0"


def _sub(parent: ET.Element, tag: str, **attrib: str) -> ET.Element:
    return ET.SubElement(parent, tag, attrib)


def _cylinder_link(robot: ET.Element, name: str, length: float, mass: float,
                   com: tuple[float, float], inertia: float, rgba: str) -> None:
    """A link along its local −z of ``length``; ``com`` is (x, z) in its frame."""
    link = _sub(robot, "link", name=name)
    inertial = _sub(link, "inertial")
    _sub(inertial, "origin", xyz=_fmt(com[0], 0.0, com[1]), rpy="0 0 0")
    _sub(inertial, "mass", value=_fmt(mass))
    # The model only knows the sagittal inertia (about the joint axis, URDF y); the other
    # two are a thin rod's, so the tensor stays physical (triangle inequality holds).
    _sub(inertial, "inertia", ixx=_fmt(inertia), iyy=_fmt(inertia),
         izz=_fmt(max(inertia * 1e-2, 1e-6)), ixy="0", ixz="0", iyz="0")
    for tag in ("visual", "collision"):
        el = _sub(link, tag)
        _sub(el, "origin", xyz=_fmt(0.0, 0.0, -length / 2.0), rpy="0 0 0")
        geometry = _sub(el, "geometry")
        _sub(geometry, "cylinder", radius=_fmt(LINK_RADIUS), length=_fmt(length))
        if tag == "visual":
            material = _sub(el, "material", name=f"{name}_material")
            _sub(material, "color", rgba=rgba)


def leg_urdf(geometry: LegGeometry) -> str:
    """The URDF (XML text) of one exoskeleton-with-leg.

    Links: ``base`` (thigh or pelvis, fixed), link 1 and link 2 named after the device's
    link adjustments; revolute joints named after the device's joints, limits = the
    device's ROM in model coordinates, effort = the actuator's torque limit.
    """
    p = geometry.plant
    device = geometry.device
    robot = ET.Element("robot", name=f"{device.name}_{geometry.leg}")
    bp = p.base_pitch
    # Base axis direction u(bp) = (sin bp, −cos bp) in (x, z).
    ux, uz = math.sin(bp), -math.cos(bp)
    # world (the floor) → base, fixed at joint 1 (the knee on the knee–ankle device, the
    # hip on the gait one), joint1_height above the floor.
    _sub(robot, "link", name="world")
    fixed = _sub(robot, "joint", name="world_to_base", type="fixed")
    _sub(fixed, "parent", link="world")
    _sub(fixed, "child", link="base")
    _sub(fixed, "origin", xyz=_fmt(0.0, 0.0, geometry.joint1_height), rpy="0 0 0")
    base = _sub(robot, "link", name="base")
    _sub(_sub(base, "inertial"), "mass", value="1")
    visual = _sub(base, "visual")
    if device.name == gait_hip_knee.NAME:
        # The pelvis: a block above the hip.
        _sub(visual, "origin", xyz=_fmt(0.0, 0.0, geometry.base_length / 2.0), rpy="0 0 0")
        _sub(_sub(visual, "geometry"), "box", size=_fmt(0.12, 0.08, geometry.base_length))
    else:
        # The thigh: from the knee back along the base axis to the hip. A cylinder's axis is
        # its local z; a pitch of π − bp about y turns z onto u(bp).
        _sub(visual, "origin",
             xyz=_fmt(-geometry.base_length * ux / 2.0, 0.0, -geometry.base_length * uz / 2.0),
             rpy=_fmt(0.0, math.pi - bp, 0.0))
        _sub(_sub(visual, "geometry"), "cylinder", radius=_fmt(LINK_RADIUS * 1.6),
             length=_fmt(geometry.base_length))
    material = _sub(visual, "material", name="base_material")
    _sub(material, "color", rgba="0.55 0.55 0.6 1")
    names = geometry.link_names
    l1, l2 = geometry.link_lengths
    _cylinder_link(robot, names[0], l1, p.m1, (0.0, -p.lc1), p.I1, "0.16 0.38 0.75 1")
    # Link 2's centre of mass lies at α from its axis (two_link's r2: lc2·u(φ1 + q2 + α)).
    _cylinder_link(robot, names[1], l2, p.m2, (p.lc2 * math.sin(p.alpha),
                                                -p.lc2 * math.cos(p.alpha)),
                   p.I2, "0.85 0.45 0.1 1")
    parents = ("base", names[0])
    # Joint 1 is rotated so its −z is the base axis: a pitch of −bp about y takes −z to
    # (sin bp, 0, −cos bp) = u(bp); joint 2 sits at link 1's end.
    origins = ("0 0 0", _fmt(0.0, 0.0, -l1))
    rpys = (_fmt(0.0, -bp, 0.0), "0 0 0")
    for i, joint in enumerate(device.joints):
        lo, hi = joint.model_rom()
        el = _sub(robot, "joint", name=joint.name, type="revolute")
        _sub(el, "parent", link=parents[i])
        _sub(el, "child", link=names[i])
        _sub(el, "origin", xyz=origins[i], rpy=rpys[i])
        _sub(el, "axis", xyz="0 -1 0")
        _sub(el, "limit", lower=_fmt(lo), upper=_fmt(hi), effort=_fmt(joint.torque_limit),
             velocity=_fmt(JOINT_SPEED_LIMIT))
    ET.indent(robot)
    return ET.tostring(robot, encoding="unicode")


def session_urdfs(config: SessionConfig) -> dict[str, str]:
    """The URDF of each leg the session drives, by leg ("left", "right")."""
    return {leg: leg_urdf(g) for leg, g in session_geometries(config).items()}


__all__ = ["LegGeometry", "leg_urdf", "session_geometries", "session_link_lengths",
           "session_urdfs"]
