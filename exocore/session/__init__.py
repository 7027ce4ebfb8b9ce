"""A simulated therapy session, from one serialisable configuration to recorded samples + metrics.

:class:`SessionConfig` is plain data (``to_dict``/``from_dict`` round-trip through JSON) so the
CLI, the REST API and stored sessions all describe a session the same way. :func:`build_session`
turns it into the concrete parts — per-leg plant, controller, trajectory — and refuses an
impossible configuration before anything runs; :func:`run_session` simulates it.

Two kinds of session:

* clinical (default): the patient's model (exoskeleton links + de Leva segments), the
  seated (ACL) or standing (gait) posture, the routine fitted into the effective ROM (patient
  ∩ device, minus the braking margin), a minimum-jerk lead-in from the measured pose and a
  lead-out to rest, a 12-bit encoder read through an extended-state observer, and a nominal
  model off by ``uncertainty``;
* ``paper_conditions``: the paper's own numerical experiment (see :data:`PAPER_PROTOCOLS`).

The package, cut along its seams: :mod:`exocore.session.config` (what a session is:
:class:`SessionConfig`, :class:`Patient`, the sensor presets, the paper protocols),
:mod:`exocore.session.plan` (:func:`build_session`: the configuration resolved into each
leg's plant, controller and trajectory — the plant options are described there) and
:mod:`exocore.session.result` (:func:`run_session`, :func:`simulate_plan` and
:class:`SessionResult` with its summary). This module re-exports their public names, so a
front end needs the one import ``from exocore.session import …``; exocore's own modules
import from the submodule that defines a name.
"""

from __future__ import annotations

from exocore.session.config import (
    CYCLE_RANGE,
    DEFAULT_CONTROLLER,
    DISTURBANCES,
    FORCE_REFERENCES,
    GAIT_PERIOD,
    INTERACTION_COMPENSATING,
    LEGS,
    NOMINAL_MODELS,
    PAPER_CONTROLLER,
    PAPER_PROTOCOLS,
    PLANTS,
    ROUTINE_DEVICES,
    ROUTINES,
    SENSOR_PRESETS,
    USERS,
    Patient,
    SensorConfig,
    SessionConfig,
    nominal_is_exoskeleton,
    paper_config,
)
from exocore.session.plan import (
    CUFF_FRACTION,
    DelayedForceReference,
    IntendedRoutine,
    LegPlan,
    SessionPlan,
    build_session,
    controller_catalogue,
    default_gains,
    default_lengths,
    make_controller,
)
from exocore.session.result import (
    SessionResult,
    interaction_metrics,
    run_session,
    simulate_plan,
)

__all__ = [
    "CUFF_FRACTION", "CYCLE_RANGE", "DEFAULT_CONTROLLER", "DISTURBANCES", "FORCE_REFERENCES",
    "GAIT_PERIOD", "INTERACTION_COMPENSATING", "LEGS", "NOMINAL_MODELS", "PAPER_CONTROLLER",
    "PAPER_PROTOCOLS", "PLANTS", "ROUTINES", "ROUTINE_DEVICES", "SENSOR_PRESETS", "USERS",
    "DelayedForceReference", "IntendedRoutine", "LegPlan", "Patient", "SensorConfig",
    "SessionConfig", "SessionPlan", "SessionResult", "build_session", "controller_catalogue",
    "default_gains", "default_lengths", "interaction_metrics", "make_controller",
    "nominal_is_exoskeleton", "paper_config", "run_session", "simulate_plan",
]
