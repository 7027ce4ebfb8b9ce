"""Which loops run at SCHED_FIFO (exocore.runtime.process.realtime_priority_wanted): the
real-time pace only. A fast-pace loop never sleeps, so at FIFO it held its CPU (the last
one, shared by every loop) for up to 950 ms of each second and every real-time loop there
stalled — and which CPU a loop is pinned to (exocore.runtime.process.default_loop_cpu)."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from typing import Any

import pytest

from exocore.runtime.process import (
    FAST_PACE_WATCHDOG_TIMEOUT,
    SessionProcess,
    default_loop_cpu,
    realtime_priority_wanted,
)
from exocore.runtime.session_runtime import RuntimeConfig
from exocore.runtime.states import SessionState
from exocore.session import SessionConfig
from tests.support.runtime import FAST_PROCESS


def test_only_the_real_time_pace_asks_for_fifo() -> None:
    assert realtime_priority_wanted("realtime", True)
    assert not realtime_priority_wanted("fast", True)
    assert not realtime_priority_wanted("realtime", False)


@pytest.mark.skipif(not hasattr(os, "sched_getscheduler"), reason="Linux scheduling API")
def test_a_fast_paced_loop_runs_at_normal_priority_while_it_simulates() -> None:
    with SessionProcess(FAST_PROCESS) as sp:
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
    # at normal priority a busy machine may hold it off its CPU: the watchdog looks for a
    # dead loop, not a late period (a 0.1 s limit fired as watchdog_lost under load)
    assert sp._watchdog_timeout >= FAST_PACE_WATCHDOG_TIMEOUT
    assert SessionProcess(RuntimeConfig(session=SessionConfig(duration=10.0))
                          )._watchdog_timeout == 0.1


def _fifo_sleeper(cpu: int, ready: Any, stop: Any) -> None:  # pragma: no cover - a child
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    ready.set()
    stop.wait(30.0)


def _fifo_allowed() -> bool:
    if not hasattr(os, "sched_setscheduler") or len(os.sched_getaffinity(0)) < 2:
        return False
    ctx = multiprocessing.get_context("fork")  # a tiny child: nothing to re-import
    probe = ctx.Process(target=_probe_fifo)
    probe.start()
    probe.join(30.0)
    return probe.exitcode == 0


def _probe_fifo() -> None:  # pragma: no cover - a child
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except OSError:
        raise SystemExit(1) from None


@pytest.mark.skipif(not _fifo_allowed(), reason="needs SCHED_FIFO and two CPUs")
def test_a_loop_avoids_a_cpu_another_real_time_task_is_pinned_to() -> None:
    cpus = sorted(os.sched_getaffinity(0))
    free_before = default_loop_cpu()
    assert free_before is not None
    ctx = multiprocessing.get_context("fork")  # a tiny child: nothing to re-import
    ready, stop = ctx.Event(), ctx.Event()
    other = ctx.Process(target=_fifo_sleeper, args=(free_before, ready, stop), daemon=True)
    other.start()
    try:
        assert ready.wait(30.0)
        chosen = default_loop_cpu()
        assert chosen in cpus and chosen != free_before
    finally:
        stop.set()
        other.join(10.0)


@pytest.mark.skipif(not _fifo_allowed(), reason="needs SCHED_FIFO and two CPUs")
def test_a_real_time_loop_leaves_fifo_before_its_teardown() -> None:
    """The loop's teardown (its report, the interpreter's exit) has no deadline: at FIFO it
    held off every other session's loop on its CPU for 100–300 ms, which faulted ``stall``.
    Its report is sent after it dropped back, so the moment it arrives — the process still
    tearing down, or a zombie not yet reaped, which keeps its last policy — it is at
    SCHED_OTHER."""
    with SessionProcess(RuntimeConfig(session=SessionConfig(duration=0.5))) as sp:
        sp.start()
        sp.send("start")
        sp.pump(until=lambda: sp.result() is not None, timeout=60.0)
        result = sp.result()
        assert result is not None and result["realtime_priority"] is True, result
        assert sp.pid is not None
        assert os.sched_getscheduler(sp.pid) == os.SCHED_OTHER
