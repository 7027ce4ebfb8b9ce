"""Gait training trajectories (paper 001, eq. 2a/2b), made exactly periodic.

Eq. (2a) spans about −13.5°…29.5° and is the hip; eq. (2b) spans about 7.2°…66.2° and is the
knee (the text's "q_d1 and q_d2 represent the knee and hip" has them the wrong way round).
Both are in degrees of flexion at A = 1 (the recorded healthy gait), as functions of the gait
phase p ∈ [0, 2π].

Periodicity: the printed fits use incommensurate frequencies (0.441 p, 0.086 p, …), so a
repeated cycle jumps by ~0.19° (and in slope and curvature) at the wrap. We subtract the
smallest polynomial correction that closes the jumps in value, slope and curvature,

    g(p) = f(p) − Δ₀ p/T − Δ₁ (p²/2T − p/2) − Δ₂ (p³/6T − p²/4 + T p/12),    T = 2π,

(each term closes exactly one of the three jumps and leaves the others), then project g onto
a periodic Fourier basis of ``HARMONICS`` harmonics. The result is exactly periodic and C∞;
it stays within a fraction of a degree of the printed fit (tested).

Timing: p advances with the cycle period the therapist sets, p = 2π t / period + phase; the
contralateral leg runs half a cycle behind (phase + π). The amplitude A ramps from 0 to its
target over ``ramp_time`` with a quintic smoothstep (the paper's experiment ramped 0→0.3 in
9 s), so the reference stays C².

Model coordinates (:mod:`exocore.models.gait_hip_knee`): q1 = hip flexion, q2 = −knee flexion.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from exocore.routines.base import REF_WIDTH, FourierSeries, evaluate_series, smoothstep
from exocore.validation import check_range

HARMONICS = 12
TWO_PI = 2.0 * math.pi

# (amplitude [deg], frequency [per rad of p], phase [rad]) of A·Σ amp·sin(freq·p + phase).
HIP_TERMS = ((0.702, 0.441, 4.243), (48.17, 1.0, 4.816), (1.68, 2.998, -0.02),
             (1.634, 0.361, 2.314), (17.2, 0.086, 0.241), (69.61, 1.0, 1.725),
             (6.901, 0.177, 2.0), (4.0, 2.0, -1.725))
KNEE_TERMS = ((18.45, 0.351, 6.0), (1.277, 3.989, -0.654), (4.372, 3.0, -0.026),
              (20.92, 0.342, 2.98), (44.71, 0.083, 0.366), (21.13, 1.0, -2.921),
              (16.0, 2.0, -0.95), (20.0, 0.157, 2.446))


def printed_fit(terms: tuple[tuple[float, float, float], ...],
                p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's sum of sines (A = 1, degrees) and its first two derivatives in p."""
    p = np.asarray(p, dtype=float)
    f = np.zeros_like(p)
    f1 = np.zeros_like(p)
    f2 = np.zeros_like(p)
    for amp, w, ph in terms:
        f += amp * np.sin(w * p + ph)
        f1 += amp * w * np.cos(w * p + ph)
        f2 -= amp * w * w * np.sin(w * p + ph)
    return f, f1, f2


def periodic_projection(terms: tuple[tuple[float, float, float], ...],
                        harmonics: int = HARMONICS, samples: int = 4096) -> FourierSeries:
    """Close the wrap jumps of the printed fit and project onto a periodic Fourier basis.

    Returns the series in radians of the joint angle per radian of phase.
    """
    T = TWO_PI
    ends = np.array([0.0, T])
    f, f1, f2 = printed_fit(terms, ends)
    d0, d1, d2 = f[1] - f[0], f1[1] - f1[0], f2[1] - f2[0]
    p = np.arange(samples) * (T / samples)
    g = (printed_fit(terms, p)[0] - d0 * p / T - d1 * (p * p / (2 * T) - p / 2)
         - d2 * (p**3 / (6 * T) - p * p / 4 + T * p / 12))
    spectrum = np.fft.rfft(g) / samples
    r = math.pi / 180.0
    return FourierSeries(
        c0=r * float(spectrum[0].real),
        a=tuple(r * 2.0 * float(spectrum[k].real) for k in range(1, harmonics + 1)),
        b=tuple(-r * 2.0 * float(spectrum[k].imag) for k in range(1, harmonics + 1)),
        omega=1.0,
    )


@functools.cache
def gait_series() -> tuple[FourierSeries, FourierSeries]:
    """(hip, knee) periodic series in radians of flexion per radian of phase."""
    return periodic_projection(HIP_TERMS), periodic_projection(KNEE_TERMS)


@dataclass(frozen=True, slots=True)
class GaitTrajectory:
    """Gait cycles for one leg of the hip–knee exoskeleton."""

    amplitude: float = 0.6  # A [-]; 1 = recorded healthy gait
    period: float = 6.0  # [s] one gait cycle
    cycles: int = 5
    ramp_time: float = 9.0  # [s] A ramps 0 → amplitude (0: start at full amplitude)
    phase: float = 0.0  # [rad] p at t = 0 (contralateral leg: +π)
    _series: tuple[FourierSeries, FourierSeries] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_range("amplitude", self.amplitude, 0.0, 1.0)
        check_range("period", self.period, 1.0, 60.0, "s")
        check_range("cycles", self.cycles, 1, 1000)
        check_range("ramp_time", self.ramp_time, 0.0, 120.0, "s")
        check_range("phase", self.phase, -TWO_PI, TWO_PI, "rad")
        object.__setattr__(self, "_series", gait_series())

    @property
    def duration(self) -> float:
        return self.cycles * self.period

    def amplitude_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.ramp_time <= 0.0:
            one = np.ones_like(t)
            return self.amplitude * one, 0.0 * one, 0.0 * one
        s, s1, s2 = smoothstep(t / self.ramp_time)
        k = self.amplitude
        return k * s, k * s1 / self.ramp_time, k * s2 / self.ramp_time**2

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        pdot = TWO_PI / self.period  # [rad/s]
        p = self.phase + pdot * t
        A, A1, A2 = self.amplitude_at(t)
        out = np.empty((t.size, REF_WIDTH))
        values = evaluate_series(self._series, p)
        for j, sign in enumerate((1.0, -1.0)):
            f, f1, f2 = values[j]
            out[:, j] = sign * A * f
            out[:, 2 + j] = sign * (A1 * f + A * f1 * pdot)
            out[:, 4 + j] = sign * (A2 * f + 2 * A1 * f1 * pdot + A * f2 * pdot * pdot)
        return out
