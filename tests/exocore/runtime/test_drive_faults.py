"""The CiA 402 drive's faults on the knee–ankle hardware bridge, against the emulated bench
in this process (the drive behind its SLCAN adapter, the AMT203 behind a serial SPI bridge,
the MX-106) with the loop in its own process: each is detected as a latched ``bridge``
fault, stops the session with a category-0 cut, and ends with the drive out of OPERATION
ENABLED and the servo's torque off."""

from __future__ import annotations

import pytest

from exocore.bridges.cia402 import objects as o
from exocore.emulators.knee_bench import BENCH_HEARTBEAT_TIMEOUT
from exocore.runtime.campaign import DRIVE_FAULTS, LOST_FRAMES_FOR, run_drive_fault


@pytest.mark.parametrize("kind", DRIVE_FAULTS)
def test_a_drive_fault_ends_with_the_drive_out_of_operation_enabled(kind: str) -> None:
    row = run_drive_fault(kind)
    assert row["crashed"] is None, row
    assert row["state"] == "faulted" and row["latched"] == "bridge", row
    assert row["stop_category"] == "0", row  # the knee's command path is in doubt
    assert row["drive_state_at_end"] != o.OPERATION_ENABLED, row
    assert row["drive_off_after_s"] is not None and row["servo_off_after_s"] is not None, row
    assert row["detected_after_s"] is not None, row
    if kind == "emcy":
        # the drive faulted itself: its torque was off before the host heard of it
        assert row["drive_state_at_end"] == o.FAULT, row
        assert row["drive_off_after_s"] <= row["detected_after_s"], row
    if kind == "lost_frames":
        # caught by the missing TPDOs while the frames were still lost
        assert row["detected_after_s"] < LOST_FRAMES_FOR, row
    if kind == "unplugged_adapter":
        # nothing reaches the drive any more: its heartbeat consumer drops the torque
        assert row["drive_off_after_s"] >= 0.5 * BENCH_HEARTBEAT_TIMEOUT, row
