"""The loop's flight history: the last ``flight_seconds`` of samples, kept in a ring of
sample rows, frozen into the flight recorder with a fault.

:class:`FlightHistory` owns the rows (a structured array of
:data:`~exocore.runtime.samples.SAMPLE_DTYPE`), the ring's head and fill, and writes a
period's sample column by column; the loop publishes the row it returns (sample ring,
latest-sample slot) and freezes the history into its
:class:`~exocore.runtime.channels.FlightRecorder` after the period that tripped a fault.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from exocore.runtime.samples import SAMPLE_DTYPE


class FlightHistory:
    """The last ``rows.shape[0]`` samples of one leg (``head``: the next row written,
    ``count``: rows filled; both kept in the int64 array ``pos``, which the compiled steady
    period advances too)."""

    __slots__ = ("cols", "pos", "rows")

    def __init__(self, n_rows: int, leg: int) -> None:
        self.rows = np.zeros(max(1, n_rows), dtype=SAMPLE_DTYPE)
        self.pos = np.zeros(2, dtype=np.int64)  # head, count
        # Column views of the rows (made once): a scalar store into a column costs a tenth of
        # a field store into a structured scalar.
        self.cols = {name: self.rows[name] for name in SAMPLE_DTYPE.names or ()}
        self.rows["leg"] = leg  # recorded in every sample (LEG_CODES); never rewritten

    def __deepcopy__(self, memo: dict[int, Any]) -> FlightHistory:
        """A copy whose column views look into its own rows (``copy.deepcopy`` would copy
        each view apart from them)."""
        twin = object.__new__(FlightHistory)
        memo[id(self)] = twin
        twin.rows = copy.deepcopy(self.rows, memo)
        twin.pos = self.pos.copy()
        twin.cols = {name: twin.rows[name] for name in SAMPLE_DTYPE.names or ()}
        return twin

    @property
    def head(self) -> int:
        return int(self.pos[0])

    @head.setter
    def head(self, value: int) -> None:
        self.pos[0] = value

    @property
    def count(self) -> int:
        return int(self.pos[1])

    @count.setter
    def count(self, value: int) -> None:
        self.pos[1] = value

    def record(self, t: float, wall: float, period: int, state: int, fault: int,
               stop_phase: int, torque_on: bool, q: np.ndarray, qd: np.ndarray,
               ref: np.ndarray, tau_cmd: np.ndarray, tau: np.ndarray, tau_meas: np.ndarray,
               internals: np.ndarray, n_int: int, lateness: float, compute: float) -> Any:
        """Write one period's sample into the next row and return that row."""
        c = self.cols
        i = self.head
        c["t"][i] = t
        c["wall"][i] = wall
        c["period"][i] = period
        c["state"][i] = state
        c["fault"][i] = fault
        c["stop_phase"][i] = stop_phase
        c["torque_on"][i] = 1 if torque_on else 0
        c["q"][i] = q
        c["qd"][i] = qd
        c["q_ref"][i] = ref[0:2]
        c["qd_ref"][i] = ref[2:4]
        c["tau_cmd"][i] = tau_cmd
        c["tau"][i] = tau
        c["tau_meas"][i] = tau_meas
        c["internals"][i, :n_int] = internals[:n_int]
        c["lateness"][i] = lateness
        c["compute"][i] = compute
        rec = self.rows[i]
        self.head = (i + 1) % self.rows.shape[0]
        self.count = min(self.count + 1, self.rows.shape[0])
        return rec

    def freeze_into(self, flight: Any, cause: int) -> None:
        """Freeze the rows, oldest first, into ``flight`` (a
        :class:`~exocore.runtime.channels.FlightRecorder`) with the fault ``cause``."""
        flight.freeze(self.rows, self.head, self.count, cause)


__all__ = ["FlightHistory"]
