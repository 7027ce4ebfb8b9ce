"""The service layer under both front ends: what the CLI and the REST API call.

A front end parses its input (flags, a JSON body), calls one of these, and formats what comes
back; nothing here prints, parses flags or knows HTTP.

* :func:`simulate` — a session document (or :class:`SessionConfig`) → :class:`Simulation`:
  the result (every sample) and its summary document; :func:`sample_arrays` names every
  recorded array for an ``.npz``;
* :class:`RuntimeSession` — a session through the real-time runtime (its own process, the
  supervisor, the bridge): :meth:`~RuntimeSession.start`, :meth:`~RuntimeSession.send` a
  command, the samples drained either by a thread-safe :meth:`~RuntimeSession.poll` or
  ``async for chunk in session.samples()`` (never blocking the caller's event loop), the
  heartbeat kept while pumping, then :meth:`~RuntimeSession.outcome` and
  :meth:`~RuntimeSession.summary`;
* :func:`bench_sim` — the simulator benchmark (real-time factor per controller).

The controller catalogue is passed in (``None``: the built-in controllers, see
:mod:`exocore.catalogue`); nothing here scans the installed plug-ins by itself.
"""

from __future__ import annotations

import asyncio
import contextlib
import statistics
import threading
import time
from collections.abc import AsyncIterator, Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from exocore.catalogue import Catalogue, builtin_catalogue
from exocore.lifecycle import STATES, Command
from exocore.runtime.process import SessionProcess
from exocore.runtime.samples import LEG_CODES, SAMPLE_DTYPE
from exocore.runtime.session_runtime import RuntimeConfig, build_parts
from exocore.session.config import SessionConfig
from exocore.session.plan import SessionPlan, build_session
from exocore.session.result import SessionResult, run_session, simulate_plan

# --- simulation -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Simulation:
    """A simulated session: the result (every sample, per leg) and its summary document."""

    result: SessionResult
    summary: dict[str, Any]


def session_config(config: SessionConfig | Mapping[str, Any],
                   catalogue: Catalogue | None = None) -> SessionConfig:
    """A session from its document (or as given), its controller resolved in ``catalogue``."""
    if isinstance(config, SessionConfig):
        config.check_catalogue(catalogue)
        return config
    return SessionConfig.from_dict(config, catalogue)


def simulate(config: SessionConfig | Mapping[str, Any],
             catalogue: Catalogue | None = None) -> Simulation:
    """Run a simulated session (refused with a ``ConfigError`` naming the field before
    anything runs)."""
    result = run_session(session_config(config, catalogue))
    return Simulation(result, result.summary())


def sample_arrays(simulation: Simulation) -> dict[str, np.ndarray]:
    """Every recorded sample per leg (``<leg>/<name>``, SI) and the summary as JSON text."""
    import json

    arrays: dict[str, np.ndarray] = {}
    for leg, r in simulation.result.results.items():
        for name in ("t", "x", "measured", "acceleration", "ref", "tau_cmd", "tau",
                     "disturbance", "internals"):
            arrays[f"{leg}/{name}"] = getattr(r, name)
        arrays[f"{leg}/internal_names"] = np.array(r.internal_names)
        arrays[f"{leg}/state_names"] = np.array(r.state_names)
        if r.interaction.size:  # only with a virtual user
            arrays[f"{leg}/interaction"] = r.interaction
            arrays[f"{leg}/interaction_measured"] = r.interaction_measured
    arrays["summary_json"] = np.array(json.dumps(simulation.summary, default=json_default))
    return arrays


def json_default(obj: Any) -> Any:
    """``json.dumps(..., default=json_default)``: numpy arrays and scalars as JSON."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# --- the runtime ------------------------------------------------------------------------------


@dataclass
class RuntimeSession:
    """One session through the real-time runtime, for a front end that is not the loop.

    ``start()`` launches the loop process (and its watchdog) and waits until it is ready;
    ``send("start")`` etc. are the therapist's commands. The samples are drained by
    :meth:`poll` (thread-safe, non-blocking; it also sends the heartbeat when one is due) or
    iterated with ``async for chunk in session.samples()``. Everything drained is also kept
    (``keep=True``) for :meth:`summary`. A context manager: leaving it closes the process
    (the loop sees its host gone and makes itself safe).
    """

    config: RuntimeConfig
    heartbeat_every: float = 0.2  # [s]
    keep: bool = True
    process_options: dict[str, Any] = field(default_factory=dict)
    _process: SessionProcess | None = field(default=None, init=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False)
    _chunks: list[np.ndarray] = field(default_factory=list, init=False)
    _last_heartbeat: float = field(default=-1e300, init=False)

    @classmethod
    def from_document(cls, doc: Mapping[str, Any], catalogue: Catalogue | None = None,
                      **kwargs: Any) -> RuntimeSession:
        """From a runtime document; refused (``ConfigError`` naming the field) before any
        process starts, including what the runtime cannot run (:func:`build_parts`)."""
        config = RuntimeConfig.from_dict(doc, catalogue)
        build_parts(config)
        return cls(config, **kwargs)

    @property
    def process(self) -> SessionProcess:
        if self._process is None:
            raise RuntimeError("the session has not been started")
        return self._process

    def start(self) -> None:
        """Launch the loop process; returns once it is ready for commands."""
        if self._process is not None:
            raise RuntimeError("the session was already started")
        self._process = SessionProcess(self.config, **self.process_options)
        self._process.start()

    def send(self, command: Command | str) -> None:
        """A therapist's command (start, pause, resume, stop, estop, acknowledge)."""
        self.process.send(command)

    def poll(self) -> np.ndarray:
        """The samples recorded since the last poll (possibly none), sending a heartbeat when
        one is due. Thread-safe and non-blocking."""
        with self._lock:
            sp = self.process
            now = time.monotonic()
            if now - self._last_heartbeat >= self.heartbeat_every and sp.alive():
                with contextlib.suppress(BrokenPipeError, OSError):
                    sp.heartbeat()  # failing only when the loop has gone (its outcome says why)
                self._last_heartbeat = now
            chunk = sp.drain()
            if self.keep and chunk.size:
                self._chunks.append(chunk)
            return chunk

    async def samples(self, period: float = 0.02) -> AsyncIterator[np.ndarray]:
        """Each non-empty chunk of samples until the loop process exits (then the rest);
        awaits between polls, so the caller's event loop keeps running."""
        while self.alive():
            chunk = self.poll()
            if chunk.size:
                yield chunk
            await asyncio.sleep(period)
        chunk = self.poll()
        if chunk.size:
            yield chunk

    def pump(self, until: Callable[[], bool] | None = None, timeout: float | None = None
             ) -> None:
        """Block, draining and heartbeating (:meth:`SessionProcess.pump`), until ``until()``,
        the loop's exit or ``timeout`` (a front end without an event loop: the CLI)."""
        with self._lock:
            sink = self._chunks.append if self.keep else None
            self.process.pump(until=until, timeout=timeout, on_samples=sink,
                              heartbeat=self.heartbeat_every)

    def alive(self) -> bool:
        return self._process is not None and self._process.alive()

    def outcome(self, timeout: float = 0.5) -> dict[str, Any] | None:
        """How the loop ended (None while it runs)."""
        return self.process.result(timeout)

    def recorded(self) -> np.ndarray:
        """Every sample drained so far (``keep``)."""
        return (np.concatenate(self._chunks) if self._chunks
                else np.empty(0, dtype=SAMPLE_DTYPE))

    def summary(self) -> dict[str, Any]:
        """The session's report: configuration, outcome, the state sequence, the sample count,
        the flight recorder and the loop's lateness."""
        samples = self.recorded()
        code, flight = self.process.flight.read()
        return runtime_summary(self.config, self.outcome(), samples, code, flight.size)

    def close(self) -> None:
        if self._process is not None:
            self._process.close()

    def __enter__(self) -> RuntimeSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def runtime_summary(config: RuntimeConfig, outcome: dict[str, Any] | None, samples: np.ndarray,
                    flight_code: int, flight_samples: int) -> dict[str, Any]:
    """The JSON report of a runtime session (SI; lateness in µs as named)."""
    # A bilateral session records both legs per period (the ``leg`` column); their states
    # agree, so the sequence is read from one leg.
    legs = {name: samples[samples["leg"] == code] for name, code in LEG_CODES.items()
            if samples.size and np.any(samples["leg"] == code)}
    one = next(iter(legs.values())) if legs else samples
    states = [STATES[int(c)].value for c in one["state"]] if one.size else []
    sequence = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    lat = samples["lateness"] * 1e6 if samples.size else np.zeros(1)
    out = outcome or {}
    return {
        "config": config.to_dict(), "outcome": outcome, "states": sequence,
        "skipped_periods": {"count": out.get("skipped_periods"), "gaps": out.get("skips", [])},
        "legs": {name: {"samples": int(x.size), "end_state": STATES[int(x["state"][-1])].value,
                        "stop_period": (int(x["period"][np.argmax(x["fault"] != 0)])
                                        if np.any(x["fault"] != 0) else None)}
                 for name, x in legs.items()},
        "samples": int(samples.size),
        "flight_recorder": {"fault": flight_code, "samples": flight_samples},
        "lateness_us": {"p50": float(np.percentile(lat, 50)),
                        "p99_9": float(np.percentile(lat, 99.9)), "max": float(lat.max())},
    }


# --- benchmarks -------------------------------------------------------------------------------

#: The routine each controller is benchmarked on: THOSMC on paper 000's knee–ankle routine,
#: every other catalogue controller (built-in or plug-in) on paper 001's gait.
BENCH_ROUTINE = {"thosmc": "acl"}


def bench_cases(catalogue: Catalogue | None = None) -> tuple[tuple[str, str], ...]:
    names = (catalogue or builtin_catalogue()).names
    return tuple((name, BENCH_ROUTINE.get(name, "gait")) for name in names)


def bench_sim(duration: float, runs: int, catalogue: Catalogue | None = None,
              stages: Callable[[SessionPlan, int], dict[str, float]] | None = None
              ) -> dict[str, Any]:
    """Real-time factor of whole simulated sessions, per controller (median of ``runs``).

    ``stages`` (the CLI passes ``server.bench.stages.stage_breakdown``) adds each case's
    per-stage seconds of one leg under ``"stages"``: reference, controller, sensor and
    observer, plant, recording, with the NumPy reference the compiled one replaced.
    """
    cases = []
    for controller, routine in bench_cases(catalogue):
        config = session_config({"routine": routine, "controller": controller,
                                 "duration": duration, "lead_in": 0.0, "lead_out": 0.0},
                                catalogue)
        plan = build_session(config)
        run_session(plan)  # warm-up: loads (or compiles) the kernels
        times, metric_times = [], []
        for _ in range(runs):
            t0 = time.perf_counter()
            simulate_plan(plan)
            t1 = time.perf_counter()
            run_session(plan)
            t2 = time.perf_counter()
            times.append(t1 - t0)
            metric_times.append((t2 - t1) - (t1 - t0))
        simulated = plan.duration
        rtf = [simulated / t for t in times]
        case: dict[str, Any] = {
            "controller": controller, "routine": routine, "rate_hz": 1.0 / config.dt,
            "simulated_s": simulated, "runs": runs,
            "wall_s_median": statistics.median(times),
            "real_time_factor_median": statistics.median(rtf),
            "real_time_factor_min": min(rtf), "real_time_factor_max": max(rtf),
            "metrics_s_median": statistics.median(metric_times),
        }
        if stages is not None:
            case["stages"] = stages(plan, runs)
        cases.append(case)
    return {
        "benchmark": "sim",
        "what": "simulated seconds per wall second of whole simulated sessions: reference "
                "generation, controller, sensor model, RK4 plant, saturation and the "
                "recording of every sample, at 1 kHz on one core; metrics_s_median is the "
                "extra time the metrics take afterwards"
                + ("; stages: seconds per stage of one leg (reference, controller, sensor and "
                   "observer, plant, recording)" if stages is not None else ""),
        "cases": cases,
    }
