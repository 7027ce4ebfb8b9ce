"""How well a session's control loop kept its time: :class:`LoopHealth`, from the loop's
outcome and the samples it recorded (:func:`loop_health`).

A session's results (tracking error, torques, the stop's category) are only as good as the
loop that produced them: a controller tuned for period T that runs some periods late, or
skips some, has integrated with a different step and the supervisor has looked less often.
So every report and recording carries this, and a session whose loop timing was poor is
flagged where its results are shown.

Pure: no clock, no I/O; the same samples and outcome give the same health.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from exocore.runtime.loop import MAX_BUSY_FRACTION, LoopOutcome
from exocore.runtime.samples import SAMPLE_DTYPE
from exocore.validation import ConfigError

Verdict = Literal["good", "poor"]

#: [s] the default bound on the 99th percentile of lateness (how late a period started).
#: Why 200 µs: at 1 kHz the loop plans to keep at most ``MAX_BUSY_FRACTION`` (80 %) of each
#: 1 ms period busy (its step and the spin before the next deadline, see
#: :func:`exocore.runtime.loop.spin_time`); the other 20 %, 200 µs, is the slack a late
#: wake-up may eat before it eats into the step's own budget (a bilateral step takes
#: 600–800 µs). One period in a hundred starting later than that means the loop routinely
#: runs on its last margin: its next overrun is a matter of load, and the controller's
#: discrete step is no longer the T it was tuned for.
LATENESS_P99_BOUND = (1.0 - MAX_BUSY_FRACTION) * 1e-3


@dataclass(frozen=True, slots=True)
class LoopHealth:
    """The loop's timing over a session, and the verdict on it (see :func:`loop_health`).

    SI inside (lateness in seconds); :meth:`to_dict` is the JSON document, lateness in µs
    in fields that say so (``lateness_p99_us``)."""

    periods_run: int  # control periods that ran (each recorded one sample per leg)
    #: periods whose step ended after the next deadline; None: not known (the loop's own
    #: count was lost with its outcome — ``partial``)
    missed_deadlines: int | None
    skipped_periods: int  # periods whose deadline passed entirely (never run)
    #: (first skipped period index, periods skipped) per gap (the loop lists the first 100)
    skip_gaps: tuple[tuple[int, int], ...]
    lateness_p50: float | None  # [s] None: no sample recorded
    lateness_p99: float | None  # [s]
    lateness_max: float | None  # [s]
    lateness_p99_bound: float  # [s] the bound the verdict used
    #: computed from the recorded samples alone (the session was interrupted, its outcome
    #: unknown): missed deadlines unknown, skips seen as gaps in the period index
    partial: bool
    verdict: Verdict
    reasons: tuple[str, ...]  # plain words, one per broken rule (empty when good)

    def __post_init__(self) -> None:
        if self.periods_run < 0 or self.skipped_periods < 0:
            raise ConfigError("loop_health", "periods run and skipped are counts (≥ 0)")
        if self.missed_deadlines is not None and self.missed_deadlines < 0:
            raise ConfigError("loop_health.missed_deadlines", "a count (≥ 0)")
        if self.partial is (self.missed_deadlines is not None):
            raise ConfigError("loop_health.partial", "partial exactly when the missed "
                                                     "deadlines are not known")
        if not (math.isfinite(self.lateness_p99_bound) and self.lateness_p99_bound > 0):
            raise ConfigError("loop_health.lateness_p99_bound", "a positive time [s]")
        if self.verdict not in ("good", "poor") or (self.verdict == "poor") != bool(
                self.reasons):
            raise ConfigError("loop_health.verdict", "'poor' with its reasons, or 'good' "
                                                     "with none")

    @property
    def poor(self) -> bool:
        return self.verdict == "poor"

    def message(self) -> str | None:
        """The plain-words flag a report shows, or None when the timing was good:
        "Loop timing was poor: 74 missed deadlines, worst 9.7 ms late — results may be
        affected"."""
        if not self.poor:
            return None
        parts = list(self.reasons)
        if self.lateness_max is not None:
            parts.append(f"worst {self.lateness_max * 1e3:.1f} ms late")
        note = " (from the samples recorded; the session was interrupted)" \
            if self.partial else ""
        return f"Loop timing was poor: {', '.join(parts)} — results may be affected{note}"

    def to_dict(self) -> dict[str, Any]:
        """The JSON document (SI, except the fields named ``_us``: microseconds)."""
        def us(x: float | None) -> float | None:
            return None if x is None else round(x * 1e6, 3)
        return {
            "verdict": self.verdict, "poor": self.poor, "partial": self.partial,
            "reasons": list(self.reasons), "message": self.message(),
            "periods_run": self.periods_run, "missed_deadlines": self.missed_deadlines,
            "skipped_periods": self.skipped_periods,
            "skip_gaps": [list(g) for g in self.skip_gaps],
            "lateness_p50_us": us(self.lateness_p50), "lateness_p99_us": us(self.lateness_p99),
            "lateness_max_us": us(self.lateness_max),
            "lateness_p99_bound_us": us(self.lateness_p99_bound),
        }


def _one_leg(samples: np.ndarray) -> np.ndarray:
    """One leg's records: a bilateral loop records both legs per period with the same
    period index and the same lateness, so one leg stands for the loop."""
    if not samples.size:
        return samples
    first = samples["leg"][0]
    return samples[samples["leg"] == first]


def _gaps(periods: np.ndarray) -> tuple[tuple[int, int], ...]:
    """(first missing index, how many) for each gap in a run of period indices."""
    if periods.size < 2:
        return ()
    step = np.diff(periods) - 1
    at = np.flatnonzero(step > 0)
    return tuple((int(periods[i]) + 1, int(step[i])) for i in at)


def _outcome_fields(outcome: LoopOutcome | Mapping[str, Any]
                    ) -> tuple[int, int, int, tuple[tuple[int, int], ...]]:
    if isinstance(outcome, LoopOutcome):
        return (outcome.periods, outcome.missed_deadlines, outcome.skipped_periods,
                tuple((int(a), int(b)) for a, b in outcome.skips))
    skips = tuple((int(a), int(b)) for a, b in outcome.get("skips") or ())
    return (int(outcome.get("periods") or 0), int(outcome.get("missed_deadlines") or 0),
            int(outcome.get("skipped_periods") or 0), skips)


def loop_health(outcome: LoopOutcome | Mapping[str, Any] | None, samples: np.ndarray,
                lateness_p99_bound: float = LATENESS_P99_BOUND) -> LoopHealth:
    """The loop's health over a session from its outcome (the
    :class:`~exocore.runtime.loop.LoopOutcome`, or the loop process's report of it) and
    every sample it recorded (the core's records, both legs of a bilateral session).

    Verdict: **poor** when any deadline was missed, any period skipped, or the 99th
    percentile of lateness is above ``lateness_p99_bound`` [s] (default
    :data:`LATENESS_P99_BOUND`, 200 µs: the slack a 1 kHz loop leaves itself); **good**
    otherwise. Why any miss or skip at all: each one is a period the controller and the
    supervisor did not run on time (a skip: not at all), and the supervisor already
    tolerates up to ``overrun_budget`` in a row before it faults — a session that needed
    that tolerance is one whose figures a therapist should read with care.

    ``outcome`` None (an interrupted session: the loop's report never arrived) gives a
    ``partial`` health from the samples alone: skips are the gaps in the recorded period
    index, missed deadlines are unknown (a miss leaves no mark of its own in a sample).
    """
    if not (math.isfinite(lateness_p99_bound) and lateness_p99_bound > 0):
        raise ConfigError("lateness_p99_bound", f"a positive time [s]; got "
                                                f"{lateness_p99_bound!r}")
    if samples.dtype != SAMPLE_DTYPE:
        samples = samples.astype(SAMPLE_DTYPE)
    leg = _one_leg(samples)
    late = leg["lateness"][np.isfinite(leg["lateness"])]
    p50 = p99 = worst = None
    if late.size:
        p50, p99 = (float(x) for x in np.percentile(late, [50.0, 99.0]))
        worst = float(late.max())
    missed: int | None
    if outcome is None:
        gaps = _gaps(np.sort(leg["period"]))
        missed, skipped, run = None, sum(n for _, n in gaps), int(leg.size)
    else:
        periods, missed, skipped, gaps = _outcome_fields(outcome)
        run = max(0, periods - skipped)
    reasons: list[str] = []
    if missed:
        reasons.append(f"{missed} missed deadline{'s' if missed != 1 else ''}")
    if skipped:
        reasons.append(f"{skipped} skipped period{'s' if skipped != 1 else ''} in "
                       f"{len(gaps)} gap{'s' if len(gaps) != 1 else ''}")
    if p99 is not None and p99 > lateness_p99_bound:
        reasons.append(f"1 % of periods started more than {p99 * 1e3:.2f} ms late (bound "
                       f"{lateness_p99_bound * 1e3:.2f} ms)")
    return LoopHealth(periods_run=run, missed_deadlines=missed, skipped_periods=skipped,
                      skip_gaps=gaps, lateness_p50=p50, lateness_p99=p99, lateness_max=worst,
                      lateness_p99_bound=lateness_p99_bound, partial=outcome is None,
                      verdict="poor" if reasons else "good", reasons=tuple(reasons))
