"""Channels between the control-loop process and the process that started it.

All three live in shared memory allocated by the parent (``multiprocessing.RawArray``, which
a spawned child receives by file descriptor), so the loop never blocks on them:

* :class:`SampleRing` — every sample, lossless: a single-producer single-consumer ring. When
  the reader falls a whole ring behind, :meth:`SampleRing.push` reports overflow and the
  loop faults (``recorder_overflow``) instead of dropping a sample silently.
* :class:`LatestSample` — the newest sample for viewers, behind a sequence lock: readers may
  miss frames, never see a torn one, and never slow the writer.
* :class:`StatusBlock` — the loop's liveness counter (read by the watchdog), its state and
  fault, and the e-stop timing marks; plus :class:`FlightRecorder`, the last seconds of
  samples, frozen at a fault;
* :class:`MessageSlot` — the session's fault message as the loop words it, behind a
  sequence lock, so the parent can record it the moment the fault latches (a parent that
  dies before the loop's outcome arrives must not lose it).

Commands go the other way over a ``multiprocessing`` pipe that the loop polls without waiting:
(name, time sent), or (name, time sent, ``at``) for a command scheduled at session time
``at`` since the start, which the loop keeps until that period
(:data:`~exocore.runtime.loop.CommandItem`).

Ordering: the writer stores a record, then publishes its index; on x86-64 (total store
order) the reader cannot see the index before the record. On weakly ordered CPUs (ARM) this
needs a fence between the two stores, which CPython does not expose; the runtime targets
x86-64 PCs and says so in the docs.
"""

from __future__ import annotations

import json
import multiprocessing
from typing import Any

import numpy as np

from exocore.lifecycle import Fault
from exocore.runtime.samples import SAMPLE_DTYPE

_HEADER = 8  # int64 slots before the records


def _shared_bytes(n: int) -> Any:
    return multiprocessing.RawArray("b", n)


class SampleRing:
    """Lossless SPSC ring of samples in shared memory."""

    # header: [0] published count, [1] consumed count, [2] capacity, [3] overflow flag

    def __init__(self, capacity: int, raw: Any | None = None) -> None:
        size = _HEADER * 8 + capacity * SAMPLE_DTYPE.itemsize
        self.raw = raw if raw is not None else _shared_bytes(size)
        self._header = np.frombuffer(self.raw, dtype=np.int64, count=_HEADER)
        self._records = np.frombuffer(self.raw, dtype=SAMPLE_DTYPE, count=capacity,
                                      offset=_HEADER * 8)
        self.capacity = capacity
        # The same arrays under public names: the compiled steady period pushes into them
        # (exocore.runtime.period_kernel.publish_sample), as push does.
        self.header, self.records = self._header, self._records
        if raw is None:
            self._header[2] = capacity

    def __reduce__(self) -> tuple[Any, ...]:
        return (SampleRing, (self.capacity, self.raw))

    # --- writer (the loop) ---
    def push(self, sample: Any) -> bool:
        """Append one sample; False (and the overflow flag set) when the ring is full."""
        h = self._header
        w = int(h[0])
        if w - int(h[1]) >= self.capacity:
            h[3] = 1
            return False
        self._records[w % self.capacity] = sample
        h[0] = w + 1  # publish after the record is written
        return True

    def touch(self) -> None:
        """Write every page once, so the loop takes no page faults on first use."""
        self._records[:] = np.zeros(1, dtype=SAMPLE_DTYPE)

    @property
    def overflowed(self) -> bool:
        return bool(self._header[3])

    # --- reader (the recorder) ---
    def drain(self, limit: int | None = None) -> np.ndarray:
        """Copy out every published sample not read yet (oldest first)."""
        h = self._header
        w, r = int(h[0]), int(h[1])
        n = w - r if limit is None else min(w - r, limit)
        if n <= 0:
            return np.empty(0, dtype=SAMPLE_DTYPE)
        start = r % self.capacity
        first = min(n, self.capacity - start)
        out = np.empty(n, dtype=SAMPLE_DTYPE)
        out[:first] = self._records[start:start + first]
        if n > first:
            out[first:] = self._records[:n - first]
        h[1] = r + n
        return out

    @property
    def published(self) -> int:
        return int(self._header[0])

    @property
    def pending(self) -> int:
        return int(self._header[0] - self._header[1])


class LatestSample:
    """The newest sample behind a sequence lock (odd while being written)."""

    def __init__(self, raw: Any | None = None) -> None:
        size = 8 + SAMPLE_DTYPE.itemsize
        self.raw = raw if raw is not None else _shared_bytes(size)
        self._seq = np.frombuffer(self.raw, dtype=np.int64, count=1)
        self._rec = np.frombuffer(self.raw, dtype=SAMPLE_DTYPE, count=1, offset=8)
        # Public names for the compiled steady period's publish (as publish does).
        self.seq, self.records = self._seq, self._rec

    def __reduce__(self) -> tuple[Any, ...]:
        return (LatestSample, (self.raw,))

    def publish(self, sample: Any) -> None:
        self._seq[0] += 1
        self._rec[0] = sample
        self._seq[0] += 1

    def read(self, retries: int = 100) -> np.ndarray | None:
        """A consistent copy of the newest sample, or None if none was published yet."""
        for _ in range(retries):
            s1 = int(self._seq[0])
            if s1 == 0:
                return None
            if s1 % 2:
                continue
            copy = self._rec.copy()
            if int(self._seq[0]) == s1:
                return copy
        return None


#: Slots of the status block.
#: STOP_SIGNAL: the number of the first termination signal the loop or its watchdog received
#: (0: none); the loop polls it every period and stops (see exocore.runtime.process).
#: WATCHDOG_UP: 1 once the watchdog runs in its own session with its handlers installed.
#: HOST_RELEASED: 1 once the parent ends the session on purpose (it then closes the command
#: pipe): a loop that has not started moving ends ``stopped`` at that end-of-file, not
#: ``host_lost`` (see exocore.runtime.loop.ControlLoop._host_gone).
ALIVE, STATE, FAULT, FAULT_JOINT, EXITED, PERIOD, TORQUE_ON, ESTOP_SEEN, ESTOP_HELD, \
    ESTOP_OFF, PID, READY, ESTOP_SENT, WATCHDOG_FIRED, RATE_MHZ, STOP_SIGNAL, \
    WATCHDOG_UP, HOST_RELEASED = range(18)
_STATUS_SLOTS = 24


class StatusBlock:
    """Small integers shared by the loop, its parent and the watchdog."""

    def __init__(self, raw: Any | None = None) -> None:
        self.raw = raw if raw is not None else _shared_bytes(_STATUS_SLOTS * 8)
        self.slots = np.frombuffer(self.raw, dtype=np.int64, count=_STATUS_SLOTS)
        if raw is None:
            self.slots[ESTOP_SEEN:ESTOP_OFF + 1] = -1
            self.slots[ESTOP_SENT] = -1

    def __reduce__(self) -> tuple[Any, ...]:
        return (StatusBlock, (self.raw,))

    def __getitem__(self, i: int) -> int:
        return int(self.slots[i])

    def __setitem__(self, i: int, v: int) -> None:
        self.slots[i] = v


class MessageSlot:
    """A short text (the session's fault message) behind a sequence lock: the loop writes it
    when it changes (a few times a session, never every period), the parent polls
    :attr:`version` every drain and reads it only when that moved."""

    SIZE = 2048  # [bytes] of UTF-8; a longer message is cut (at a character boundary)

    def __init__(self, raw: Any | None = None) -> None:
        self.raw = raw if raw is not None else _shared_bytes(16 + self.SIZE)
        self._header = np.frombuffer(self.raw, dtype=np.int64, count=2)  # seq, length
        self._bytes = np.frombuffer(self.raw, dtype=np.uint8, count=self.SIZE, offset=16)

    def __reduce__(self) -> tuple[Any, ...]:
        return (MessageSlot, (self.raw,))

    @property
    def version(self) -> int:
        """Even, and larger after every publish (0: nothing published yet)."""
        return int(self._header[0])

    def publish(self, text: str) -> None:
        data = text.encode("utf-8")[:self.SIZE]
        self._header[0] += 1
        self._bytes[:len(data)] = np.frombuffer(data, dtype=np.uint8)
        self._header[1] = len(data)
        self._header[0] += 1

    def read(self, retries: int = 100) -> tuple[int, str] | None:
        """(version, text) read consistently; None if the writer kept it busy throughout."""
        for _ in range(retries):
            s1 = int(self._header[0])
            if s1 % 2:
                continue
            n = int(self._header[1])
            data = self._bytes[:n].tobytes()
            if int(self._header[0]) == s1:
                return s1, data.decode("utf-8", errors="ignore")
        return None


class RefusalLog:
    """The loop's refusals as they happen, for the parent to report at once (the outcome has
    them all, but only when the loop exits): each refusal gets the next number, and the
    newest :data:`KEPT` are published as JSON ``[[number, command, reason, period], …]`` in
    a :class:`MessageSlot`. Written only when a command is refused (a few times a session),
    never every period; a parent that polls less often than :data:`KEPT` refusals come
    reads the older ones from the outcome."""

    KEPT = 8

    def __init__(self, slot: MessageSlot) -> None:
        self.slot = slot
        self.count = 0
        self._recent: list[list[Any]] = []

    def add(self, command: str, reason: str, period: int) -> None:
        self.count += 1
        # Reasons are a sentence each: cut so that KEPT of them fit the slot's 2 KiB.
        self._recent = [*self._recent[-(self.KEPT - 1):],
                        [self.count, command, reason[:160], int(period)]]
        self.slot.publish(json.dumps(self._recent))

    @staticmethod
    def read(slot: MessageSlot, after: int) -> list[tuple[int, str, str, int]]:
        """The published refusals numbered above ``after``, oldest first (the parent)."""
        if slot.version == 0:
            return []
        got = slot.read()
        if got is None:
            return []
        try:
            rows = json.loads(got[1])
        except ValueError:
            return []
        return [(int(n), str(c), str(r), int(k)) for n, c, r, k in rows if int(n) > after]


class FlightRecorder:
    """The last ``capacity`` samples, kept by the loop and frozen into shared memory at a
    fault, so the moments before it survive even if the recorder had stopped reading.

    A bilateral session freezes each leg into its own ``section`` (see :meth:`section`);
    :meth:`read` returns every frozen section, the first-frozen fault's code."""

    def __init__(self, capacity: int, raw: Any | None = None, sections: int = 1) -> None:
        self.sections = sections
        size = 24 * sections + sections * capacity * SAMPLE_DTYPE.itemsize
        self.raw = raw if raw is not None else _shared_bytes(size)
        self.capacity = capacity
        # per section: [count, fault, freeze order (1, 2, …; 0: never frozen)]
        self._header = np.frombuffer(self.raw, dtype=np.int64, count=3 * sections
                                     ).reshape(sections, 3)
        self._records = np.frombuffer(self.raw, dtype=SAMPLE_DTYPE,
                                      count=capacity * sections, offset=24 * sections
                                      ).reshape(sections, capacity)

    def __reduce__(self) -> tuple[Any, ...]:
        return (FlightRecorder, (self.capacity, self.raw, self.sections))

    def section(self, i: int) -> FlightSection:
        """The recorder one leg of a bilateral session freezes into."""
        return FlightSection(self, i)

    def freeze(self, history: np.ndarray, head: int, count: int, fault: int,
               section: int = 0) -> None:
        """Copy the loop's circular ``history`` (``count`` valid, newest at ``head − 1``)."""
        n = min(count, self.capacity, history.shape[0])
        cap = history.shape[0]
        start = (head - n) % cap
        # Two contiguous copies, not a fancy index: this runs inside the faulting period.
        first = min(n, cap - start)
        rec = self._records[section]
        rec[:first] = history[start:start + first]
        if n > first:
            rec[first:n] = history[:n - first]
        h = self._header
        h[section, 0] = n
        h[section, 1] = fault
        h[section, 2] = int(h[:, 2].max()) + 1

    def read(self) -> tuple[int, np.ndarray]:
        """(fault code, samples oldest first, section by section); (0, empty) when nothing
        was frozen. The code is the first-frozen section's that is not ``other_leg``."""
        h = self._header
        frozen = [i for i in range(self.sections) if h[i, 2] > 0]
        if not frozen:
            return 0, self._records[0][:0].copy()
        # A leg stopped because the other one did (``other_leg``) names no cause of its own,
        # and both legs freeze in the same period (after recording it), in the order they
        # act: the code is the first-frozen section that names a cause.
        causes = [i for i in frozen if int(h[i, 1]) != Fault.OTHER_LEG] or frozen
        first = min(causes, key=lambda i: int(h[i, 2]))
        parts = [self._records[i][:int(h[i, 0])] for i in range(self.sections)]
        return int(h[first, 1]), np.concatenate(parts)


class FlightSection:
    """One section of a :class:`FlightRecorder`, with the single-leg ``freeze`` signature."""

    def __init__(self, recorder: FlightRecorder, section: int) -> None:
        self._recorder, self._section = recorder, section

    def freeze(self, history: np.ndarray, head: int, count: int, fault: int) -> None:
        self._recorder.freeze(history, head, count, fault, self._section)

    def read(self) -> tuple[int, np.ndarray]:
        return self._recorder.read()
