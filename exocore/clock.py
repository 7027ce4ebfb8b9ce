"""Clocks passed into the runtime and the bridges (nothing below reads the time itself).

:class:`MonotonicClock` is the real one; :class:`ManualClock` advances only when told to,
for tests and for the ``fast`` pace, where the loop runs as fast as the computer allows and
simulated time advances by exactly one period per step.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """Monotonic time in seconds, and a way to wait."""

    def now(self) -> float: ...  # [s] monotonic, arbitrary origin

    def sleep(self, seconds: float) -> None: ...  # [s] at least this long (may overshoot)


#: [s] waits shorter than this spin instead of sleeping: the kernel's timer slack (50 µs by
#: default) makes ``time.sleep`` of an encoder's 20 µs byte gap last 60–100 µs, several times
#: over in every period of a device with eight encoders
SPIN_BELOW = 2e-4


class MonotonicClock:
    """The machine's monotonic clock (``time.perf_counter``: highest resolution, monotonic)."""

    def now(self) -> float:
        return time.perf_counter()

    def sleep(self, seconds: float) -> None:
        if seconds >= SPIN_BELOW:
            time.sleep(seconds)
        elif seconds > 0.0:
            end = time.perf_counter() + seconds
            while time.perf_counter() < end:
                pass


class ManualClock:
    """Time that moves only by :meth:`advance` or :meth:`sleep` (which returns at once)."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def sleep(self, seconds: float) -> None:
        if seconds > 0.0:
            self._t += seconds

    def advance(self, seconds: float) -> None:
        self._t += seconds
