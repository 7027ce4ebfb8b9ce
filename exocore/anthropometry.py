"""Body-segment inertial parameters of the lower limb (thigh, shank, foot).

The estimates follow de Leva P. (1996) "Adjustments to Zatsiorsky-Seluyanov's
segment inertia parameters", J. Biomech. 29(9):1223-1230, Table 4, which gives
for each segment and sex:

* the segment mass as a percentage of body mass,
* the centre-of-mass (CM) position as a percentage of segment length, measured
  from the segment's origin (proximal) endpoint,
* the radius of gyration about the CM as a percentage of segment length,
* the mean segment length of the reference sample (mean stature 1741 mm for
  the men, 1735 mm for the women).

Segment endpoints (de Leva's landmarks; a measured length must use the same):

* thigh: hip joint centre (HJC) to knee joint centre (KJC);
* shank ("leg"): knee joint centre (KJC) to the lateral malleolus (LMAL), the
  endpoint of de Leva's main shank row, which stands in for the ankle joint;
* foot: heel (pternion, HEEL) to the tip of the longest toe (acropodion, TTIP).

When a segment length is not measured it is scaled from the reference mean
length by ``height / reference stature`` (de Leva's sample of the same sex).
Segment masses scale linearly with body mass.

Only de Leva's "sagittal" radius-of-gyration column is used: the exoskeleton
drives flexion/extension, i.e. rotation in the sagittal plane.

All quantities are SI: kg, m, kg·m².
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from numbers import Real
from types import MappingProxyType
from typing import Literal, get_args

from exocore.validation import ConfigError

__all__ = [
    "DE_LEVA_1996",
    "DE_LEVA_1996_REFERENCE_STATURE",
    "BodyMeasurements",
    "DeLevaSegmentRow",
    "SegmentInertia",
    "SegmentName",
    "Sex",
    "lower_limb",
    "segment",
]

Sex = Literal["male", "female"]
SegmentName = Literal["thigh", "shank", "foot"]

_SEXES: tuple[str, ...] = get_args(Sex)
_SEGMENT_NAMES: tuple[str, ...] = get_args(SegmentName)


@dataclass(frozen=True, slots=True)
class DeLevaSegmentRow:
    """One row of de Leva (1996) Table 4, converted from % and mm to fractions and m."""

    origin_endpoint: str  # de Leva's landmark the length and CM are measured from
    other_endpoint: str  # de Leva's landmark at the other end of the segment
    mass_fraction: float  # [-] segment mass / body mass
    com_fraction: float  # [-] CM distance from origin_endpoint / segment length
    r_sag_fraction: float  # [-] sagittal radius of gyration about the CM / segment length
    mean_length: float  # [m] mean segment length of de Leva's reference sample


# de Leva (1996) Table 4. The table prints percentages and millimetres; they are
# divided by 100 and 1000 here so that the rest of the module stays in SI.
DE_LEVA_1996: Mapping[Sex, Mapping[SegmentName, DeLevaSegmentRow]] = MappingProxyType(
    {
        "male": MappingProxyType(
            {
                "thigh": DeLevaSegmentRow("HJC", "KJC", 0.1416, 0.4095, 0.329, 0.4222),
                "shank": DeLevaSegmentRow("KJC", "LMAL", 0.0433, 0.4459, 0.255, 0.4340),
                "foot": DeLevaSegmentRow("HEEL", "TTIP", 0.0137, 0.4415, 0.257, 0.2581),
            }
        ),
        "female": MappingProxyType(
            {
                "thigh": DeLevaSegmentRow("HJC", "KJC", 0.1478, 0.3612, 0.369, 0.3685),
                "shank": DeLevaSegmentRow("KJC", "LMAL", 0.0481, 0.4416, 0.271, 0.4323),
                "foot": DeLevaSegmentRow("HEEL", "TTIP", 0.0129, 0.4014, 0.299, 0.2283),
            }
        ),
    }
)

# Mean stature of de Leva's (1996) reference samples (Table 4 caption): 1741 mm
# for the men, 1735 mm for the women. Unmeasured lengths scale by height / this.
DE_LEVA_1996_REFERENCE_STATURE: Mapping[Sex, float] = MappingProxyType(
    {"male": 1.741, "female": 1.735}  # [m]
)

# Allowed input ranges (inclusive), in SI units. They bracket adult patients
# and reject unit mistakes such as a height in cm or a mass in g.
_BODY_MASS_RANGE = (20.0, 250.0)  # [kg]
_HEIGHT_RANGE = (1.00, 2.30)  # [m]
_THIGH_LENGTH_RANGE = (0.20, 0.65)  # [m]
_SHANK_LENGTH_RANGE = (0.20, 0.65)  # [m]
_FOOT_LENGTH_RANGE = (0.12, 0.35)  # [m]


def _check_range(field: str, value: object, bounds: tuple[float, float], unit: str) -> None:
    """Raise ConfigError (a ValueError) naming ``field`` unless ``value`` is a finite number
    within ``bounds``."""
    low, high = bounds
    allowed = f"the allowed range {low:g}–{high:g} {unit}"
    # bool is a Real subclass, but True/False as a mass or length is a caller bug.
    if not isinstance(value, Real) or isinstance(value, bool):
        raise ConfigError(field, f"{field} = {value!r} is not a number; it must lie in {allowed}")
    number = float(value)
    # NaN fails every comparison, so it is refused by the isfinite test explicitly.
    if not math.isfinite(number) or not low <= number <= high:
        raise ConfigError(field, f"{field} = {number!r} {unit} is outside {allowed}")


@dataclass(frozen=True, slots=True)
class BodyMeasurements:
    """A patient's anthropometric inputs; validated on construction.

    Segment lengths are optional; each must be measured between de Leva's
    (1996) endpoints (see the module docstring). A length left as ``None`` is
    scaled from de Leva's reference mean length by stature.

    Raises:
        ConfigError (a ValueError): if any field is non-numeric, non-finite or out of range
            (the message names the field, the value and the allowed range), or
            if ``sex`` is neither ``"male"`` nor ``"female"``.
    """

    body_mass: float  # [kg] valid 20..250
    height: float  # [m] stature, valid 1.00..2.30
    sex: Sex = "male"
    thigh_length: float | None = None  # [m] hip joint centre to knee joint centre, 0.20..0.65
    shank_length: float | None = None  # [m] knee joint centre to lateral malleolus, 0.20..0.65
    foot_length: float | None = None  # [m] heel to tip of the longest toe, 0.12..0.35

    def __post_init__(self) -> None:
        _check_range("body_mass", self.body_mass, _BODY_MASS_RANGE, "kg")
        _check_range("height", self.height, _HEIGHT_RANGE, "m")
        if self.sex not in _SEXES:
            raise ConfigError("sex", f"sex = {self.sex!r} is not allowed; it must be 'male' or "
                              "'female'")
        optional_lengths = (
            ("thigh_length", self.thigh_length, _THIGH_LENGTH_RANGE),
            ("shank_length", self.shank_length, _SHANK_LENGTH_RANGE),
            ("foot_length", self.foot_length, _FOOT_LENGTH_RANGE),
        )
        for field, value, bounds in optional_lengths:
            if value is not None:
                _check_range(field, value, bounds, "m")


@dataclass(frozen=True, slots=True)
class SegmentInertia:
    """Inertial parameters of one segment, from de Leva (1996) Table 4."""

    name: str
    mass: float  # [kg]
    length: float  # [m] between de Leva's endpoints for this segment
    com_distance: float  # [m] from the proximal joint (foot: from the heel, as de Leva measures)
    inertia_com: float  # [kg·m²] sagittal moment of inertia about the CM


def segment(body: BodyMeasurements, name: SegmentName) -> SegmentInertia:
    """Estimate the inertial parameters of one lower-limb segment.

    Uses the row of de Leva (1996), J. Biomech. 29(9):1223-1230, Table 4 for
    ``body.sex`` and ``name``:

    * ``mass = mass_fraction * body_mass``;
    * ``length`` is the measured length if given, else
      ``mean_length * height / reference stature``;
    * ``com_distance = com_fraction * length``, from the proximal joint (for the
      foot, from the heel);
    * ``inertia_com = mass * (r_sag_fraction * length)**2``.

    Raises:
        ValueError: if ``name`` is not ``"thigh"``, ``"shank"`` or ``"foot"``.
    """
    if name not in _SEGMENT_NAMES:
        raise ValueError(f"segment name = {name!r} is not one of {', '.join(_SEGMENT_NAMES)}")
    row = DE_LEVA_1996[body.sex][name]
    measured = {
        "thigh": body.thigh_length,
        "shank": body.shank_length,
        "foot": body.foot_length,
    }[name]
    if measured is None:
        # de Leva gives only the sample's mean lengths; geometric similarity with
        # the reference subject is assumed, so length scales with stature.
        length = row.mean_length * body.height / DE_LEVA_1996_REFERENCE_STATURE[body.sex]
    else:
        length = float(measured)
    mass = row.mass_fraction * body.body_mass
    radius_of_gyration = row.r_sag_fraction * length  # [m]
    return SegmentInertia(
        name=name,
        mass=mass,
        length=length,
        com_distance=row.com_fraction * length,
        inertia_com=mass * radius_of_gyration**2,
    )


def lower_limb(body: BodyMeasurements) -> dict[str, SegmentInertia]:
    """Estimate thigh, shank and foot of one lower limb (de Leva 1996, Table 4).

    Returns a dict with keys ``"thigh"``, ``"shank"`` and ``"foot"``, in that
    order. Together the three masses are 19.86 % of body mass for a male and
    20.88 % for a female (sums of Table 4's mass percentages).
    """
    names: tuple[SegmentName, ...] = ("thigh", "shank", "foot")
    return {name: segment(body, name) for name in names}
