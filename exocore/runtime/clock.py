"""The clocks now live in :mod:`exocore.clock` (the base layer: bridges and emulators take a
clock without importing the runtime); this name is kept for existing imports."""

from exocore.clock import Clock, ManualClock, MonotonicClock

__all__ = ["Clock", "ManualClock", "MonotonicClock"]
