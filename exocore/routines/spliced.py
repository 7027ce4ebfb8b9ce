"""A routine changed between two cycles: the therapist's adjustment during a session.

The best consoles let the therapist change guidance and speed mid-session (the Lokomat's
speed and guidance force). Here the gait period and amplitude, or the ACL cycle duration and
excursion, change *between cycles*: the session keeps the routine it ran up to a cycle
boundary at routine time ``at`` and runs the changed routine from there, from that routine's
own cycle ``k`` on — so the number of cycles planned stays what it was, and the cycles left
run with the new settings.

At the boundary the two are blended over ``blend`` seconds with a quintic weight
w(s) = 10s³ − 15s⁴ + 6s⁵, s = (t − at)/B, which has w = 0, ẇ = ẅ = 0 at s = 0 and w = 1,
ẇ = ẅ = 0 at s = 1:

    q(t)  = (1 − w) q_b(t) + w q_a(t'),             t' = t − at + skip
    q̇(t)  = (1 − w) q̇_b + w q̇_a + ẇ (q_a − q_b)
    q̈(t)  = (1 − w) q̈_b + w q̈_a + 2ẇ (q̇_a − q̇_b) + ẅ (q_a − q_b)

so the reference stays C² (position, speed and acceleration continuous) whatever changed.
Why a blend, not a plain switch at the boundary: the ACL knee rests at a cycle's start, but
its speed there is small, not zero, and scales with the cycle's frequency; a gait's phase
speed jumps with its period. Both would put a step into q̇_d — a kick from the controller's
feed-forward. Where both routines lie inside the effective ROM, so does the blend (a convex
combination per joint); the supervisor enforces the limits whatever the reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exocore.routines.acl import AclStraightLegExtension
from exocore.routines.base import REF_WIDTH, MappedRoutine, Routine, smoothstep
from exocore.routines.gait import GaitTrajectory
from exocore.validation import ConfigError, check_range

#: [s] the longest blend between the routine before and after a change
MAX_BLEND = 1.0


def cycle_length(routine: Routine) -> float | None:
    """[s] one cycle of ``routine`` now (the last one a change set), or None for a routine
    without cycles to change (a custom table, a force reference)."""
    if isinstance(routine, SplicedRoutine):
        return cycle_length(routine.after)
    if isinstance(routine, MappedRoutine):
        return cycle_length(routine.base)
    if isinstance(routine, AclStraightLegExtension):
        return routine.cycle_duration
    if isinstance(routine, GaitTrajectory):
        return routine.period
    base = getattr(routine, "base", None)  # a routine cut at a duration
    return cycle_length(base) if base is not None else None


def cycle_start(routine: Routine, k: int) -> float | None:
    """[s] the routine time cycle ``k`` (0-based) starts at, or None without cycles."""
    if isinstance(routine, SplicedRoutine):
        if k < routine.first_cycle:
            return cycle_start(routine.before, k)
        tail = cycle_length(routine.after)
        return None if tail is None else routine.at + (k - routine.first_cycle) * tail
    length = cycle_length(routine)
    return None if length is None else k * length


def blend_time(before: Routine, after: Routine) -> float:
    """[s] the blend between two routines: a quarter of the shorter cycle, at most
    ``MAX_BLEND`` (the ACL knee's rest at a cycle's start lasts a sixth of the cycle; a
    gait's quarter cycle is its stance's first half)."""
    lengths = [x for x in (cycle_length(before), cycle_length(after)) if x is not None]
    return min(MAX_BLEND, 0.25 * min(lengths)) if lengths else MAX_BLEND


@dataclass(frozen=True, slots=True)
class SplicedRoutine:
    """``before`` up to routine time ``at``, then ``after`` from its time ``skip`` on (its
    cycle ``first_cycle``), blended over ``blend`` seconds (see the module docstring)."""

    before: Routine
    after: Routine
    at: float  # [s] routine time of the boundary
    skip: float  # [s] the time in ``after`` that ``at`` maps to
    first_cycle: int  # cycles of ``before`` done at ``at``
    blend: float  # [s]

    def __post_init__(self) -> None:
        check_range("at", self.at, 0.0, self.before.duration, "s")
        check_range("skip", self.skip, 0.0, self.after.duration, "s")
        check_range("blend", self.blend, 0.0, MAX_BLEND, "s")
        check_range("first_cycle", self.first_cycle, 0, 10**6)
        if self.after.duration - self.skip < self.blend:
            left = self.after.duration - self.skip
            raise ConfigError("skip", f"the changed routine has {left:.2f} s left after the "
                                      f"change, less than its blend ({self.blend:.2f} s)")

    @property
    def duration(self) -> float:
        return self.at + self.after.duration - self.skip

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.empty((t.size, REF_WIDTH))
        early = t < self.at
        late = t >= self.at + self.blend
        mixed = ~(early | late)
        if early.any():
            out[early] = self.before.evaluate(t[early])
        if late.any():
            out[late] = self.after.evaluate(t[late] - self.at + self.skip)
        if mixed.any():
            tm = t[mixed]
            b = self.before.evaluate(tm)
            a = self.after.evaluate(tm - self.at + self.skip)
            w, w1, w2 = smoothstep((tm - self.at) / self.blend)
            w1, w2 = w1 / self.blend, w2 / self.blend**2
            w, w1, w2 = w[:, None], w1[:, None], w2[:, None]
            d = a - b
            out[mixed, 0:2] = b[:, 0:2] + w * d[:, 0:2]
            out[mixed, 2:4] = b[:, 2:4] + w * d[:, 2:4] + w1 * d[:, 0:2]
            out[mixed, 4:6] = (b[:, 4:6] + w * d[:, 4:6] + 2.0 * w1 * d[:, 2:4]
                               + w2 * d[:, 0:2])
        return out


def splice_at_cycle(before: Routine, after: Routine, k: int) -> SplicedRoutine:
    """``before`` for its first ``k`` cycles, then ``after`` from its own cycle ``k`` on
    (the cycles planned stay as many as ``after`` plans). Raises ConfigError naming
    ``from_cycle`` when either has no cycles, or no cycle is left after ``k``."""
    at, skip = cycle_start(before, k), cycle_start(after, k)
    if at is None or skip is None:
        raise ConfigError("from_cycle", "this routine has no cycles to change (a custom "
                                        "routine plays its table as recorded)")
    if k < 0 or at >= before.duration - 1e-9 or skip >= after.duration - 1e-9:
        count = max(1, math.ceil(after.duration / (cycle_length(after) or math.inf) - 1e-9))
        raise ConfigError("from_cycle", f"from_cycle = {k + 1}: a change applies from a cycle "
                                        f"between 1 and {count}, the routine's last")
    return SplicedRoutine(before, after, at, skip, k, blend_time(before, after))


__all__ = ["MAX_BLEND", "SplicedRoutine", "blend_time", "cycle_length", "cycle_start",
           "splice_at_cycle"]
