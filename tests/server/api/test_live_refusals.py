"""What the server says when the loop refuses a start (server/app/services/live_sessions.py:
start_refusal_words), from the leg's sample at the moment of the start, with the loop's own
rules (exocore.runtime.loop: START_MAX_SPEED, START_TOLERANCE) and the session's own range of
motion; and the routine's progress as a therapist counts it (RoutineProgress)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exocore.models.device import DeviceSpec
from exocore.runtime.loop import START_MAX_SPEED, START_TOLERANCE, LoopParts
from exocore.runtime.samples import SAMPLE_DTYPE
from exocore.runtime.session_runtime import RuntimeConfig, build_leg_parts
from exocore.runtime.states import STATES, SessionState
from exocore.session import ROUTINE_DEVICES
from exocore.session.config import SessionConfig
from server.app.services.live_sessions import RoutineProgress, start_refusal_words


def _sample(q: tuple[float, float], qd: tuple[float, float]) -> np.ndarray:
    s = np.zeros(1, dtype=SAMPLE_DTYPE)[0]
    s["q"], s["qd"] = q, qd
    return s


def _acl() -> tuple[dict[str, LoopParts], DeviceSpec]:
    config = RuntimeConfig(session=SessionConfig(routine="acl", legs="right"))
    (parts,), _ = build_leg_parts(config)
    return {"right": parts}, ROUTINE_DEVICES["acl"]


def test_a_moving_leg_is_named_with_its_speed() -> None:
    parts, device = _acl()
    lim = parts["right"].limits
    inside = (float(lim.rom_low[0] + lim.rom_high[0]) / 2,
              float(lim.rom_low[1] + lim.rom_high[1]) / 2)
    moving = START_MAX_SPEED + 0.3
    said = start_refusal_words({"right": _sample(inside, (0.0, -moving))}, parts, device)
    assert said == (f"the right leg is moving ({moving:.2f} rad/s): wait until it is still, "
                    "then start")
    # Still and in range: the loop's other reason (homing) is named as a possibility.
    assert "homing" in start_refusal_words({"right": _sample(inside, (0.0, 0.0))}, parts, device)


def test_a_joint_out_of_its_range_is_named_in_clinical_degrees() -> None:
    parts, device = _acl()
    lim = parts["right"].limits
    past = float(lim.rom_high[0]) + START_TOLERANCE + math.radians(3.0)
    q = (past, float(lim.rom_low[1] + lim.rom_high[1]) / 2)
    said = start_refusal_words({"right": _sample(q, (0.0, 0.0))}, parts, device)
    shown = float(np.degrees(device.to_clinical(np.array(q)))[0])
    joint = device.joint_names[0]
    assert said.startswith(f"the right {joint} is at {shown:.0f}°, more than 5° outside its "
                           "range of motion ("), said
    assert said.endswith("): move the leg into range, then start")
    # Just inside the tolerance: not refused for its range.
    near = (float(lim.rom_high[0]) + START_TOLERANCE * 0.5, q[1])
    assert "range" not in start_refusal_words({"right": _sample(near, (0.0, 0.0))}, parts,
                                              device)


@pytest.mark.parametrize(("routine", "unit", "count"), [("acl", "repetition", 3),
                                                        ("gait", "cycle", 3)])
def test_progress_counts_the_routine_in_running_only(routine: str, unit: str,
                                                     count: int) -> None:
    config = RuntimeConfig(session=SessionConfig(routine=routine))
    _, plan = build_leg_parts(config)
    routine_s = plan.legs[0].trajectory.routine.duration
    progress = RoutineProgress.of(config, routine_s)
    assert (progress.unit, progress.count) == (unit, count)
    dt = config.session.dt
    running, paused = STATES.index(SessionState.RUNNING), STATES.index(SessionState.PAUSED)
    one = round(progress.cycle_s / dt)
    progress.feed(np.full(one + 10, running, dtype=np.int8), dt)
    doc = progress.document()
    assert doc["index"] == 2 and doc["left_s"] == pytest.approx(routine_s - (one + 10) * dt,
                                                                abs=1e-3)
    progress.feed(np.full(5000, paused, dtype=np.int8), dt)  # paused: nothing moves on
    assert progress.document() == doc
    progress.feed(np.full(10 * one * count, running, dtype=np.int8), dt)
    assert progress.document()["index"] == count and progress.document()["left_s"] == 0.0


def test_a_change_of_the_cycle_counts_the_cycles_the_routine_now_holds() -> None:
    """A 600 s gait routine of 6 s cycles (100), 6 s → 5 s from the 7th: the count is the
    cycles that start within the routine as changed, not the 100 planned at the start; a
    start again runs them all at 5 s."""
    progress = RoutineProgress("cycle", 100, 6.0, 600.0)
    dt = 0.001
    running = STATES.index(SessionState.RUNNING)
    progress.feed(np.full(33_000, running, dtype=np.int8), dt)  # 33 s: in cycle 6
    first = progress.next_cycle()
    assert first == 6
    progress.change(first, 5.0, 600.0)
    starts = [k for k in range(1000) if progress.cycle_starts_at(k) < progress.routine_s - 1e-9]
    assert progress.count == len(starts) == 6 + math.ceil((progress.routine_s - 36.0) / 5.0)
    assert progress.count != 100
    doc = progress.document()
    assert doc["count"] == progress.count and doc["index"] == 6  # 33 s: the 6th, 30–36 s
    progress.restart()
    assert progress.count == 120 and progress.document()["index"] == 1
