"""A session through the real-time runtime, for a front end that is not the loop.

:class:`RuntimeSession` owns the loop's process (:class:`~exocore.runtime.process.
SessionProcess`, with its watchdog): it starts it, forwards the therapist's commands and the
client's heartbeats (or keeps one itself, ``heartbeat_every``), drains the lossless sample
ring and hands each drained chunk to its hooks: ``on_change`` (the state or the session's
fault moved: a :class:`LoopChange`) and then ``on_samples``. The CLI pumps it; the server's
drain thread polls it. :func:`runtime_summary` is the JSON report of one.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from collections.abc import AsyncIterator, Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from exocore.catalogue import Catalogue
from exocore.lifecycle import STATES, Command, Fault, SessionState
from exocore.runtime.loop import RoutineChange
from exocore.runtime.process import SessionProcess
from exocore.runtime.samples import LEG_CODES, SAMPLE_DTYPE
from exocore.runtime.session_runtime import RuntimeConfig, build_parts
from exocore.service.loop_health import loop_health


def session_fault(last: list[int]) -> Fault:
    """The session's fault from each leg's newest sample (``last``: their fault codes).

    In a bilateral session the leg that stopped itself carries its own fault and the other
    one ``other_leg``. Reading whichever leg's sample came last made the session's fault
    flip between the two every drain and hid the cause."""
    faults = [Fault(int(code)) for code in last]
    own = [f for f in faults if f not in (Fault.NONE, Fault.OTHER_LEG)]
    if own:
        return own[0]
    return Fault.OTHER_LEG if Fault.OTHER_LEG in faults else Fault.NONE


def split_legs(samples: np.ndarray, legs: tuple[str, ...]) -> dict[str, np.ndarray]:
    """A drained batch by leg: a bilateral loop records both legs per period, told apart by
    the records' ``leg`` column (:data:`~exocore.runtime.samples.LEG_CODES`)."""
    if len(legs) == 1:
        return {legs[0]: samples}
    return {leg: samples[samples["leg"] == LEG_CODES[leg]] for leg in legs}


@dataclass(frozen=True, slots=True)
class LoopChange:
    """The state or the session's fault moved in one drain (a change within one drain, a few
    ms, is reported as the state it ended in)."""

    t: float  # [s] session time of the drain's newest sample
    state: SessionState
    fault: Fault
    previous_state: SessionState
    previous_fault: Fault

    @property
    def state_changed(self) -> bool:
        return self.state is not self.previous_state

    @property
    def new_fault(self) -> bool:
        """A fault latched that was not the session's fault before."""
        return self.fault is not Fault.NONE and self.fault is not self.previous_fault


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
    #: [s] how often :meth:`poll` and :meth:`pump` send the heartbeat themselves; None: the
    #: front end forwards its client's (:meth:`heartbeat`), so a closed page stops the leg.
    heartbeat_every: float | None = 0.2
    keep: bool = True
    process_options: dict[str, Any] = field(default_factory=dict)
    on_samples: Callable[[np.ndarray], None] | None = None
    on_change: Callable[[LoopChange], None] | None = None
    state: SessionState = field(default=SessionState.IDLE, init=False)
    fault: Fault = field(default=Fault.NONE, init=False)
    last_t: float = field(default=0.0, init=False)  # [s] the newest sample's session time
    _process: SessionProcess | None = field(default=None, init=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False)
    _chunks: list[np.ndarray] = field(default_factory=list, init=False)
    _last_heartbeat: float = field(default=-1e300, init=False)
    _message_version: int = field(default=0, init=False)
    _refusals_seen: int = field(default=0, init=False)  # the newest refusal number read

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

    @property
    def legs(self) -> tuple[str, ...]:
        return ("left", "right") if self.config.session.legs == "both" else (
            self.config.session.legs,)

    def send(self, command: Command | str) -> None:
        """A therapist's command (start, pause, resume, stop, estop, acknowledge)."""
        self.process.send(command)

    def send_change(self, change: RoutineChange) -> None:
        """A therapist's change of the routine (``adjust``; see
        :mod:`exocore.service.routine_adjustment`)."""
        self.process.send_change(change)

    def heartbeat(self) -> None:
        """A client's heartbeat, forwarded (raises ``BrokenPipeError`` once the loop has
        gone)."""
        self.process.heartbeat()

    def release(self) -> None:
        """Say the host ends the session on purpose (a loop that never moved ends
        ``stopped``), before :meth:`close`."""
        self.process.release()

    def new_message(self) -> str | None:
        """The loop's fault message when it changed since the last call (None otherwise, or
        while it is being rewritten: the next call reads it)."""
        sp = self.process
        if sp.note.version == self._message_version:
            return None
        got = sp.message()
        if got is None:
            return None
        self._message_version, message = got
        return message

    def new_refusals(self) -> list[tuple[str, str, int]]:
        """The loop's refusals since the last call, as it published them: (command, reason,
        period), oldest first (SessionProcess.refusals)."""
        got = self.process.refusals(self._refusals_seen)
        if got:
            self._refusals_seen = got[-1][0]
        return [(command, reason, period) for _, command, reason, period in got]

    def poll(self) -> np.ndarray:
        """The samples recorded since the last poll (possibly none), sending a heartbeat when
        one is due and calling the hooks. Thread-safe and non-blocking."""
        with self._lock:
            sp = self.process
            now = time.monotonic()
            if (self.heartbeat_every is not None and sp.alive()
                    and now - self._last_heartbeat >= self.heartbeat_every):
                with contextlib.suppress(BrokenPipeError, OSError):
                    sp.heartbeat()  # failing only when the loop has gone (its outcome says why)
                self._last_heartbeat = now
            chunk = sp.drain()
            if chunk.size:
                self._took(chunk)
            return chunk

    def _took(self, chunk: np.ndarray) -> None:
        """Keep a drained chunk and call the hooks: the change first, then the samples."""
        if self.keep:
            self._chunks.append(chunk)
        self.last_t = float(chunk["t"][-1])
        state = STATES[int(chunk["state"][-1])]
        # The newest sample of each leg (a bilateral loop writes both legs every period).
        fault = session_fault(chunk["fault"][-len(self.legs):].tolist())
        if state is not self.state or fault is not self.fault:
            change = LoopChange(self.last_t, state, fault, self.state, self.fault)
            self.state, self.fault = state, fault
            if self.on_change is not None:
                self.on_change(change)
        if self.on_samples is not None:
            self.on_samples(chunk)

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
            self.process.pump(until=until, timeout=timeout, on_samples=self._took,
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
    """The JSON report of a runtime session (SI; lateness in µs as named), with the loop's
    health (:func:`~exocore.service.loop_health.loop_health`; ``partial`` when the loop's
    outcome never came)."""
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
        "loop_health": loop_health(outcome, samples).to_dict(),
    }
