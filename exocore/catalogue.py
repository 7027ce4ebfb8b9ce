"""The controller catalogue: the built-in controllers plus third-party plug-ins.

A plug-in is a Python distribution that declares an entry point in the group
``exoconsole.controllers`` pointing at a :class:`ControllerSpec` (or a zero-argument
callable returning one)::

    [project.entry-points."exoconsole.controllers"]
    my_ctrl = "my_package.my_module:SPEC"

Its controller then appears in ``exoconsole controllers``, ``simulate --controller``, the
sweeps and the reports like a built-in one. A plug-in's kernel has the signature
:data:`exocore.controllers.base.CONTROLLER_SIG` and its gains are a dataclass whose fields
carry ranges (:func:`exocore.controllers.base.gain`). A plug-in that fails to load, or whose
name collides with a controller already known, is skipped with a logged warning and listed
in :attr:`Catalogue.rejected`: one broken package must not take the console down.

Discovering plug-ins reads the installed distributions' metadata, so it lives here, outside
the maths; :func:`default_catalogue` does it once per process.
"""

from __future__ import annotations

import importlib.metadata
import logging
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

from exocore.controllers import aitsmc, antsmc, hybrid, pd, smc, thosmc
from exocore.controllers.spec import ControllerSpec
from exocore.validation import ConfigError

logger = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "exoconsole.controllers"

#: Our THOSMC switching gain. Table 4's K = diag(10, 10) cannot hold the leg: in the
#: degrees its Γ and v were tuned in, the bound (Λ1ᵀP + Λ2ᵀB2 + K)/c stays below the ~560 °/s²
#: of gravity the filter state τ_b must reach, and the knee lags by ~10° (in radians the
#: terminal term e^[v] becomes a 20 N·m relay instead). K only has to be positive in the
#: proof (27); we raise it to 5000 °/s³, see docs and `exoconsole simulate --gain`.
THOSMC_K = (5000.0, 5000.0)


def _thosmc_defaults(paper: bool) -> thosmc.ThosmcGains:
    return thosmc.ThosmcGains(K=THOSMC_K, model_compensation=not paper)


def builtin_specs() -> tuple[ControllerSpec, ...]:
    return (
        ControllerSpec("thosmc", thosmc.ThosmcGains, thosmc.make,
                       "terminal high-order sliding mode (paper 000, eq. 14–24)",
                       defaults=_thosmc_defaults),
        antsmc.spec(),
        ControllerSpec("pd", pd.PdGains, pd.make, "PD on the tracking error (paper 001, eq. 21)"),
        smc.spec(),
        aitsmc.spec(),
        hybrid.spec(),
    )


@dataclass(frozen=True, slots=True)
class Catalogue:
    """Controllers by name, and the plug-ins that were refused (with why)."""

    specs: dict[str, ControllerSpec]
    rejected: dict[str, str] = field(default_factory=dict)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.specs)

    def get(self, name: str) -> ControllerSpec:
        try:
            return self.specs[name]
        except KeyError:
            raise ConfigError("controller", f"controller must be one of "
                                            f"{', '.join(self.specs)}; got {name!r}") from None

    def describe(self) -> dict[str, Any]:
        """Each controller's gains with defaults and valid ranges (CLI and API)."""
        return {name: spec.schema() for name, spec in self.specs.items()}


def _load_plugin(ep: importlib.metadata.EntryPoint) -> ControllerSpec:
    obj = ep.load()
    spec = obj() if callable(obj) and not isinstance(obj, ControllerSpec) else obj
    if not isinstance(spec, ControllerSpec):
        raise TypeError(f"entry point {ep.value!r} gave {type(spec).__name__}, "
                        "not a ControllerSpec")
    dist = ep.dist.name if ep.dist is not None else "unknown"
    return ControllerSpec(spec.name, spec.gains_class, spec.make, spec.summary, spec.defaults,
                          origin=f"plugin:{dist}")


def build_catalogue(extra: Iterable[importlib.metadata.EntryPoint] | None = None,
                    discover: bool = True) -> Catalogue:
    """Built-ins, then the plug-ins found in ``ENTRY_POINT_GROUP`` (and ``extra``)."""
    specs = {s.name: s for s in builtin_specs()}
    rejected: dict[str, str] = {}
    eps = list(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)) if discover else []
    eps.extend(extra or ())
    for ep in eps:
        try:
            spec = _load_plugin(ep)
            if spec.name in specs:
                raise ValueError(f"name {spec.name!r} is already taken by "
                                 f"{specs[spec.name].origin}")
            spec.default_gains()  # its defaults must pass its own ranges
        except Exception as exc:  # a plug-in's failure must not stop the console
            logger.warning("controller plug-in %s (%s) refused: %s", ep.name, ep.value, exc)
            rejected[ep.name] = str(exc)
            continue
        specs[spec.name] = spec
    return Catalogue(specs, rejected)


@lru_cache(maxsize=1)
def builtin_catalogue() -> Catalogue:
    """The built-in controllers only (no plug-in scan): what a configuration is validated
    against when no catalogue is passed in."""
    return build_catalogue(discover=False)


@lru_cache(maxsize=1)
def default_catalogue() -> Catalogue:
    """The catalogue of this process (plug-ins are discovered once)."""
    return build_catalogue()
