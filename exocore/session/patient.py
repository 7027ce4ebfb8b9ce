"""A patient's profile as the clinic keeps it, and what a session of each routine takes from it.

:class:`PatientProfile` is the whole profile (SI inside): body, the three limb lengths, the
measured range of motion and the torque caps per joint, and the routine parameters a
therapist sets (ACL cycle and repetitions, gait period and amplitude). A session's
:class:`~exocore.session.config.Patient` is one device's view of it
(:meth:`PatientProfile.session_patient`). The defaults are written here once: the server's
profile form and schema read them from :data:`DEFAULT_PROFILE`.

The stored document (:meth:`PatientProfile.from_document`) is the console's edge: lengths
``thigh_m``, mass ``mass_kg``, periods ``*_s`` and ROM in clinical degrees
(``rom.knee.min_deg``), read into radians here.

Decisions:

* ACL (the knee–ankle device) takes (shank, foot) as its (calf, foot) links and the knee and
  ankle ROM; gait takes (thigh, shank) and the hip and knee ROM (:data:`ROUTINE_JOINTS`,
  :data:`ROUTINE_LINKS`). The core takes the two links as a pair, so a pair of lengths with
  one side missing is taken as missing and falls back to the core's default (both from the
  height by de Leva: two lengths of one body, not one measured and one estimated).
* A joint's measured ROM always applies, also when the device's other joint has none: that
  one takes the device's own ROM. (Dropping the pair would run a gait session on the
  device's knee ROM 0–110° for a patient whose knee was measured at 5–95° while the hip was
  not: past what the patient can do, with the patient page showing 5–95°.)
* A torque cap above the actuator's is not an error of the profile (the profile does not
  know the device): the stricter of the two applies.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any, Literal

from exocore.anthropometry import BodyMeasurements
from exocore.config import check_fields, param
from exocore.session.config import ROUTINE_DEVICES
from exocore.validation import ConfigError

Joint = Literal["hip", "knee", "ankle"]
#: The joints of each routine's device, in the device's order.
ROUTINE_JOINTS: dict[str, tuple[Joint, Joint]] = {"acl": ("knee", "ankle"),
                                                  "gait": ("hip", "knee")}
#: The limb lengths that set each routine's device links, in the device's order.
ROUTINE_LINKS: dict[str, tuple[str, str]] = {"acl": ("shank", "foot"),
                                             "gait": ("thigh", "shank")}
_PAIR = tuple[float, float]
_SIDES = ("left", "right")


@dataclass(frozen=True, slots=True)
class PatientProfile:
    """A patient's profile (SI; the ROM clinical, in radians)."""

    body_mass: float = param(75.0, 20.0, 250.0, "kg", "body mass")
    height: float = param(1.75, 1.0, 2.3, "m", "body height")
    sex: Literal["male", "female"] = param("male", doc="sex (selects de Leva's segment table)")
    affected_side: Literal["left", "right", "both"] = param(
        "right", doc="the affected leg(s): a session's default legs")
    thigh: float | None = param(None, 0.2, 0.65, "m", "thigh length; null: from the height")
    shank: float | None = param(None, 0.2, 0.65, "m", "shank (calf) length; null: from the "
                                                      "height")
    foot: float | None = param(None, 0.12, 0.35, "m", "foot length; null: from the height")
    hip_rom: _PAIR | None = param(None, -math.pi, math.pi, "rad",
                                  "measured hip ROM (low, high), clinical; null: the device's")
    knee_rom: _PAIR | None = param(None, -math.pi, math.pi, "rad",
                                   "measured knee ROM (low, high), clinical; null: the device's")
    ankle_rom: _PAIR | None = param(None, -math.pi, math.pi, "rad",
                                    "measured ankle ROM (low, high), clinical; null: the "
                                    "device's")
    hip_torque_cap: float | None = param(None, 1e-6, 500.0, "N·m",
                                         "hip torque cap; null: the actuator's")
    knee_torque_cap: float | None = param(None, 1e-6, 500.0, "N·m",
                                          "knee torque cap; null: the actuator's")
    ankle_torque_cap: float | None = param(None, 1e-6, 500.0, "N·m",
                                           "ankle torque cap; null: the actuator's")
    gait_amplitude: float = param(0.6, 0.0, 1.0, "", "gait amplitude A (1: the recorded "
                                                     "healthy gait)")
    gait_period: float | None = param(None, 0.5, 30.0, "s", "gait period; null: the routine's")
    acl_cycle: float | None = param(None, 1.0, 120.0, "s", "ACL cycle; null: the routine's")
    acl_repetitions: int = param(3, 1, 1000, "", "ACL repetitions of a session by default")

    def __post_init__(self) -> None:
        check_fields(self)
        BodyMeasurements(self.body_mass, self.height, self.sex)  # validates the three
        for joint in ("hip", "knee", "ankle"):
            rom = self.rom(joint)
            if rom is not None and not rom[0] < rom[1]:
                raise ConfigError(f"{joint}_rom", f"{joint}_rom: the low end ({rom[0]:.4g} rad)"
                                                  f" must be below the high end "
                                                  f"({rom[1]:.4g} rad)")

    # -- the stored document ------------------------------------------------------------------
    @classmethod
    def from_document(cls, doc: Mapping[str, Any]) -> PatientProfile:
        """From the console's stored profile (``mass_kg``, ``height_m``, ``thigh_m``…,
        ``rom.<joint>.min_deg/max_deg``, ``torque_caps.<joint>``, ``gait_period_s``,
        ``acl_cycle_s``); the clinical-only fields (diagnosis, grade, birth year) are not the
        core's. A key that is missing or null takes the default."""
        rom = doc.get("rom") or {}
        caps = doc.get("torque_caps") or {}
        values: dict[str, Any] = {
            "body_mass": doc.get("mass_kg"), "height": doc.get("height_m"),
            "sex": doc.get("sex"), "affected_side": doc.get("affected_side"),
            "thigh": doc.get("thigh_m"), "shank": doc.get("shank_m"), "foot": doc.get("foot_m"),
            "gait_amplitude": doc.get("gait_amplitude"), "gait_period": doc.get("gait_period_s"),
            "acl_cycle": doc.get("acl_cycle_s"), "acl_repetitions": doc.get("acl_repetitions"),
        }
        for joint in ("hip", "knee", "ankle"):
            r = rom.get(joint)
            if r is not None:
                values[f"{joint}_rom"] = (math.radians(float(r["min_deg"])),
                                          math.radians(float(r["max_deg"])))
            values[f"{joint}_torque_cap"] = caps.get(joint)
        return cls(**{k: v for k, v in values.items() if v is not None})

    # -- what a session takes -----------------------------------------------------------------
    def rom(self, joint: Joint) -> _PAIR | None:
        value: _PAIR | None = getattr(self, f"{joint}_rom")
        return value

    def torque_cap_of(self, joint: Joint) -> float | None:
        value: float | None = getattr(self, f"{joint}_torque_cap")
        return value

    def one_leg(self) -> Literal["left", "right"]:
        """The leg a one-leg session runs by default: the affected one, or the right one when
        both are affected."""
        return self.affected_side if self.affected_side in _SIDES else "right"  # type: ignore[return-value]

    def session_patient(self, routine: str) -> dict[str, Any]:
        """The session's ``patient`` document (:class:`~exocore.session.config.Patient`) for
        ``routine``'s device."""
        links = [getattr(self, name) for name in ROUTINE_LINKS[routine]]
        device = ROUTINE_DEVICES[routine].joints
        measured = [self.rom(j) for j in ROUTINE_JOINTS[routine]]
        roms = [m if m is not None else (d.rom_min, d.rom_max)
                for m, d in zip(measured, device, strict=True)]
        any_rom = any(m is not None for m in measured)
        return {
            "body_mass": self.body_mass, "height": self.height, "sex": self.sex,
            "link_lengths": (links[0], links[1]) if all(v is not None for v in links) else None,
            "rom_min": (roms[0][0], roms[1][0]) if any_rom else None,
            "rom_max": (roms[0][1], roms[1][1]) if any_rom else None,
        }

    def torque_cap(self, routine: str, actuator: Sequence[float]) -> _PAIR | None:
        """The session's torque cap [N·m] per joint of ``routine``'s device: the profile's
        cap, never above the actuator's (None when the profile caps neither joint)."""
        joints = ROUTINE_JOINTS[routine]
        caps = [self.torque_cap_of(j) for j in joints]
        if all(c is None for c in caps):
            return None
        out = [float(actuator[i]) if c is None else min(float(c), float(actuator[i]))
               for i, c in enumerate(caps)]
        return (out[0], out[1])

    def repetitions(self, routine: str) -> int:
        return self.acl_repetitions if routine == "acl" else 3

    def cycle_duration(self, routine: str) -> float | None:
        """[s] the routine's cycle (ACL) or period (gait) the profile sets, or None."""
        return self.acl_cycle if routine == "acl" else self.gait_period


#: The profile's defaults, read by the server's form and schema.
DEFAULT_PROFILE = PatientProfile()
#: The profile's fields, in order.
PROFILE_FIELDS = tuple(f.name for f in fields(PatientProfile))
