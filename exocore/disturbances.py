"""External joint torques d(t) [N·m]: the paper's, spasms, and user-defined tables.

Each disturbance is a pure, vectorised function of time; the simulator samples it at every
RK4 stage time before the loop starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from exocore.validation import ConfigError, check_range


@dataclass(frozen=True, slots=True)
class PaperDisturbance:
    """Paper 001 §5.1: d(t) = [0.72 sin(10t) sin(t), 0.55 sin(25t) cos(2t)] N·m."""

    scale: float = 1.0

    def __post_init__(self) -> None:
        check_range("scale", self.scale, 0.0, 100.0)

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return self.scale * np.stack(
            [0.72 * np.sin(10 * t) * np.sin(t), 0.55 * np.sin(25 * t) * np.cos(2 * t)], axis=1)

    def describe(self) -> dict[str, Any]:
        return {"kind": "paper", "scale": self.scale}


@dataclass(frozen=True, slots=True)
class SpasmPulses:
    """Involuntary muscle contractions: smooth (half-sine) torque pulses at given onsets.

    ``onsets`` [s], each pulse lasting ``width`` [s] with peak ``amplitude`` [N·m] per joint
    (the sign is the direction of the spasm). :meth:`random` draws onsets from a seed.
    """

    onsets: tuple[float, ...]
    width: float = 0.3  # [s]
    amplitude: tuple[float, float] = (4.0, 1.5)  # [N·m]

    def __post_init__(self) -> None:
        check_range("width", self.width, 1e-3, 10.0, "s")
        for i, a in enumerate(self.amplitude):
            check_range(f"amplitude[{i}]", a, -100.0, 100.0, "N·m")
        for i, o in enumerate(self.onsets):
            check_range(f"onsets[{i}]", o, 0.0, 1e6, "s")

    @classmethod
    def random(cls, duration: float, seed: int, rate: float = 0.1, width: float = 0.3,
               amplitude: tuple[float, float] = (4.0, 1.5)) -> SpasmPulses:
        """Poisson onsets at ``rate`` [1/s] over [1 s, duration − 1 s], seeded."""
        rng = np.random.default_rng(seed)
        n = int(rng.poisson(rate * max(duration - 2.0, 0.0)))
        onsets = np.sort(rng.uniform(1.0, max(duration - 1.0, 1.0), n))
        return cls(tuple(float(x) for x in onsets), width, amplitude)

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        shape = np.zeros_like(t)
        for onset in self.onsets:
            x = (t - onset) / self.width
            inside = (x >= 0.0) & (x <= 1.0)
            shape = shape + np.where(inside, np.sin(math.pi * np.clip(x, 0.0, 1.0)), 0.0)
        return np.stack([self.amplitude[0] * shape, self.amplitude[1] * shape], axis=1)

    def describe(self) -> dict[str, Any]:
        return {"kind": "spasm", "onsets": list(self.onsets), "width": self.width,
                "amplitude": list(self.amplitude)}


@dataclass(frozen=True, slots=True)
class TabulatedDisturbance:
    """User-defined d(t): torques at increasing times, linearly interpolated, 0 outside."""

    times: tuple[float, ...]  # [s]
    torques: tuple[tuple[float, float], ...]  # [N·m]

    def __post_init__(self) -> None:
        if len(self.times) != len(self.torques) or len(self.times) < 2:
            raise ConfigError("times", "a tabulated disturbance needs ≥ 2 times and one "
                                       "(joint 1, joint 2) torque pair per time")
        if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ConfigError("times", "disturbance times must increase strictly")
        for i, (a, b) in enumerate(self.torques):
            check_range(f"torques[{i}][0]", a, -500.0, 500.0, "N·m")
            check_range(f"torques[{i}][1]", b, -500.0, 500.0, "N·m")

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        tau = np.asarray(self.torques)
        return np.stack([np.interp(t, self.times, tau[:, j], left=0.0, right=0.0)
                         for j in range(2)], axis=1)

    def describe(self) -> dict[str, Any]:
        return {"kind": "table", "times": list(self.times),
                "torques": [list(x) for x in self.torques]}
