"""One controller interface for the simulator and the hardware loop.

A controller is a compiled *kernel* with one fixed signature plus the packed arrays it reads:

    kernel(t, dt, q, qd, qdd, ref, aux, gains, nominal, state, tau_out, internals_out) -> None

* ``t`` [s], ``dt`` [s] the control period;
* ``q``, ``qd``, ``qdd`` (2,) the measured/estimated joint state [rad, rad/s, rad/s²];
* ``ref`` (6,) the reference [q_d, q̇_d, q̈_d] (layout of :mod:`exocore.routines.base`);
* ``aux`` (:data:`N_AUX`,) further measurements and references, slots named by the
  ``AUX_*`` constants: the measured human–exoskeleton interaction torque per joint [N·m] and
  the interaction-torque reference with its rate (for force control); zeros when a plant or
  bridge has no force sensing;
* ``gains`` the packed gains, ``nominal`` the packed nominal model (the controller's belief
  about the plant, :class:`~exocore.models.two_link.TwoLinkParams` layout);
* ``state`` the controller's own state, read and updated in place — explicit, so the same
  kernel runs in the simulator and on hardware and can be snapshotted or replayed;
* ``tau_out`` (2,) the commanded torque [N·m] before saturation; ``internals_out`` the values
  the controller exposes for telemetry (sliding variables, adaptive estimates), named by
  :attr:`Controller.internals`.

Kernels are numba functions with this explicit signature, so the simulator takes them as
first-class function arguments (one compiled loop for every controller, cached on disk).

Gains are frozen, slotted dataclasses whose fields carry their valid range in metadata; the
range is checked on construction and published by :func:`gain_schema`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import MISSING, dataclass, fields
from typing import Any, Protocol

import numba as nb
import numpy as np
from numba import types

from exocore.config import check_fields, from_dict, param
from exocore.kernel_options import KERNEL_OPTIONS
from exocore.models.two_link import TwoLinkParams
from exocore.validation import ConfigError

_arr = types.float64[::1]
CONTROLLER_SIG = types.void(types.float64, types.float64, _arr, _arr, _arr, _arr, _arr, _arr,
                            _arr, _arr, _arr, _arr)

#: Layout of the ``aux`` array every kernel receives (slots k, k+1 are joints 1, 2).
AUX_FORCE = 0  # [N·m] measured interaction torque, human on exoskeleton, per joint
AUX_FORCE_REF = 2  # [N·m] interaction-torque reference per joint
AUX_FORCE_REF_RATE = 4  # [N·m/s] its time derivative
N_AUX = 8  # slots 6, 7 spare
CONTROLLER_FN = types.FunctionType(CONTROLLER_SIG)


def gain(default: Any, lo: float, hi: float, unit: str, doc: str) -> Any:
    """A gain field with its valid range [lo, hi] (per element for tuples): a
    :func:`exocore.config.param` that the gain schema lists."""
    return param(default, lo, hi, unit, doc)


def validate_gains(obj: Any) -> None:
    """Check every field of a gains dataclass (type, element count, range; a bool where a
    number is declared and a number where a bool is are refused), naming the field."""
    check_fields(obj)


def gain_schema(cls: type) -> list[dict[str, Any]]:
    """Each gain's name, default, valid range, unit and meaning (for the CLI, API and docs)."""
    out = []
    for f in fields(cls):
        if "min" not in f.metadata:
            continue
        default = f.default if f.default is not MISSING else None
        out.append({"name": f.name, "default": list(default) if isinstance(default, tuple)
                    else default, "min": f.metadata["min"], "max": f.metadata["max"],
                    "unit": f.metadata["unit"], "doc": f.metadata["doc"]})
    return out


def gains_from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Build a gains dataclass from JSON-like data; unknown names and wrong types are
    refused (:func:`exocore.config.from_dict`)."""
    known = [f.name for f in fields(cls)]
    for k in data:
        if k not in known:
            raise ConfigError(k, f"unknown gain {k!r}; known: {', '.join(known)}")
    return from_dict(cls, data)


def gains_to_dict(obj: Any) -> dict[str, Any]:
    return {f.name: list(getattr(obj, f.name)) if isinstance(getattr(obj, f.name), tuple)
            else getattr(obj, f.name) for f in fields(obj)}


class Controller(Protocol):
    """What the simulator and the runtime need from any controller."""

    @property
    def name(self) -> str: ...

    @property
    def internals(self) -> tuple[str, ...]: ...

    @property
    def kernel(self) -> Any: ...

    def gains_array(self) -> np.ndarray: ...

    def nominal_array(self) -> np.ndarray: ...

    def initial_state(self) -> np.ndarray: ...

    def describe(self) -> dict[str, Any]: ...


@dataclass(frozen=True, slots=True)
class CompiledController:
    """A controller made of a kernel, its gains and its nominal model."""

    name: str
    gains: Any  # a gains dataclass
    nominal: TwoLinkParams
    kernel: Any
    internals: tuple[str, ...]
    pack_gains: Callable[[Any], np.ndarray]
    make_state: Callable[[Any], np.ndarray]

    def gains_array(self) -> np.ndarray:
        return self.pack_gains(self.gains)

    def nominal_array(self) -> np.ndarray:
        return self.nominal.to_array()

    def initial_state(self) -> np.ndarray:
        return self.make_state(self.gains)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "gains": gains_to_dict(self.gains),
                "nominal_model": self.nominal.to_dict(), "internals": list(self.internals)}

    def step(self, state: np.ndarray, t: float, dt: float, q: np.ndarray, qd: np.ndarray,
             qdd: np.ndarray, ref: np.ndarray, aux: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control step from Python: (tau, new_state, internals); ``state`` is not mutated."""
        aux_a = np.zeros(N_AUX) if aux is None else np.ascontiguousarray(aux, np.float64)
        new_state = np.array(state, dtype=np.float64)
        tau = np.zeros(2)
        internals = np.zeros(len(self.internals))
        f8 = np.float64
        self.kernel(float(t), float(dt), np.ascontiguousarray(q, f8),
                    np.ascontiguousarray(qd, f8), np.ascontiguousarray(qdd, f8),
                    np.ascontiguousarray(ref, f8), aux_a, self.gains_array(), self.nominal_array(),
                    new_state, tau, internals)
        return tau, new_state, internals


@nb.njit(types.float64(types.float64, types.float64), **KERNEL_OPTIONS)
def signed_power(x: float, p: float) -> float:
    """sign(x)·|x|^p (the papers' x^[p]; for odd a/b this is the real x^(a/b)); 0 at x = 0."""
    if x == 0.0:
        return 0.0
    return math.copysign(abs(x) ** p, x)
