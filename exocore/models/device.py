"""What a device is: its joints, their angle conventions, limits and link adjustment ranges.

Angle conventions are mapped here and nowhere else. The model works in the papers'
coordinates (see :mod:`exocore.models.two_link`); clinicians see anatomical angles (knee
flexion positive, hip flexion positive, the device's ankle scale). For every joint

    q_model = sign · θ_clinical + offset        [rad]

and the device ROM tables are given in clinical degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exocore.validation import ConfigError, check_range


@dataclass(frozen=True, slots=True)
class JointSpec:
    name: str  # e.g. "knee"
    sign: float  # q_model = sign·θ_clinical + offset
    offset: float  # [rad]
    rom_min: float  # [rad] device ROM, clinical angle
    rom_max: float  # [rad]
    torque_limit: float  # [N·m] actuator limit used for saturation
    actuator: str  # what drives it, for the record

    def __post_init__(self) -> None:
        if self.sign not in (1.0, -1.0):
            raise ConfigError("sign", f"{self.name}: sign must be +1 or -1, got {self.sign}")
        if not self.rom_min < self.rom_max:
            raise ConfigError("rom_min", f"{self.name}: rom_min must be below rom_max")
        check_range("torque_limit", self.torque_limit, 0.0, 500.0, "N·m")

    def to_model(self, clinical: np.ndarray | float) -> np.ndarray | float:
        return self.sign * clinical + self.offset

    def to_clinical(self, q: np.ndarray | float) -> np.ndarray | float:
        return self.sign * (q - self.offset)

    def model_rom(self, clinical_min: float | None = None,
                  clinical_max: float | None = None) -> tuple[float, float]:
        """The ROM (default: the device's) as a sorted (low, high) interval in model radians."""
        lo = self.rom_min if clinical_min is None else clinical_min
        hi = self.rom_max if clinical_max is None else clinical_max
        a, b = float(self.to_model(lo)), float(self.to_model(hi))
        return (a, b) if a <= b else (b, a)


@dataclass(frozen=True, slots=True)
class LinkRange:
    name: str  # e.g. "calf"
    minimum: float  # [m]
    maximum: float  # [m]

    def check(self, field: str, length: float) -> None:
        check_range(field, length, self.minimum, self.maximum, "m")


@dataclass(frozen=True, slots=True)
class DeviceSpec:
    name: str
    joints: tuple[JointSpec, JointSpec]
    links: tuple[LinkRange, LinkRange]

    @property
    def joint_names(self) -> tuple[str, str]:
        return (self.joints[0].name, self.joints[1].name)

    @property
    def torque_limits(self) -> np.ndarray:
        return np.array([j.torque_limit for j in self.joints])

    def to_model(self, clinical: np.ndarray) -> np.ndarray:
        """Clinical angles [rad] (..., 2) to model coordinates [rad]."""
        c = np.asarray(clinical, dtype=float)
        return np.stack([np.asarray(j.to_model(c[..., i])) for i, j in enumerate(self.joints)],
                        axis=-1)

    def to_clinical(self, q: np.ndarray) -> np.ndarray:
        """Model coordinates [rad] (..., 2) to clinical angles [rad]."""
        qq = np.asarray(q, dtype=float)
        return np.stack([np.asarray(j.to_clinical(qq[..., i])) for i, j in enumerate(self.joints)],
                        axis=-1)

    def model_rom(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = zip(*(j.model_rom() for j in self.joints), strict=True)
        return np.array(lo), np.array(hi)


def deg(x: float) -> float:
    return math.radians(x)
