"""Which loops run at SCHED_FIFO (exocore.runtime.process.realtime_priority_wanted): the
real-time pace only. A fast-pace loop never sleeps, so at FIFO it held its CPU (the last
one, shared by every loop) for up to 950 ms of each second and every real-time loop there
stalled."""

from __future__ import annotations

import os
import signal
import time

import pytest

from exocore.runtime.loop import LoopConfig
from exocore.runtime.process import SessionProcess, realtime_priority_wanted
from exocore.runtime.session_runtime import RuntimeConfig
from exocore.runtime.states import SessionState
from exocore.session import SessionConfig


def test_only_the_real_time_pace_asks_for_fifo() -> None:
    assert realtime_priority_wanted("realtime", True)
    assert not realtime_priority_wanted("fast", True)
    assert not realtime_priority_wanted("realtime", False)


@pytest.mark.skipif(not hasattr(os, "sched_getscheduler"), reason="Linux scheduling API")
def test_a_fast_paced_loop_runs_at_normal_priority_while_it_simulates() -> None:
    cfg = RuntimeConfig(session=SessionConfig(duration=600.0, lead_in=60.0), pace="fast",
                        loop=LoopConfig(pace="fast"))
    with SessionProcess(cfg) as sp:
        sp.start()
        sp.send("start")
        deadline = time.monotonic() + 20.0
        while sp.state is not SessionState.LEAD_IN and time.monotonic() < deadline:
            sp.drain()
            time.sleep(0.01)
        assert sp.state is SessionState.LEAD_IN and sp.pid is not None
        assert os.sched_getscheduler(sp.pid) == os.SCHED_OTHER  # while it simulates flat out
        os.kill(sp.pid, signal.SIGTERM)
        result = sp.wait(timeout=20)
    assert result is not None and result["fault"] == "terminated"
    assert result["realtime_priority"] is False
