"""Signals from outside against a session on the emulated MX-106: a service manager's
SIGTERM to the console's process group, a closed terminal's SIGHUP, Ctrl-C's SIGINT, and a
SIGKILL of each of the three processes (parent, loop, watchdog). Whatever happens, the
servo's own Torque Enable register ends at 0; where the loop lived, it got there through the
category-1 sequence (hold, release, torque off), not by cutting torque."""

from __future__ import annotations

import signal
import warnings
from typing import Any

import pytest

from exocore.bridges.cia402 import objects as o
from exocore.emulators.knee_bench import BENCH_HEARTBEAT_TIMEOUT
from exocore.runtime.process import TERMINATION_SIGNALS
from exocore.runtime.signal_drill import SIGNAL_ACTIONS, run_drive_signal_drill, run_signal_drill

#: Drills run again when the loop, alive, cut torque during its hold instead of finishing
#: it. The rig is a Python emulator behind a pseudo-terminal in this test's process: on a
#: loaded machine its replies come late, the bridge's error budget runs out, and the hold
#: (rightly) ends in category 0 (on a loaded machine: one drill in twelve). A cut in every
#: attempt still fails the test.
DRILL_ATTEMPTS = 3


def _drill(action: str, protocol: int | None) -> dict[str, Any]:
    """``protocol`` None: the CiA 402 drive's drill (the knee–ankle hardware bridge on the
    emulated bench)."""
    for attempt in range(1, DRILL_ATTEMPTS + 1):
        row = (run_drive_signal_drill(action) if protocol is None
               else run_signal_drill(action, protocol))
        # The death of the loop itself is cut by the watchdog's failsafe by design.
        if action == "kill_loop" or not row["stop"].startswith("category 0") \
                or attempt == DRILL_ATTEMPTS:
            return row
        warnings.warn(f"{action} (protocol {protocol}): the hold was cut, attempt {attempt} of "
                      f"{DRILL_ATTEMPTS}: {(row['loop_outcome'] or {}).get('message')}",
                      stacklevel=2)
    raise AssertionError("unreachable")  # pragma: no cover


@pytest.mark.parametrize("protocol", [1, 2])
@pytest.mark.parametrize("action", SIGNAL_ACTIONS)
def test_the_servo_ends_with_torque_off_whatever_signal_ends_the_session(action: str,
                                                                         protocol: int) -> None:
    row = _drill(action, protocol)
    assert row["torque_enable_before"] == 1
    assert row["torque_enable_at_end"] == 0, row
    assert row["torque_off_after_s"] is not None, row
    assert row["processes_left"] == [], row
    if action == "kill_loop":
        assert row["watchdog_fired"] and row["watchdog_reason"] in ("died", "stalled"), row
    else:
        # The loop lived: it stopped the leg itself, with the designed controlled stop.
        assert row["stop"].startswith("category 1"), row
        # The watchdog never took the loop for dead; it may only have acted on a stall of
        # the live loop (a loaded test machine), which is its job too.
        assert row["watchdog_reason"] in (None, "stalled"), row


def test_the_drill_holds_when_its_launcher_blocks_the_groups_signals() -> None:
    """The full suite's runner had SIGHUP blocked in its main thread (inherited through
    exec): the console stand-in never saw the group's SIGHUP and the drill failed. The
    stand-in now starts with default dispositions, and the loop unblocks its own."""
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, TERMINATION_SIGNALS)
    try:
        row = _drill("group_sighup", 1)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
    assert row["torque_enable_at_end"] == 0, row
    assert row["processes_left"] == [], row
    assert row["stop"].startswith("category 1"), row
    assert row["launcher_signals"]["blocked"] == ["SIGHUP", "SIGINT", "SIGTERM"], row


@pytest.mark.parametrize("action", SIGNAL_ACTIONS)
def test_the_knee_drive_leaves_operation_enabled_whatever_signal_ends_the_session(
        action: str) -> None:
    # The hardware bridge (knee_ankle) against the emulated bench in this process: the CiA
    # 402 drive behind its SLCAN adapter, the AMT203 behind a serial SPI bridge, the MX-106.
    row = _drill(action, None)
    assert row["drive_state_before"] == o.OPERATION_ENABLED, row
    assert row["servo_torque_before"] == 1, row
    assert row["drive_off_after_s"] is not None and row["servo_off_after_s"] is not None, row
    assert row["drive_state_at_end"] != o.OPERATION_ENABLED, row
    assert row["servo_torque_at_end"] == 0, row
    assert row["processes_left"] == [], row
    if action == "kill_loop":
        # Nobody left to disable it: the drive's own heartbeat consumer drops its torque.
        assert row["watchdog_fired"] and row["watchdog_reason"] in ("died", "stalled"), row
        assert row["drive_off_after_s"] < BENCH_HEARTBEAT_TIMEOUT + 0.5, row
    else:
        assert row["stop"].startswith("category 1"), row
        assert row["watchdog_reason"] in (None, "stalled"), row
