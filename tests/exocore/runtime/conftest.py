"""The runtime's tests' shared set-up: the configuration of a real-time session in its own
process, with the default limits."""

from __future__ import annotations

import pytest

from exocore.runtime.session_runtime import RuntimeConfig
from tests.support.runtime import realtime_session


@pytest.fixture
def realtime_config() -> RuntimeConfig:
    """A 30 s real-time session: long enough for a test to act on its loop while it runs."""
    return realtime_session(30.0)
