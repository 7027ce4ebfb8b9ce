"""Knee–ankle exoskeleton of paper 000 (Alvarez Salcido et al., Algorithms 16:449, 2023).

q1 is the knee, q2 the ankle, in the paper's coordinates (§4, Fig. 8): q1 from the thigh's
longitudinal axis to the shank, counter-clockwise positive, so knee flexion is negative
(the printed ACL knee series runs −90.7°…−2.0°); q2 from the extension of the shank's axis
to link 2. Mapping to what the therapist sees:

* knee flexion θ_k = −q1, device ROM 0–110° (Table 1);
* ankle θ_a = q2, device ROM 0–65° (Table 1): the device's ankle zero *is* the paper's
  "extension of the axis through link 1", so the scale is the paper's own and the printed
  ankle routine (…+54°) lands inside it.

Posture: eq. (3) as printed holds for a thigh along gravity (base pitch 0). The seated ACL
routine has the thigh horizontal (base pitch +90°: the thigh points forward), where a
hanging shank (q1 = −90°) with a hanging foot needs no holding torque. Paper 000's §6.1
simulation used eq. (3) as printed, so ``--paper-conditions`` keeps base pitch 0; our
clinical sessions use the seated posture.

Actuators: knee FHA-14C-100 harmonic drive, ~20 N·m (§3.1.2); ankle Dynamixel MX-106T at
5.6 N·m, the figure the paper uses (its stall torque is 8.4 N·m at 12 V; 5.6 N·m leaves the
servo thermal and voltage headroom, so it is our limit too).
"""

from __future__ import annotations

import math

from exocore.models.device import DeviceSpec, JointSpec, LinkRange, deg
from exocore.models.two_link import TwoLinkParams

NAME = "knee_ankle"

DEVICE = DeviceSpec(
    name=NAME,
    joints=(
        JointSpec("knee", sign=-1.0, offset=0.0, rom_min=deg(0.0), rom_max=deg(110.0),
                  torque_limit=20.0, actuator="Harmonic Drive FHA-14C-100 + AMT203 encoder"),
        JointSpec("ankle", sign=1.0, offset=0.0, rom_min=deg(0.0), rom_max=deg(65.0),
                  torque_limit=5.6, actuator="Dynamixel MX-106T"),
    ),
    # Table 2 prints the calf's maximum and minimum swapped (40 / 48 cm); the text (§3.1)
    # says the smallest adjustment is 40 cm and the largest 48 cm.
    links=(LinkRange("calf", 0.40, 0.48), LinkRange("foot", 0.17, 0.27)),
)

SEATED_BASE_PITCH = math.pi / 2  # [rad] thigh horizontal, pointing forward
PAPER_BASE_PITCH = 0.0  # [rad] eq. (3) as printed: thigh along gravity

#: Table 3 of paper 000: the exoskeleton "including the patient's lower limb" (§4). Its l1
#: (0.38 m) lies below the calf adjustment range (0.40–0.48 m); it is the paper's value and
#: is kept for reproducing the paper, not used for patients.
PAPER_PARAMS = TwoLinkParams(
    m1=0.25, m2=0.793, l1=0.38, lc1=0.193, lc2=0.09, I1=0.22, I2=0.32,
    alpha=math.radians(9.6), base_pitch=PAPER_BASE_PITCH,
)
