"""A routine changed between cycles (exocore.routines.spliced): the same before the change,
the changed routine after its blend, C² across it, inside the ROM both lie in."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exocore.routines.acl import AclStraightLegExtension
from exocore.routines.base import REF_WIDTH, Routine
from exocore.routines.gait import GaitTrajectory
from exocore.routines.spliced import (
    MAX_BLEND,
    SplicedRoutine,
    blend_time,
    cycle_length,
    cycle_start,
    splice_at_cycle,
)
from exocore.validation import ConfigError

PAIRS = {
    "acl cycle 17.95 s -> 12 s, ankle 60 %": (
        AclStraightLegExtension(repetitions=4),
        AclStraightLegExtension(repetitions=4, cycle_duration=12.0, rom_scale=(1.0, 0.6))),
    "gait period 6 s -> 4 s, A 0.6 -> 0.4": (
        GaitTrajectory(cycles=6), GaitTrajectory(cycles=6, period=4.0, amplitude=0.4)),
    "gait right leg, period 6 s -> 8 s": (
        GaitTrajectory(cycles=5, phase=math.pi), GaitTrajectory(cycles=5, period=8.0,
                                                                phase=math.pi)),
}


@pytest.fixture(params=list(PAIRS), ids=list(PAIRS))
def pair(request: pytest.FixtureRequest) -> tuple[Routine, Routine]:
    return PAIRS[request.param]


def test_before_the_change_it_is_the_routine_that_ran_and_after_the_blend_the_new_one(
        pair: tuple[Routine, Routine]) -> None:
    before, after = pair
    k = 2
    sp = splice_at_cycle(before, after, k)
    t0, t1 = cycle_length(before), cycle_length(after)
    assert t0 is not None and t1 is not None
    assert sp.at == pytest.approx(k * t0) and sp.skip == pytest.approx(k * t1)
    t = np.linspace(0.0, sp.at, 500, endpoint=False)
    assert np.array_equal(sp.evaluate(t), before.evaluate(t))
    late = np.linspace(sp.at + sp.blend, sp.duration, 500)
    np.testing.assert_allclose(sp.evaluate(late), after.evaluate(late - sp.at + sp.skip),
                               rtol=0, atol=1e-15)
    # The cycles planned stay as many: the rest run with the new cycle's length.
    assert sp.duration == pytest.approx(k * t0 + (after.duration - k * t1))
    assert cycle_length(sp) == t1 and cycle_start(sp, k + 1) == pytest.approx(sp.at + t1)
    assert cycle_start(sp, 1) == pytest.approx(t0)


def test_the_blend_is_c2_its_speed_and_acceleration_the_derivatives_of_its_position(
        pair: tuple[Routine, Routine]) -> None:
    sp = splice_at_cycle(*pair, 2)
    h = 1e-5
    t = np.linspace(sp.at - 0.05, sp.at + sp.blend + 0.05, 301)
    f, fp, fm = sp.evaluate(t), sp.evaluate(t + h), sp.evaluate(t - h)
    np.testing.assert_allclose((fp[:, 0:2] - fm[:, 0:2]) / (2 * h), f[:, 2:4], atol=1e-6)
    np.testing.assert_allclose((fp[:, 2:4] - fm[:, 2:4]) / (2 * h), f[:, 4:6], atol=1e-4)
    # Continuous at both ends of the blend (position, speed and acceleration).
    for edge in (sp.at, sp.at + sp.blend):
        left, right = sp.evaluate(np.array([edge - 1e-9, edge + 1e-9]))
        np.testing.assert_allclose(left, right, atol=1e-6)


def test_a_blend_between_two_routines_stays_between_them(pair: tuple[Routine, Routine]
                                                         ) -> None:
    sp = splice_at_cycle(*pair, 1)
    t = np.linspace(sp.at, sp.at + sp.blend, 400)
    q = sp.evaluate(t)[:, 0:2]
    b = pair[0].evaluate(t)[:, 0:2]
    a = pair[1].evaluate(t - sp.at + sp.skip)[:, 0:2]
    assert np.all(q >= np.minimum(a, b) - 1e-12) and np.all(q <= np.maximum(a, b) + 1e-12)


def test_a_second_change_keeps_the_first_and_counts_cycles_on() -> None:
    first = splice_at_cycle(GaitTrajectory(cycles=8), GaitTrajectory(cycles=8, period=5.0),
                            2)
    second = splice_at_cycle(first, GaitTrajectory(cycles=8, period=4.0), 5)
    assert second.at == pytest.approx(2 * 6.0 + 3 * 5.0)
    assert second.duration == pytest.approx(12.0 + 15.0 + 3 * 4.0)
    t = np.linspace(0.0, second.at, 300, endpoint=False)
    assert np.array_equal(second.evaluate(t), first.evaluate(t))


def test_the_blend_is_a_quarter_of_the_shorter_cycle_at_most_a_second() -> None:
    assert blend_time(GaitTrajectory(period=2.0), GaitTrajectory(period=6.0)) == 0.5
    assert blend_time(AclStraightLegExtension(), AclStraightLegExtension()) == MAX_BLEND


@pytest.mark.parametrize("k", [-1, 3, 4])
def test_a_change_with_no_cycle_left_is_refused_naming_from_cycle(k: int) -> None:
    acl = AclStraightLegExtension(repetitions=3)
    with pytest.raises(ConfigError) as err:
        splice_at_cycle(acl, AclStraightLegExtension(repetitions=3, cycle_duration=10.0), k)
    assert err.value.field == "from_cycle" and "between 1 and 3" in str(err.value)


def test_a_routine_without_cycles_cannot_be_changed() -> None:
    class Table:
        duration = 10.0

        def evaluate(self, t: np.ndarray) -> np.ndarray:
            return np.zeros((np.asarray(t).size, REF_WIDTH))

    assert cycle_length(Table()) is None
    with pytest.raises(ConfigError, match="no cycles"):
        splice_at_cycle(Table(), AclStraightLegExtension(), 1)
    with pytest.raises(ConfigError):
        SplicedRoutine(AclStraightLegExtension(), AclStraightLegExtension(), 100.0, 0.0, 0,
                       1.0)
