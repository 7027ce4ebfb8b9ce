"""The recorded sample: one fixed-size record per control period, defined once.

The control loop writes these into the lossless channel; the recorder, the replay, the
exports and the live view read the same layout. SI units; the joint columns are in the
model coordinates of the device (:mod:`exocore.models.device` maps them to clinical angles).
"""

from __future__ import annotations

import numpy as np

#: Controller internals kept per sample (their names come with the session's description).
N_INTERNALS = 8

SAMPLE_FIELDS: tuple[tuple[str, str, tuple[int, ...], str], ...] = (
    ("t", "f8", (), "s: session time (control-period index × period)"),
    ("wall", "f8", (), "s: monotonic clock when the period started"),
    ("period", "i8", (), "control-period index"),
    ("state", "i1", (), "SessionState code (exocore.runtime.states.STATES)"),
    ("fault", "i1", (), "latched Fault code (0: none)"),
    ("stop_phase", "i1", (), "0 none, 1 braking/hold, 2 releasing, 3 torque off"),
    ("torque_on", "i1", (), "1 when torque is enabled on the device"),
    ("q", "f8", (2,), "rad: measured joint angles"),
    ("qd", "f8", (2,), "rad/s: estimated joint speeds"),
    ("q_ref", "f8", (2,), "rad: reference angles"),
    ("qd_ref", "f8", (2,), "rad/s: reference speeds"),
    ("tau_cmd", "f8", (2,), "N·m: the controller's command (before the supervisor)"),
    ("tau", "f8", (2,), "N·m: the torque sent to the device (after the supervisor)"),
    ("tau_meas", "f8", (2,), "N·m: the torque the device reports (NaN if none)"),
    ("internals", "f8", (N_INTERNALS,), "controller internals (named per session)"),
    ("lateness", "f8", (), "s: how late this period started"),
    ("compute", "f8", (), "s: time from the period's start to the command sent"),
    ("leg", "i1", (), "LEG_CODES: 0 left, 1 right (a bilateral session records both legs "
                      "per period, with the same period index)"),
)

#: The ``leg`` column's codes.
LEG_CODES: dict[str, int] = {"left": 0, "right": 1}

SAMPLE_DTYPE = np.dtype([(name, kind, shape) if shape else (name, kind)
                         for name, kind, shape, _ in SAMPLE_FIELDS])


def empty_samples(n: int) -> np.ndarray:
    return np.zeros(n, dtype=SAMPLE_DTYPE)
