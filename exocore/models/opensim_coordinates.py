"""The model's joint angles as OpenSim gait2392 coordinates: names, zero and sign.

Coordinate systems (sagittal plane, seen from the patient's right):

* the papers' models (:mod:`exocore.models.two_link`): the patient faces +x, gravity is −y,
  ``q1`` is link 1's angle from the base's longitudinal axis and ``q2`` link 2's angle from
  the extension of link 1's axis, both counter-clockwise positive (paper 000 §4, Fig. 8;
  paper 001 eq. 1, Fig. 3);
* gait2392 (``Models/Gait2392_Simbody/gait2392_thelen2003muscle.osim`` of
  opensim-org/opensim-models, CoordinateSet and JointSet): x forward, y up, z to the right;
  ``hip_flexion``, ``knee_angle`` and ``ankle_angle`` rotate about the joint's +z (the
  ankle's axis is the oblique −0.105 −0.174 0.979, +z mostly; the left side's axes negate
  x and y and keep z, so the flexion sign is the same on both sides). A rotation about +z
  turns +x toward +y: counter-clockwise seen from the right, the papers' positive sense.
  At every coordinate's zero the model stands upright: femur and tibia vertical, foot flat.

Per joint, ``coordinate = sign · q_model + offset``:

* **hip** (hip–knee device, paper 001): q1 is the thigh from the pelvis's downward axis, the
  pelvis upright (base pitch 0), thigh forward positive — gait2392's ``hip_flexion``
  (thigh forward positive, zero with the femur along the upright pelvis's vertical):
  ``hip_flexion = q1``.
* **knee** (both devices): q is the shank from the thigh's axis (0 = straight, flexion
  swings the shank backward, clockwise: negative; paper 000 prints its knee series at
  −90.7°…−2.0°) — gait2392's ``knee_angle`` is the same angle (range −120°…+10°, negative
  in flexion): ``knee_angle = q``.
* **ankle** (knee–ankle device, paper 000): the device reports the ankle on the paper's own
  range-of-motion scale (Table 1: human 0–75.6°, device 0–65°). Table 1 measures every
  joint from its extension end with flexion increasing (the knee's 0° is full extension),
  and §2.1 defines the ankle's flexion as the foot–shank angle closing (Fig. 2b): dorsiflexion,
  gait2392's positive ``ankle_angle``. So the scale's 0° is the foot fully extended
  (plantarflexed), and ``ankle_angle = q2 − ANKLE_SCALE_NEUTRAL``, the scale's value at the
  foot perpendicular to the shank (gait2392's 0). gait2392 gives the ankle no anatomical
  limit (±90°); OpenSim's full-body model of Rajagopal et al. 2016
  (``Models/Rajagopal/Rajagopal2016.osim``) limits ``ankle_angle`` to −40°…+30°, so the
  scale's 0° (full plantarflexion) is −40°: ANKLE_SCALE_NEUTRAL = 40°. The device's whole
  range (0–65°) is then −40°…+25°, inside both models' ranges, and the ACL routine
  (:mod:`exocore.routines.acl`: rest 35°, extension to ~13°, flexion to ~57°) is
  −5°, −27° (plantarflexion) and +17° (dorsiflexion). Read geometrically instead — q2 from
  the shank's axis, foot perpendicular at 90° — the device could never bring the foot to
  neutral (65° would still be 25° of plantarflexion) and its 0° would be the foot in line
  with the shank, 90° of plantarflexion, which no ankle reaches. (The two-link dynamics and
  the 3D view still place link 2 geometrically from q2; this module maps only what the
  device reports.)

Legs: each leg's model is the same planar chain in its own sagittal plane (flexion the same
sign on both sides), so the left leg's angles go to the ``_l`` coordinates and the right's to
``_r`` with the same mapping.

Pure functions: radians in, gait2392 coordinates out in degrees (a ``.mot`` with
``inDegrees=yes``), or back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exocore.models import gait_hip_knee, knee_ankle
from exocore.models.device import DeviceSpec
from exocore.validation import ConfigError

#: gait2392's coordinate ranges [deg], both sides (its CoordinateSet's ``<range>``, rad:
#: hip_flexion ±2.0943951, knee_angle −2.0943951…0.17453293, ankle_angle ±1.57079633).
GAIT2392_RANGES_DEG: dict[str, tuple[float, float]] = {
    "hip_flexion": (-120.0, 120.0),
    "knee_angle": (-120.0, 10.0),
    "ankle_angle": (-90.0, 90.0),
}
#: Where gait2392 gives a coordinate no anatomical limit, the one OpenSim's full-body model of
#: Rajagopal et al. 2016 does [deg] (``Models/Rajagopal/Rajagopal2016.osim``: ankle_angle
#: −40°…+30°): an ankle past it is past what any ankle reaches, inside gait2392's ±90°.
ANATOMICAL_RANGES_DEG: dict[str, tuple[float, float]] = {"ankle_angle": (-40.0, 30.0)}
#: The knee–ankle device's ankle scale at the foot perpendicular to the shank [rad]: the
#: scale's 0° (full plantarflexion) is OpenSim's plantarflexion limit, −40° (see above).
ANKLE_SCALE_NEUTRAL = math.radians(40.0)
#: A leg's coordinate suffix.
SIDE_SUFFIX = {"left": "l", "right": "r"}


@dataclass(frozen=True, slots=True)
class Gait2392Coordinate:
    """One joint of a device as a gait2392 coordinate: ``coordinate = sign·q + offset``."""

    joint: str  # our joint name, e.g. "ankle"
    coordinate: str  # gait2392's name without the side, e.g. "ankle_angle"
    sign: float  # +1 or −1
    offset: float  # [rad]

    def __post_init__(self) -> None:
        if self.coordinate not in GAIT2392_RANGES_DEG:
            raise ConfigError("coordinate", f"{self.joint}: {self.coordinate!r} is not one of "
                              f"gait2392's {sorted(GAIT2392_RANGES_DEG)}")
        if self.sign not in (1.0, -1.0):
            raise ConfigError("sign", f"{self.joint}: sign must be +1 or -1, got {self.sign}")
        if not math.isfinite(self.offset):
            raise ConfigError("offset", f"{self.joint}: offset must be finite")

    def name(self, leg: str) -> str:
        """The coordinate's column for ``leg`` ("left" or "right"): ``ankle_angle_r``."""
        if leg not in SIDE_SUFFIX:
            raise ConfigError("leg", f"leg must be 'left' or 'right', got {leg!r}")
        return f"{self.coordinate}_{SIDE_SUFFIX[leg]}"

    def range_deg(self) -> tuple[float, float]:
        return GAIT2392_RANGES_DEG[self.coordinate]

    def degrees(self, q: np.ndarray | float) -> np.ndarray:
        """Model angle(s) [rad] → this coordinate [deg]."""
        return np.degrees(self.sign * np.asarray(q, dtype=float) + self.offset)

    def model(self, degrees: np.ndarray | float) -> np.ndarray:
        """This coordinate [deg] → the model angle(s) [rad]."""
        return (np.radians(np.asarray(degrees, dtype=float)) - self.offset) / self.sign

    def from_clinical(self, device: DeviceSpec) -> tuple[float, float]:
        """(sign, offset [deg]) of this coordinate from ``device``'s clinical angle of the
        joint, for readers that work in clinical degrees: ``coordinate = sign·θ + offset``."""
        spec = next(j for j in device.joints if j.name == self.joint)
        # q = s·θ + o, so coordinate = sign·s·θ + (sign·o + offset).
        return self.sign * spec.sign, math.degrees(self.sign * spec.offset + self.offset)


#: Each device's joints (in the device's order) as gait2392 coordinates.
DEVICE_COORDINATES: dict[str, tuple[Gait2392Coordinate, Gait2392Coordinate]] = {
    knee_ankle.NAME: (Gait2392Coordinate("knee", "knee_angle", 1.0, 0.0),
                      Gait2392Coordinate("ankle", "ankle_angle", 1.0, -ANKLE_SCALE_NEUTRAL)),
    gait_hip_knee.NAME: (Gait2392Coordinate("hip", "hip_flexion", 1.0, 0.0),
                         Gait2392Coordinate("knee", "knee_angle", 1.0, 0.0)),
}


def device_coordinates(device: DeviceSpec) -> tuple[Gait2392Coordinate, Gait2392Coordinate]:
    """``device``'s joints as gait2392 coordinates, checked against its joint names."""
    if device.name not in DEVICE_COORDINATES:
        raise ConfigError("device", f"no gait2392 mapping for device {device.name!r} "
                          f"(known: {sorted(DEVICE_COORDINATES)})")
    coords = DEVICE_COORDINATES[device.name]
    if tuple(c.joint for c in coords) != device.joint_names:
        raise ConfigError("device", f"{device.name}: joints {device.joint_names} do not "
                          f"match the mapping's {tuple(c.joint for c in coords)}")
    return coords


def coordinate_names(device: DeviceSpec, leg: str) -> tuple[str, str]:
    """The gait2392 columns of one leg of ``device``: ``("knee_angle_r", "ankle_angle_r")``."""
    a, b = device_coordinates(device)
    return a.name(leg), b.name(leg)


def gait2392_degrees(device: DeviceSpec, q: np.ndarray) -> np.ndarray:
    """Model joint angles [rad], shape (..., 2) in the device's joint order, → gait2392
    coordinates [deg], same shape and order."""
    qq = np.asarray(q, dtype=float)
    if qq.shape[-1:] != (2,):
        raise ConfigError("q", f"joint angles must have a last axis of 2, got {qq.shape}")
    a, b = device_coordinates(device)
    return np.stack([a.degrees(qq[..., 0]), b.degrees(qq[..., 1])], axis=-1)


def model_radians(device: DeviceSpec, degrees: np.ndarray) -> np.ndarray:
    """:func:`gait2392_degrees`'s inverse: gait2392 coordinates [deg] → model angles [rad]."""
    dd = np.asarray(degrees, dtype=float)
    if dd.shape[-1:] != (2,):
        raise ConfigError("degrees", f"coordinates must have a last axis of 2, got {dd.shape}")
    a, b = device_coordinates(device)
    return np.stack([a.model(dd[..., 0]), b.model(dd[..., 1])], axis=-1)


def clinical_mapping() -> dict[str, tuple[str, float, float]]:
    """Per joint name, (gait2392 coordinate, sign, offset [deg]) from the clinical angle
    (``coordinate = sign·θ_clinical + offset``), the same on every device that has the joint."""
    out: dict[str, tuple[str, float, float]] = {}
    for device in (knee_ankle.DEVICE, gait_hip_knee.DEVICE):
        for coord in device_coordinates(device):
            entry = (coord.coordinate, *coord.from_clinical(device))
            if out.setdefault(coord.joint, entry) != entry:
                raise ConfigError("joint", f"{coord.joint}: the devices map it differently "
                                  f"({out[coord.joint]} and {entry})")
    return out
