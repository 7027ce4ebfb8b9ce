"""The loop's health from its outcome and samples: the verdict rule (any missed deadline,
any skipped period, lateness p99 above the bound → poor), the bound as a parameter, a
bilateral recording counted per period, and an interrupted session's partial health from
the samples alone."""

from __future__ import annotations

import json

import numpy as np
import pytest

from exocore.runtime.loop import LoopOutcome
from exocore.runtime.samples import LEG_CODES, empty_samples
from exocore.runtime.states import Fault, SessionState
from exocore.service.loop_health import LATENESS_P99_BOUND, LoopHealth, loop_health
from exocore.service.runtime_session import runtime_summary
from exocore.validation import ConfigError


def _samples(n: int, lateness: np.ndarray | float = 20e-6, skip: tuple[int, int] | None = None,
             legs: tuple[str, ...] = ("right",)) -> np.ndarray:
    """``n`` periods of records (both legs per period when two), lateness [s] per period;
    ``skip`` (first, count): those period indices never ran."""
    periods = np.arange(n, dtype=np.int64)
    if skip is not None:
        first, count = skip
        periods[first:] += count
    one = empty_samples(n)
    one["period"] = periods
    one["t"] = periods * 1e-3
    one["lateness"] = lateness
    parts = []
    for leg in legs:
        part = one.copy()
        part["leg"] = LEG_CODES[leg]
        parts.append(part)
    out = np.stack(parts, axis=1).reshape(-1) if len(parts) > 1 else parts[0]
    return out


def _outcome(periods: int, missed: int = 0, skipped: int = 0,
             skips: tuple[tuple[int, int], ...] = ()) -> dict[str, object]:
    return {"state": "finished", "fault": "none", "message": "", "periods": periods,
            "missed_deadlines": missed, "refusals": [], "skipped_periods": skipped,
            "skips": [list(g) for g in skips]}


def test_a_punctual_loop_is_good_and_its_figures_are_in_microseconds() -> None:
    rng = np.random.default_rng(7)
    late = rng.uniform(10e-6, 60e-6, 5000)
    health = loop_health(_outcome(5000), _samples(5000, late))
    assert health.verdict == "good" and not health.poor and health.reasons == ()
    assert health.message() is None
    doc = health.to_dict()
    assert doc["periods_run"] == 5000 and doc["missed_deadlines"] == 0
    assert doc["lateness_p99_us"] == pytest.approx(np.percentile(late, 99) * 1e6, abs=1e-3)
    assert doc["lateness_max_us"] == pytest.approx(late.max() * 1e6, abs=1e-3)
    assert doc["lateness_p99_bound_us"] == pytest.approx(200.0)
    assert doc["partial"] is False
    json.dumps(doc, allow_nan=False)  # a JSON document as it is


def test_one_missed_deadline_is_poor_and_the_flag_says_how_late() -> None:
    late = np.full(2000, 20e-6)
    late[700] = 9.7e-3
    health = loop_health(_outcome(2000, missed=74), _samples(2000, late))
    assert health.poor and health.missed_deadlines == 74
    assert health.message() == ("Loop timing was poor: 74 missed deadlines, worst 9.7 ms "
                                "late — results may be affected")


def test_a_skipped_period_is_poor_and_periods_run_leave_the_skips_out() -> None:
    outcome = _outcome(1003, missed=1, skipped=3, skips=((500, 3),))
    health = loop_health(outcome, _samples(1000, skip=(500, 3)))
    assert health.poor and health.skipped_periods == 3 and health.skip_gaps == ((500, 3),)
    assert health.periods_run == 1000
    assert "3 skipped periods in 1 gap" in health.reasons


def test_lateness_p99_above_the_bound_is_poor_and_the_bound_is_a_parameter() -> None:
    late = np.full(1000, 20e-6)
    late[:20] = 400e-6  # 2 % of periods 0.4 ms late: p99 above 200 µs, nothing missed
    health = loop_health(_outcome(1000), _samples(1000, late))
    assert health.poor and health.missed_deadlines == 0 and health.skipped_periods == 0
    assert "1 % of periods" in health.reasons[0]
    looser = loop_health(_outcome(1000), _samples(1000, late), lateness_p99_bound=500e-6)
    assert not looser.poor and looser.lateness_p99_bound == 500e-6
    with pytest.raises(ConfigError) as refused:
        loop_health(_outcome(1000), _samples(1000, late), lateness_p99_bound=0.0)
    assert refused.value.field == "lateness_p99_bound"


def test_the_default_bound_is_the_slack_a_1khz_loop_leaves_itself() -> None:
    """200 µs: the 20 % of a 1 ms period the loop does not plan to keep busy."""
    under = np.full(1000, LATENESS_P99_BOUND * 0.95)
    over = np.full(1000, LATENESS_P99_BOUND * 1.05)
    assert not loop_health(_outcome(1000), _samples(1000, under)).poor
    assert loop_health(_outcome(1000), _samples(1000, over)).poor
    assert loop_health(_outcome(1000), _samples(1000, over)).lateness_p99_bound == \
        pytest.approx(200e-6)


def test_a_bilateral_recording_counts_each_period_once() -> None:
    samples = _samples(800, skip=(100, 5), legs=("left", "right"))
    assert samples.size == 1600
    health = loop_health(None, samples)
    assert health.periods_run == 800 and health.skipped_periods == 5
    assert health.skip_gaps == ((100, 5),)


def test_an_interrupted_session_is_partial_from_its_samples() -> None:
    good = loop_health(None, _samples(3000))
    assert good.partial and good.missed_deadlines is None and not good.poor
    assert good.to_dict()["missed_deadlines"] is None
    gap = loop_health(None, _samples(3000, skip=(1200, 40)))
    assert gap.poor and gap.partial and gap.skipped_periods == 40
    message = gap.message()
    assert message is not None and "interrupted" in message
    empty = loop_health(None, empty_samples(0))
    assert (empty.periods_run, empty.lateness_max, empty.poor) == (0, None, False)


def test_the_loops_own_outcome_type_is_read_as_its_report_is() -> None:
    outcome = LoopOutcome(SessionState.FINISHED, Fault.NONE, "", 1002, 2, (), 2, ((10, 2),))
    from_type = loop_health(outcome, _samples(1000, skip=(10, 2)))
    from_report = loop_health(_outcome(1002, 2, 2, ((10, 2),)), _samples(1000, skip=(10, 2)))
    assert from_type == from_report and from_type.poor


def test_a_health_that_contradicts_itself_is_refused() -> None:
    with pytest.raises(ConfigError) as verdict:
        LoopHealth(periods_run=1, missed_deadlines=0, skipped_periods=0, skip_gaps=(),
                   lateness_p50=0.0, lateness_p99=0.0, lateness_max=0.0,
                   lateness_p99_bound=2e-4, partial=False, verdict="poor", reasons=())
    assert verdict.value.field == "loop_health.verdict"
    with pytest.raises(ConfigError) as partial:
        LoopHealth(periods_run=1, missed_deadlines=None, skipped_periods=0, skip_gaps=(),
                   lateness_p50=0.0, lateness_p99=0.0, lateness_max=0.0,
                   lateness_p99_bound=2e-4, partial=False, verdict="good", reasons=())
    assert partial.value.field == "loop_health.partial"


def test_the_runtime_summary_carries_the_health() -> None:
    from exocore.runtime.session_runtime import RuntimeConfig

    config = RuntimeConfig()
    report = runtime_summary(config, _outcome(1000, missed=3), _samples(1000), 0, 0)
    assert report["loop_health"]["poor"] is True
    assert report["loop_health"]["missed_deadlines"] == 3
    partial = runtime_summary(config, None, _samples(1000), 0, 0)
    assert partial["loop_health"]["partial"] is True
