"""Session models: the exoskeleton's own links plus the patient's segments.

The papers' tables (``PAPER_PARAMS``) lump the patient's leg into the links — paper 000 says
so (§4), and both tables' inertias (0.1–0.3 kg·m²) are far too large for link masses of
0.25–0.8 kg. A session's model therefore starts from the exoskeleton's links alone and adds
the patient's segments estimated from body mass, height, sex and the measured limb lengths
with de Leva (1996), see :mod:`exocore.anthropometry`, so the leg is counted once.

Exoskeleton-only links: the tables' masses and centre-of-mass distances are taken as the
device's (they match an aluminium link and, at the ankle, an MX-106T plus foot plate); its
inertias are replaced by a slender-rod estimate m·l²/12 about the centre of mass, because the
printed ones include the leg.

Lumping (documented simplifications):
* knee–ankle link 1 = calf link + patient shank, link 2 = foot plate + patient foot; the
  patient foot's centre of mass is put on link 2's centre-of-mass ray (the paper's α) at
  half the ankle-to-second-metatarsal-head distance (Winter's foot definition), which we
  take as 0.55 × foot length;
* hip–knee link 1 = thigh link + patient thigh, link 2 = shank link + patient shank + foot,
  the foot as its own inertia at the end of the shank (the ankle is not actuated).
"""

from __future__ import annotations

from dataclasses import dataclass

from exocore.anthropometry import BodyMeasurements, lower_limb
from exocore.models import gait_hip_knee, knee_ankle
from exocore.models.two_link import TwoLinkParams

FOOT_COM_FRACTION_OF_FOOT_LENGTH = 0.5 * 0.55  # ankle → foot CoM, see module docstring


@dataclass(frozen=True, slots=True)
class LumpedMass:
    mass: float  # [kg]
    com: float  # [m] from the proximal joint, along the link's centre-of-mass ray
    inertia: float  # [kg·m²] about its own centre of mass


def combine(parts: list[LumpedMass]) -> LumpedMass:
    """Collinear parts → one rigid body (parallel-axis theorem about the combined CoM)."""
    m = sum(p.mass for p in parts)
    c = sum(p.mass * p.com for p in parts) / m
    inertia = sum(p.inertia + p.mass * (p.com - c) ** 2 for p in parts)
    return LumpedMass(m, c, inertia)


def _rod_inertia(mass: float, length: float) -> float:
    return mass * length * length / 12.0


def knee_ankle_model(body: BodyMeasurements, calf_length: float, foot_length: float,
                     base_pitch: float = knee_ankle.SEATED_BASE_PITCH) -> TwoLinkParams:
    """Patient-specific knee–ankle model (seated by default).

    ``calf_length`` and ``foot_length`` are the device's adjustments [m], which are set to
    the patient's shank and foot; they must lie inside the device's ranges (Table 2).
    """
    knee_ankle.DEVICE.links[0].check("calf_length", calf_length)
    knee_ankle.DEVICE.links[1].check("foot_length", foot_length)
    exo = knee_ankle.PAPER_PARAMS
    seg = lower_limb(_with_lengths(body, shank=calf_length, foot=foot_length))
    shank, foot = seg["shank"], seg["foot"]
    link1 = combine([
        LumpedMass(exo.m1, exo.lc1 * calf_length / exo.l1, _rod_inertia(exo.m1, calf_length)),
        LumpedMass(shank.mass, shank.com_distance, shank.inertia_com),
    ])
    link2 = combine([
        LumpedMass(exo.m2, exo.lc2, _rod_inertia(exo.m2, foot_length)),
        LumpedMass(foot.mass, FOOT_COM_FRACTION_OF_FOOT_LENGTH * foot_length, foot.inertia_com),
    ])
    return TwoLinkParams(m1=link1.mass, m2=link2.mass, l1=calf_length, lc1=link1.com,
                         lc2=link2.com, I1=link1.inertia, I2=link2.inertia, alpha=exo.alpha,
                         base_pitch=base_pitch)


def gait_model(body: BodyMeasurements, thigh_length: float, shank_length: float,
               base_pitch: float = gait_hip_knee.STANDING_BASE_PITCH) -> TwoLinkParams:
    """Patient-specific hip–knee model (standing in the lifting system by default)."""
    gait_hip_knee.DEVICE.links[0].check("thigh_length", thigh_length)
    gait_hip_knee.DEVICE.links[1].check("shank_length", shank_length)
    exo = gait_hip_knee.PAPER_PARAMS
    seg = lower_limb(_with_lengths(body, thigh=thigh_length, shank=shank_length))
    thigh, shank, foot = seg["thigh"], seg["shank"], seg["foot"]
    link1 = combine([
        LumpedMass(exo.m1, exo.lc1 * thigh_length / exo.l1, _rod_inertia(exo.m1, thigh_length)),
        LumpedMass(thigh.mass, thigh.com_distance, thigh.inertia_com),
    ])
    lc2_exo = exo.lc2 * shank_length / gait_hip_knee.PAPER_SHANK_LENGTH
    link2 = combine([
        LumpedMass(exo.m2, lc2_exo, _rod_inertia(exo.m2, shank_length)),
        LumpedMass(shank.mass, shank.com_distance, shank.inertia_com),
        LumpedMass(foot.mass, shank_length, foot.inertia_com),
    ])
    return TwoLinkParams(m1=link1.mass, m2=link2.mass, l1=thigh_length, lc1=link1.com,
                         lc2=link2.com, I1=link1.inertia, I2=link2.inertia, alpha=0.0,
                         base_pitch=base_pitch)


def _with_lengths(body: BodyMeasurements, thigh: float | None = None,
                  shank: float | None = None, foot: float | None = None) -> BodyMeasurements:
    """The patient's measurements with the device's fitted lengths where given."""
    return BodyMeasurements(
        body_mass=body.body_mass, height=body.height, sex=body.sex,
        thigh_length=thigh if thigh is not None else body.thigh_length,
        shank_length=shank if shank is not None else body.shank_length,
        foot_length=foot if foot is not None else body.foot_length,
    )


def hanging_pose_knee_ankle(params: TwoLinkParams) -> tuple[float, float]:
    """Model pose where the seated leg hangs freely: shank vertical, foot CoM below the ankle."""
    return (-params.base_pitch, -params.alpha)


__all__ = ["LumpedMass", "combine", "gait_model", "hanging_pose_knee_ankle",
           "knee_ankle_model"]
