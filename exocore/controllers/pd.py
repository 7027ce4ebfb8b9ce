"""PD control on the tracking error (paper 001, eq. 21).

    τ = Kp e + Kd ė,    e = q_d − q,  ė = q̇_d − q̇

Paper 001 prints τ = Kp q + Kv q̇ "on the tracking error"; with its error q̃ = q − q_d the
stabilising sign is τ = −Kp q̃ − Kd q̃̇, which is the law above. Gains Kp = diag(15, 8),
Kd = diag(5, 2) (§5.1). The paper's PD has no gravity compensation; ``gravity_compensation``
adds g0(q) of the nominal model (off by default, so the comparison is the paper's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from exocore.controllers.base import (
    CONTROLLER_SIG,
    CompiledController,
    gain,
    validate_gains,
)
from exocore.kernel_options import KERNEL_OPTIONS
from exocore.models.two_link import TwoLinkParams, gravity_entries

NAME = "pd"
INTERNALS = ("e1", "e2", "ed1", "ed2")


@dataclass(frozen=True, slots=True)
class PdGains:
    kp: tuple[float, float] = gain((15.0, 8.0), 0.0, 1000.0, "N·m/rad",
                                   "proportional gain per joint (paper 001 §5.1)")
    kd: tuple[float, float] = gain((5.0, 2.0), 0.0, 100.0, "N·m·s/rad",
                                   "derivative gain per joint (paper 001 §5.1)")
    gravity_compensation: bool = False

    def __post_init__(self) -> None:
        validate_gains(self)


def pack_gains(g: PdGains) -> np.ndarray:
    return np.array([*g.kp, *g.kd, 1.0 if g.gravity_compensation else 0.0])


def make_state(g: PdGains) -> np.ndarray:
    return np.zeros(1)  # stateless; one slot so every controller has a state array


@nb.njit(CONTROLLER_SIG, **KERNEL_OPTIONS)
def pd_kernel(t, dt, q, qd, qdd, ref, aux, gains, nominal, state, tau, internals):  # type: ignore[no-untyped-def]
    e1, e2 = ref[0] - q[0], ref[1] - q[1]
    ed1, ed2 = ref[2] - qd[0], ref[3] - qd[1]
    tau[0] = gains[0] * e1 + gains[2] * ed1
    tau[1] = gains[1] * e2 + gains[3] * ed2
    if gains[4] != 0.0:
        g1, g2 = gravity_entries(q[0], q[1], nominal)
        tau[0] += g1
        tau[1] += g2
    internals[0], internals[1], internals[2], internals[3] = e1, e2, ed1, ed2


def make(gains: PdGains, nominal: TwoLinkParams) -> CompiledController:
    return CompiledController(NAME, gains, nominal, pd_kernel, INTERNALS, pack_gains, make_state)
