"""Hip–knee gait exoskeleton of paper 001 (Centeno-Barreda et al., Robotica, 2024).

q1 is the hip, q2 the knee (eq. 1, Fig. 3), counter-clockwise positive with the patient
facing +x and the pelvis upright (base pitch 0: the printed g(q) with sin q1 is a thigh
hanging along gravity when q1 = 0). Under that g(q) hip flexion swings the thigh forward
(q1 > 0) while knee flexion swings the shank backward (q2 < 0): hip and knee flexion turn
opposite ways, so

* hip flexion θ_h = q1, device ROM −14°…90° (Table I);
* knee flexion θ_k = −q2, device ROM 0…110° (Table I),

and gait eq. (2b), a knee flexion angle, enters the model with its sign flipped.

Eq. (1)'s printed M11/M12 mix up l_c1/l_c2 and l_2/l_c2; we use the standard two-link
Euler–Lagrange form derived in :mod:`exocore.models.two_link` (α = 0). Table I prints the
link maxima in "cm" next to metre minima; they are metres (0.43 m, 0.53 m).

Actuators: one FHA-14C-100 harmonic drive per joint, ~20 N·m.
"""

from __future__ import annotations

from exocore.models.device import DeviceSpec, JointSpec, LinkRange, deg
from exocore.models.two_link import TwoLinkParams

NAME = "gait_hip_knee"

DEVICE = DeviceSpec(
    name=NAME,
    joints=(
        JointSpec("hip", sign=1.0, offset=0.0, rom_min=deg(-14.0), rom_max=deg(90.0),
                  torque_limit=20.0, actuator="Harmonic Drive FHA-14C-100 (SEA) + AMT20"),
        JointSpec("knee", sign=-1.0, offset=0.0, rom_min=deg(0.0), rom_max=deg(110.0),
                  torque_limit=20.0, actuator="Harmonic Drive FHA-14C-100 (SEA) + AMT20"),
    ),
    links=(LinkRange("thigh", 0.33, 0.43), LinkRange("shank", 0.40, 0.53)),
)

STANDING_BASE_PITCH = 0.0  # [rad] pelvis upright (the lifting system holds the patient)

#: Table II of paper 001 (l2 = 0.458 m is the shank length; it does not enter the
#: two-link dynamics, which only need l1, lc1, lc2).
PAPER_PARAMS = TwoLinkParams(
    m1=0.5272, m2=0.6442, l1=0.33, lc1=0.0741, lc2=0.04849, I1=0.1213, I2=0.116,
    alpha=0.0, base_pitch=STANDING_BASE_PITCH,
)
PAPER_SHANK_LENGTH = 0.458  # [m]
