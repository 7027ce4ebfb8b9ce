"""Interaction-torque references for the hybrid position–force controller (paper 002, §2, §3.4).

A force reference gives, per joint, the interaction torque F*(t) [N·m] (human on exoskeleton,
model coordinates) and its rate Ḟ*(t) [N·m/s]; :func:`aux_reference` packs both into the
(N, ``N_AUX``) array :func:`exocore.simulator.simulate` takes as ``aux_reference`` (slots
``AUX_FORCE_REF`` and ``AUX_FORCE_REF_RATE``; the measured torque, slot ``AUX_FORCE``, is the
plant's or the bridge's business and is left at zero here).

Why not the paper's reference. Paper 002 tracks "the total fiber force" of the OpenSim
gait2392 muscles (its Fig. 4, a sum of muscle-force norms in newtons, not a joint torque, and
not published as numbers). We have neither the data nor a way to turn a norm of fibre forces
into a signed joint torque, so we ship two documented substitutes:

1. :class:`GaitInteractionProfile` — a smooth periodic profile over the gait cycle:

       F*_j(t) = s_j · κ · m · μ_j(p(t)) · r(t),      p = phase + 2π t / period

   * μ_j [N·m/kg] is the *shape* of the sagittal joint moment of normal level walking
     (internal moment, extensor positive, normalised by body mass), a caricature drawn
     through the knots :data:`HIP_MOMENT_KNOTS` / :data:`KNEE_MOMENT_KNOTS`. The knots follow
     the well-known textbook curves (e.g. D. A. Winter, *Biomechanics and Motor Control of
     Human Movement*, ch. 5: hip extensor moment ≈ 1 N·m/kg at loading response, flexor
     ≈ −0.75 N·m/kg in pre-swing, extensor again at terminal swing; knee extensor ≈ 0.5 N·m/kg
     at loading response, flexor in terminal stance and terminal swing). They are an
     approximation by eye, not a data set: the periodic linear interpolant through them is
     projected onto ``HARMONICS`` Fourier harmonics, so the profile is C∞ and periodic and its
     rate is analytic. 0 % of the cycle is initial contact, as in
     :class:`exocore.routines.gait.GaitTrajectory` (its p = 0 is heel strike: hip ≈ 28°
     flexed, knee ≈ 8°), so the same ``period`` and ``phase`` align the two.
   * κ (``participation``, default 0.08) is the fraction of a healthy subject's joint moment
     the user is expected to exchange with the exoskeleton through the cuffs, and m
     (``body_mass``, default 75.16 kg) is the mass of the gait2392 subject the paper uses.
     With these defaults the peaks are ≈ 5.2 N·m at the hip and ≈ 2.7 N·m at the knee: well
     inside the FHA-14C's ~20 N·m and inside the default constraint band of the hybrid
     controller (±15 N·m hip, ±12 N·m knee) with the margin it keeps.
   * s_j maps the extensor-positive moment to model coordinates
     (:mod:`exocore.models.gait_hip_knee`): q1 = hip flexion, so a hip extensor moment is
     negative (s_1 = −1); q2 = −knee flexion, so a knee extensor moment is positive (s_2 = +1).
   * r(t) ramps 0 → 1 over ``ramp_time`` with the quintic smoothstep of the gait routine, so
     the reference starts at zero with zero rate when the gait's amplitude ramps from zero.

2. :class:`TabulatedProfile` — a user's table (rows t, F1, F2; :mod:`exocore.tables` reads the
   CSV) interpolated linearly or with a shape-preserving cubic (PCHIP, C¹, never overshoots
   the data, so a table inside the constraint band stays inside). Before the first row and
   after the last the end values hold (or the table repeats, ``periodic``). The rate is
   taken by central finite differences of the interpolant, Ḟ*(t) ≈ (F*(t+h) − F*(t−h)) / 2h
   with h = ``rate_step`` (1 ms): exact for the linear interpolant inside a segment, the
   average of the two slopes within h of a knot, O(h²) for PCHIP.

Pure maths: no file I/O here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from scipy.interpolate import PchipInterpolator

from exocore.controllers.base import AUX_FORCE_REF, AUX_FORCE_REF_RATE, N_AUX
from exocore.routines.base import FourierSeries, evaluate_series, smoothstep
from exocore.validation import ConfigError, check_choice, check_range

TWO_PI = 2.0 * math.pi
HARMONICS = 6

#: (percent of the gait cycle from initial contact, sagittal hip moment [N·m/kg], extensor +).
HIP_MOMENT_KNOTS: tuple[tuple[float, float], ...] = (
    (0.0, 0.45), (6.0, 0.95), (15.0, 0.60), (30.0, 0.0), (45.0, -0.60), (52.0, -0.75),
    (60.0, -0.30), (70.0, -0.05), (80.0, 0.05), (90.0, 0.35), (100.0, 0.45),
)
#: (percent of the gait cycle, sagittal knee moment [N·m/kg], extensor +).
KNEE_MOMENT_KNOTS: tuple[tuple[float, float], ...] = (
    (0.0, -0.15), (4.0, -0.20), (13.0, 0.50), (25.0, 0.10), (40.0, -0.25), (50.0, 0.0),
    (57.0, 0.15), (65.0, 0.05), (75.0, 0.0), (88.0, -0.25), (95.0, -0.20), (100.0, -0.15),
)
#: Extensor-positive moment → model coordinates (hip flexion +, knee flexion −).
MODEL_SIGNS = (-1.0, 1.0)
GAIT2392_MASS = 75.16  # [kg] the OpenSim gait2392 subject of paper 002 §2


class ForceReference(Protocol):
    """Anything that gives [F1*, F2*, Ḟ1*, Ḟ2*] (N, 4) [N·m, N·m/s] at sample times t [s]."""

    def evaluate(self, t: np.ndarray) -> np.ndarray: ...


def moment_series(knots: tuple[tuple[float, float], ...], harmonics: int = HARMONICS,
                  samples: int = 4096) -> FourierSeries:
    """Periodic linear interpolant through ``knots`` projected onto ``harmonics`` harmonics.

    Returns a series in N·m/kg per radian of gait phase (ω = 1). The knots must start at 0 %
    and end at 100 % with equal values (one closed cycle).
    """
    pct = np.array([k[0] for k in knots], dtype=float)
    val = np.array([k[1] for k in knots], dtype=float)
    if pct[0] != 0.0 or pct[-1] != 100.0 or val[0] != val[-1] or np.any(np.diff(pct) <= 0):
        raise ConfigError("knots", "moment knots must run from 0 % to 100 % of the cycle, "
                                   "strictly increasing, with equal first and last values")
    p = np.arange(samples) * (TWO_PI / samples)
    g = np.interp(p, pct * (TWO_PI / 100.0), val)
    spectrum = np.fft.rfft(g) / samples
    return FourierSeries(
        c0=float(spectrum[0].real),
        a=tuple(2.0 * float(spectrum[k].real) for k in range(1, harmonics + 1)),
        b=tuple(-2.0 * float(spectrum[k].imag) for k in range(1, harmonics + 1)),
        omega=1.0,
    )


@dataclass(frozen=True, slots=True)
class GaitInteractionProfile:
    """Periodic interaction-torque reference over the gait cycle (see the module docstring)."""

    period: float = 6.0  # [s] one gait cycle (GaitTrajectory's default)
    phase: float = 0.0  # [rad] gait phase at t = 0 (contralateral leg: +π)
    body_mass: float = GAIT2392_MASS  # [kg]
    participation: float = 0.08  # κ [-] fraction of the healthy joint moment
    ramp_time: float = 9.0  # [s] 0 → full profile (GaitTrajectory's default); 0: no ramp
    _series: tuple[FourierSeries, FourierSeries] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_range("period", self.period, 1.0, 60.0, "s")
        check_range("phase", self.phase, -TWO_PI, TWO_PI, "rad")
        check_range("body_mass", self.body_mass, 20.0, 200.0, "kg")
        check_range("participation", self.participation, 0.0, 1.0)
        check_range("ramp_time", self.ramp_time, 0.0, 120.0, "s")
        object.__setattr__(self, "_series", (moment_series(HIP_MOMENT_KNOTS),
                                             moment_series(KNEE_MOMENT_KNOTS)))

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """[F1*, F2*, Ḟ1*, Ḟ2*] (N, 4) [N·m, N·m/s] at times t [s]."""
        t = np.asarray(t, dtype=float).reshape(-1)
        pdot = TWO_PI / self.period  # [rad/s]
        values = evaluate_series(self._series, self.phase + pdot * t)
        if self.ramp_time > 0.0:
            r, r1, _ = smoothstep(t / self.ramp_time)
            r1 = r1 / self.ramp_time
        else:
            r, r1 = np.ones_like(t), np.zeros_like(t)
        scale = self.participation * self.body_mass  # [kg]
        out = np.empty((t.size, 4))
        for j in range(2):
            mu, mu1 = values[j, 0], values[j, 1] * pdot
            k = MODEL_SIGNS[j] * scale
            out[:, j] = k * mu * r
            out[:, 2 + j] = k * (mu1 * r + mu * r1)
        return out


@dataclass(frozen=True, slots=True, eq=False)
class TabulatedProfile:
    """A tabulated interaction-torque reference (rows t [s], F1 [N·m], F2 [N·m]).

    Compared by identity (it holds arrays). Not periodic: the end values hold outside the
    table, so within h of either end the central difference sees one flat side and reports
    half the end slope — the rate steps to zero there instead of jumping.
    """

    times: np.ndarray  # [s] (M,), strictly increasing
    torques: np.ndarray  # [N·m] (M, 2)
    interpolation: Literal["linear", "pchip"] = "pchip"
    periodic: bool = False  # repeat the table with period t_last − t_first
    rate_step: float = 1e-3  # [s] h of the central difference for the rate
    _interp: list[PchipInterpolator] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = np.ascontiguousarray(self.times, dtype=float)
        f = np.ascontiguousarray(self.torques, dtype=float)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "torques", f)
        check_choice("interpolation", self.interpolation, ("linear", "pchip"))
        check_range("rate_step", self.rate_step, 1e-6, 1.0, "s")
        if t.ndim != 1 or t.size < 2:
            raise ConfigError("times", "a force table needs at least two rows")
        if f.shape != (t.size, 2):
            raise ConfigError("torques", f"torques must have shape ({t.size}, 2), got {f.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(f))):
            raise ConfigError("torques", "a force table must hold finite numbers only")
        bad = np.flatnonzero(np.diff(t) <= 0.0)
        if bad.size:
            i = int(bad[0]) + 1
            raise ConfigError("times", f"times must increase strictly: row {i + 1} "
                                       f"(t = {t[i]:g} s) does not follow row {i} "
                                       f"(t = {t[i - 1]:g} s)")
        if self.periodic and not np.allclose(f[0], f[-1], rtol=0.0, atol=1e-9):
            raise ConfigError("torques", "a periodic table must end with the values it starts "
                                         f"with: first row {f[0].tolist()}, last row "
                                         f"{f[-1].tolist()}")
        interp: list[PchipInterpolator] = []
        if self.interpolation == "pchip":
            tt, ff = t, f
            if self.periodic:
                # PCHIP is local (each slope uses the two neighbouring segments), so padding
                # the table with three wrapped rows on each side makes it C¹ across the wrap.
                T = t[-1] - t[0]
                k = min(3, t.size - 1)
                tt = np.concatenate([t[-1 - k:-1] - T, t, t[1:1 + k] + T])
                ff = np.concatenate([f[-1 - k:-1], f, f[1:1 + k]])
            interp = [PchipInterpolator(tt, ff[:, j], extrapolate=False) for j in range(2)]
        object.__setattr__(self, "_interp", interp)

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])

    def _wrap(self, t: np.ndarray) -> np.ndarray:
        t0, t1 = float(self.times[0]), float(self.times[-1])
        if self.periodic:
            return t0 + np.mod(t - t0, t1 - t0)
        return np.clip(t, t0, t1)

    def torque(self, t: np.ndarray) -> np.ndarray:
        """F*(t) (N, 2) [N·m]."""
        x = self._wrap(np.asarray(t, dtype=float).reshape(-1))
        if self.interpolation == "linear":
            return np.stack([np.interp(x, self.times, self.torques[:, j]) for j in range(2)],
                            axis=1)
        return np.stack([self._interp[j](x) for j in range(2)], axis=1)

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """[F1*, F2*, Ḟ1*, Ḟ2*] (N, 4); the rate by central differences (module docstring)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        h = self.rate_step
        out = np.empty((t.size, 4))
        out[:, 0:2] = self.torque(t)
        out[:, 2:4] = (self.torque(t + h) - self.torque(t - h)) / (2.0 * h)
        return out


def aux_reference(reference: ForceReference, t: np.ndarray) -> np.ndarray:
    """The (N, N_AUX) ``aux_reference`` of :func:`exocore.simulator.simulate` at times t.

    Slots ``AUX_FORCE_REF`` and ``AUX_FORCE_REF_RATE`` hold F* and Ḟ*; all others are zero.
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    values = np.asarray(reference.evaluate(t), dtype=float)
    if values.shape != (t.size, 4):
        raise ConfigError("reference", f"a force reference must return shape ({t.size}, 4), "
                                       f"got {values.shape}")
    out = np.zeros((t.size, N_AUX))
    out[:, AUX_FORCE_REF:AUX_FORCE_REF + 2] = values[:, 0:2]
    out[:, AUX_FORCE_REF_RATE:AUX_FORCE_REF_RATE + 2] = values[:, 2:4]
    return out
