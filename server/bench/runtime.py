"""Benchmarks of the real-time runtime: loop lateness under load, and e-stop latency.

``exoconsole bench loop``: a real-time session on the simulator bridge at 1 kHz in its own
process (pinned to the last CPU, SCHED_FIFO when the machine allows it), the recorder
draining every sample to a file in this process, and a second process spinning on the other
core. Lateness is how late each period started against its deadline k·T, measured by the
loop on the monotonic clock and read back from the recorded samples. Then the same session
again on the loop's Python path (``LoopConfig.compiled = False``: every period in Python,
the oracle supervisor), whose compute time per period is reported beside the compiled
loop's.

``exoconsole bench estop``: repeated e-stops of a running session; for each, the control
periods from the period in which the command was sent to the period in which the bridge
received the category-1 hold torque.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from exocore.runtime.channels import ESTOP_HELD, ESTOP_OFF, ESTOP_SEEN
from exocore.runtime.loop import STOP_HOLD, LoopConfig, StopConfig
from exocore.runtime.process import SessionProcess
from exocore.runtime.samples import LEG_CODES, SAMPLE_DTYPE
from exocore.runtime.session_runtime import RuntimeConfig
from exocore.runtime.states import Fault, SessionState
from exocore.session import SessionConfig


def _burn(stop: Any, cpu: int | None) -> None:  # pragma: no cover - runs in a child process
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    x = 0
    while not stop.is_set():
        for _ in range(10000):
            x += 1


def _cpus() -> tuple[int | None, int | None]:
    """(loop CPU, everything else's CPU): the last CPU for the loop, the first for the rest."""
    if not hasattr(os, "sched_getaffinity"):
        return None, None
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return None, None
    return cpus[-1], cpus[0]


def _percentiles_us(x: np.ndarray) -> dict[str, float]:
    us = x * 1e6
    return {"p50": float(np.percentile(us, 50)), "p99": float(np.percentile(us, 99)),
            "p99_9": float(np.percentile(us, 99.9)), "max": float(us.max())}


def _legs(legs: str) -> Any:
    if legs not in ("one", "both"):
        raise ValueError(f"legs {legs!r}: 'one' or 'both'")
    return "both" if legs == "both" else "right"


def _loop_session(duration: float, legs: str, compiled: bool, loop_cpu: int | None
                  ) -> tuple[np.ndarray, dict[str, Any] | None, int, int]:
    """One real-time simulator session (its loop compiled, or its Python path), every sample
    drained to a file: (the samples' timing columns, the loop's outcome, samples recorded,
    bytes recorded)."""
    session = SessionConfig(duration=duration, lead_in=2.0, lead_out=2.0, legs=_legs(legs))
    cfg = RuntimeConfig(session=session, ring_seconds=10.0, loop=LoopConfig(compiled=compiled))
    recorded = 0
    chunks: list[np.ndarray] = []
    with tempfile.TemporaryDirectory() as tmp, SessionProcess(cfg, cpu=loop_cpu) as sp:
        path = Path(tmp) / "samples.bin"
        sp.start()
        sp.send("start")
        with path.open("wb") as fh:
            def record(chunk: np.ndarray) -> None:
                nonlocal recorded
                fh.write(chunk.tobytes())
                recorded += chunk.size
                chunks.append(chunk[["period", "lateness", "compute", "state", "leg"]])

            # Until the loop ends, or latches a fault by itself (an ``overrun`` on a
            # loaded machine): a latched loop waits for an acknowledgement, so waiting for
            # its end would idle out the timeout and report no outcome at all.
            sp.pump(until=lambda: sp.state in (SessionState.FAULTED, SessionState.ESTOPPED),
                    timeout=duration + 60.0, on_samples=record)
        size = path.stat().st_size
    result = sp.result(2.0)  # the loop's outcome, once closing has ended it
    return np.concatenate(chunks), result, recorded, size


def _compute_per_period(s: np.ndarray) -> np.ndarray:
    """[s] each period's compute: from its start to its last sample's command sent (a
    bilateral period's second leg's sample counts both legs' work)."""
    periods, inverse = np.unique(s["period"], return_inverse=True)
    out = np.zeros(periods.size)
    np.maximum.at(out, inverse, s["compute"])
    return out


def bench_loop(duration: float = 60.0, load: bool = True, legs: str = "one"
               ) -> dict[str, Any]:
    """The real-time loop's lateness and compute time, compiled; then the same session on
    the loop's Python path (the oracle supervisor, every period in Python) for its compute
    time beside it."""
    loop_cpu, other_cpu = _cpus()
    ctx = multiprocessing.get_context("spawn")
    stop = ctx.Event()
    burner = ctx.Process(target=_burn, args=(stop, other_cpu), daemon=True) if load else None
    parent_affinity = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if other_cpu is not None:
        os.sched_setaffinity(0, {other_cpu})  # the recorder shares the loaded core
    try:
        if burner is not None:
            burner.start()
        s, result, recorded, size = _loop_session(duration, legs, True, loop_cpu)
        s_py, result_py, _, _ = _loop_session(duration, legs, False, loop_cpu)
    finally:
        stop.set()
        if burner is not None:
            burner.join(2.0)
            if burner.is_alive():
                burner.kill()
        if parent_affinity is not None:
            os.sched_setaffinity(0, parent_affinity)
    active = np.isin(s["state"], [SessionState.LEAD_IN.code, SessionState.RUNNING.code,
                                  SessionState.LEAD_OUT.code])
    periods = int(s["period"][-1] - s["period"][0] + 1)
    n_legs = len(set(s["leg"].tolist()))
    run_periods = int(np.unique(s["period"]).size)
    gaps = [tuple(g) for g in (result or {}).get("skips", [])]
    compute = _percentiles_us(_compute_per_period(s))
    compute_py = _percentiles_us(_compute_per_period(s_py))
    compute_target = 25.0 if n_legs == 1 else 40.0
    return {
        "benchmark": "loop",
        "what": "lateness of each 1 kHz period's start against its deadline (µs), the "
                "simulator-bridge session in its own process with the recorder writing every "
                "sample to a file and a second process loading the other core; compute time "
                "per period (µs) compiled, and on the loop's Python path in a second session",
        "legs": n_legs,
        "samples_per_period": s.size / max(run_periods, 1),
        "rate_hz": 1000.0,
        "duration_s": duration,
        "samples_recorded": recorded,
        "bytes_recorded": size,
        "periods": periods,
        "missed_deadlines": int(result["missed_deadlines"]) if result else None,
        "skipped_periods": periods - run_periods,
        "skipped_periods_outcome": (result or {}).get("skipped_periods"),
        "skip_gaps": len(gaps),
        "longest_skip_periods": max((g[1] for g in gaps), default=0),
        "lateness_us": _percentiles_us(s["lateness"]),
        "lateness_us_active": _percentiles_us(s["lateness"][active]),
        "compute_us": compute,
        "compute_us_python": compute_py,
        "compute_p50_ratio": compute_py["p50"] / compute["p50"] if compute["p50"] > 0
        else math.nan,
        "python_final_state": result_py["state"] if result_py else None,
        "python_fault": result_py["fault"] if result_py else None,
        "final_state": result["state"] if result else None,
        "fault": result["fault"] if result else None,
        "realtime_priority": bool(result["realtime_priority"]) if result else None,
        "loop_cpu": loop_cpu, "load_cpu": other_cpu if load else None,
        "target": "p99.9 lateness < 200 µs",
        "target_met": _percentiles_us(s["lateness"])["p99_9"] < 200.0,
        "compute_target": f"compute p50 ≤ {compute_target:g} µs and ≥ 4× faster than the "
                          "Python path",
        "compute_target_met": compute["p50"] <= compute_target
        and compute_py["p50"] >= 4.0 * compute["p50"],
    }


def bench_estop(trials: int = 100, legs: str = "one") -> dict[str, Any]:
    loop_cpu, _ = _cpus()
    # Quick release so trials are short; the latency measured is to the hold, not beyond.
    stop = StopConfig(still_time=0.02, release_time=0.05, brake_time=1.5)
    cfg = RuntimeConfig(session=SessionConfig(duration=600.0, lead_in=30.0, legs=_legs(legs)),
                        loop=LoopConfig(stop=stop))
    hold_periods: list[int] = []
    per_leg: dict[int, list[int]] = {}
    off_ms: list[float] = []
    skipped = 0
    not_started = 0
    faults_met: list[str] = []  # faults the loop latched by itself between trials
    with SessionProcess(cfg, cpu=loop_cpu) as sp:
        sp.start()
        for _ in range(trials):
            sp.status[ESTOP_SEEN] = -1
            sp.status[ESTOP_HELD] = -1
            sp.status[ESTOP_OFF] = -1
            if sp.state is SessionState.FAULTED:
                # The loop stopped itself (an ``overrun`` on a loaded machine, most often):
                # said in the report, acknowledged, and the trials go on — the latency
                # measured is the e-stop's, which no earlier fault changes.
                faults_met.append(sp.fault.slug)
                sp.send("acknowledge")
                _spin(sp, lambda: sp.state is SessionState.IDLE, 5.0)
            sp.send("start")
            _spin(sp, lambda: sp.state is SessionState.LEAD_IN, 5.0)
            if sp.state is not SessionState.LEAD_IN:
                # Refused (a leg still settling after the last release): not an e-stop trial.
                not_started += 1
                _spin(sp, lambda: False, 0.5)
                continue
            _spin(sp, lambda: False, 0.1)  # let it drive for a moment
            sent = time.perf_counter()
            sp.send("estop")
            samples = _spin(sp, lambda: sp.status[ESTOP_OFF] >= 0, 5.0)
            walls, periods = samples["wall"], samples["period"]
            i = int(np.searchsorted(walls, sent, side="right")) - 1
            sent_period = int(periods[max(i, 0)])
            hold_periods.append(sp.status[ESTOP_HELD] - sent_period)
            # Each leg's own hold: its first period driven by the hold law after the send.
            for code in set(samples["leg"].tolist()):
                mine = samples[(samples["leg"] == code) & (samples["period"] >= sent_period)
                               & (samples["stop_phase"] == STOP_HOLD)
                               & (samples["torque_on"] == 1)]
                if mine.size:
                    per_leg.setdefault(int(code), []).append(int(mine["period"][0])
                                                             - sent_period)
            run_periods = np.unique(periods)
            skipped += int(run_periods[-1] - run_periods[0] + 1 - run_periods.size)
            off = sp.status[ESTOP_OFF]
            j = int(np.searchsorted(periods, off))
            if j < walls.size:
                off_ms.append((walls[j] - sent) * 1e3)
            sp.send("acknowledge")
            _spin(sp, lambda: sp.state is SessionState.IDLE, 5.0)
        fault = sp.fault
    if not hold_periods:
        raise RuntimeError("no e-stop trial started" + (
            f" (faults the loop latched by itself: {', '.join(faults_met)})"
            if faults_met else ""))
    counts = {str(k): hold_periods.count(k) for k in sorted(set(hold_periods))}
    return {
        "benchmark": "estop",
        "what": "control periods from the period the e-stop command was sent in to the period "
                "the bridge received the category-1 hold torque (1 kHz, simulator bridge)",
        "trials": trials,
        "category": 1,
        "periods_to_hold": {"median": statistics.median(hold_periods), "max": max(hold_periods),
                            "min": min(hold_periods), "histogram": counts},
        "ms_to_torque_off_median": statistics.median(off_ms) if off_ms else math.nan,
        "target": "≤ 2 periods",
        "target_met": max(hold_periods) <= 2,
        "fault_after": Fault(fault).slug,
        "legs": len(per_leg),
        "periods_to_hold_per_leg": {
            {v: k for k, v in LEG_CODES.items()}[c]: {"median": statistics.median(v),
                                                       "max": max(v)}
            for c, v in sorted(per_leg.items())},
        "both_legs_same_period": (sum(a == b for a, b in zip(*per_leg.values(), strict=False))
                                  if len(per_leg) == 2 else None),
        "skipped_periods": skipped,
        "trials_not_started": not_started,
        "faults_between_trials": faults_met,
    }


def _spin(sp: SessionProcess, done: Any, timeout: float) -> np.ndarray:
    """Drain and heartbeat until ``done()`` or ``timeout``; the samples drained."""
    out = [np.empty(0, dtype=SAMPLE_DTYPE)]
    sp.pump(until=done, timeout=timeout, on_samples=out.append, period=0.002)
    return np.concatenate(out)


__all__ = ["bench_estop", "bench_loop"]
