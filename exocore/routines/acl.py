"""Seated straight-leg extension for ACL rehabilitation (paper 000, §2.2).

Knee: the printed Fourier series, in the paper's coordinates (degrees, knee flexion
negative), w = 0.35 rad/s, so one cycle is 2π/0.35 ≈ 17.95 s:

    q_d1(t) = 1.55 [a0 + Σₖ₌₁⁸ aₖ cos(k t w) + bₖ sin(k t w)] − 100        [deg]

It spans −90.7°…−2.0°: the knee rests at ~90° of flexion, extends (3–7 s), holds nearly
straight (7–12.5 s) and returns (12.5–17.5 s).

Ankle — our substitution. The paper keeps the form

    q_d2(t) = −0.8 [a00 + Σₖ₌₁⁸ a0ₖ cos(k t w0) + b0ₖ sin(k t w0)] + 54    [deg]

but omits the coefficients. We designed them to follow the described routine: w0 = w (the
two joints share one cycle); while the knee moves the ankle rests at 35°; during the knee's
hold the ankle first extends to ~13° (6.0–9.9 s) and returns, then flexes to ~57°
(9.9–13.8 s) and returns. The target was two raised-cosine excursions of ±22° about 35°,
least-squares projected onto the printed 8-harmonic form (largest deviation from the target
0.77°), giving the coefficients below. The paper's ankle MAE (0.4477°) was measured on its
own, unpublished ankle trajectory, so ours is comparable in kind, not in figure.

The cycle duration is a parameter (w = 2π / cycle_duration); the paper's experiment speaks
of 19 s cycles but a 53 s test of three, which is 3 × 17.7 s — close to the series' own
17.95 s, which is our default. Per-joint ROM scales shrink the excursion about the rest pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from exocore.routines.base import REF_WIDTH, FourierSeries, evaluate_series
from exocore.validation import check_range

PAPER_OMEGA = 0.35  # [rad/s]
PAPER_CYCLE = 2.0 * math.pi / PAPER_OMEGA  # [s] ≈ 17.95

KNEE_A = (37.42, -30.68, -3.085, 3.041, 0.01574, -0.7442, -0.4798, 0.2446, 0.4532)
KNEE_B = (-8.15, -3.583, 2.28, 1.125, -0.1605, 0.9625, -0.2231, -0.09683)
KNEE_GAIN, KNEE_OFFSET = 1.55, -100.0  # [-], [deg]

# Our ankle design (see the module docstring); a00 first, then k = 1..8.
ANKLE_A = (23.75, -2.323, 6.231, -6.607, 2.752, 1.392, -2.588, 1.46, -0.3066)
ANKLE_B = (6.931, -8.251, 4.526, -0.7828, 0.06443, -1.003, 1.212, -0.4952)
ANKLE_GAIN, ANKLE_OFFSET = -0.8, 54.0  # [-], [deg]


def _series_deg_to_rad(coef_a: tuple[float, ...], coef_b: tuple[float, ...], gain: float,
                       offset: float, omega: float) -> FourierSeries:
    """gain·[a0 + Σ…] + offset in degrees → one FourierSeries in radians."""
    r = math.pi / 180.0
    return FourierSeries(
        c0=r * (gain * coef_a[0] + offset),
        a=tuple(r * gain * x for x in coef_a[1:]),
        b=tuple(r * gain * x for x in coef_b),
        omega=omega,
    )


@dataclass(frozen=True, slots=True)
class AclStraightLegExtension:
    """The ACL routine for one leg, model coordinates of :mod:`exocore.models.knee_ankle`."""

    repetitions: int = 3
    cycle_duration: float = PAPER_CYCLE  # [s]
    rom_scale: tuple[float, float] = (1.0, 1.0)  # knee, ankle; excursion about the rest pose
    _knee: FourierSeries = field(init=False, repr=False, compare=False)
    _ankle: FourierSeries = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_range("repetitions", self.repetitions, 1, 100)
        check_range("cycle_duration", self.cycle_duration, 8.0, 120.0, "s")
        check_range("rom_scale[0]", self.rom_scale[0], 0.1, 1.0)
        check_range("rom_scale[1]", self.rom_scale[1], 0.0, 1.0)
        w = 2.0 * math.pi / self.cycle_duration
        object.__setattr__(self, "_knee", _series_deg_to_rad(KNEE_A, KNEE_B, KNEE_GAIN,
                                                             KNEE_OFFSET, w))
        object.__setattr__(self, "_ankle", _series_deg_to_rad(ANKLE_A, ANKLE_B, ANKLE_GAIN,
                                                              ANKLE_OFFSET, w))

    @property
    def duration(self) -> float:
        return self.repetitions * self.cycle_duration

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        out = np.empty((t.size, REF_WIDTH))
        values = evaluate_series((self._knee, self._ankle), t)
        for j, series in enumerate((self._knee, self._ankle)):
            scale = self.rom_scale[j]
            f, f1, f2 = values[j]
            if scale != 1.0:
                rest = series.derivatives(np.zeros(1))[0][0]
                f = rest + scale * (f - rest)
            out[:, j], out[:, 2 + j], out[:, 4 + j] = f, scale * f1, scale * f2
        return out
