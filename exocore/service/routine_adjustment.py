"""A therapist's change of the routine during a session: the settings it may change, checked
as a new session's would be, and the :class:`~exocore.runtime.loop.RoutineChange` the loop
splices in at a cycle boundary (:mod:`exocore.routines.spliced`).

What may change, per routine — the settings a therapist tunes by watching the patient (the
Lokomat's speed and guidance; the ACL protocol's pace and excursion):

* ``acl``: ``cycle_duration`` (one repetition, s) and ``rom_scale`` (the knee's and the
  ankle's excursion about the rest pose);
* ``gait``: ``cycle_duration`` (the gait period, s) and ``amplitude`` (A).

The count planned (repetitions or cycles) stays: the cycles left run with the new settings.
A custom routine plays its table as recorded and has nothing to change. The new settings
are checked by the session configuration's own rules (field, range, unit), then the whole
session is planned with them — the ROM fit, the lead-out — so a change that no session
could start with is refused the same way, before anything reaches the loop.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from exocore.routines.acl import PAPER_CYCLE
from exocore.runtime.loop import RoutineChange
from exocore.runtime.samples import LEG_CODES
from exocore.runtime.session_runtime import RuntimeConfig, build_leg_parts
from exocore.session.config import CYCLE_RANGE, GAIT_PERIOD
from exocore.validation import ConfigError, check_range

_KIND = {"acl": "an ACL", "gait": "a gait"}

#: The settings a change may carry, per routine.
ADJUSTABLE: dict[str, tuple[str, ...]] = {"acl": ("cycle_duration", "rom_scale"),
                                          "gait": ("cycle_duration", "amplitude")}


def adjusted_config(config: RuntimeConfig, changes: Mapping[str, Any]) -> RuntimeConfig:
    """``config`` with ``changes`` to its session's routine settings; ConfigError naming
    the field (and its range) for a setting that may not change, or a value out of range,
    or a change that no session could be planned with."""
    sess = config.session
    if sess.routine_table is not None:
        raise ConfigError("routine", "a custom routine plays its table as recorded: nothing "
                                     "of it changes during the session")
    allowed = ADJUSTABLE[sess.routine]
    if not changes:
        raise ConfigError("changes", f"nothing to change: give one of {', '.join(allowed)}")
    for name in changes:
        if name not in allowed:
            raise ConfigError(name, f"{name} cannot change during {_KIND[sess.routine]} "
                                    f"session; what can: {', '.join(allowed)}")
    values = dict(changes)
    if "cycle_duration" in values:  # the routine's own range, not the field's wider one
        check_range("cycle_duration", values["cycle_duration"], *CYCLE_RANGE[sess.routine],
                    "s")
    if "rom_scale" in values:
        values["rom_scale"] = tuple(values["rom_scale"])
    session = dataclasses.replace(sess, **values)  # checked by SessionConfig.__post_init__
    new = dataclasses.replace(config, session=session)
    build_leg_parts(new)  # plans as a new session would (the ROM fit, both legs)
    return new


def routine_change(config: RuntimeConfig, from_cycle: int) -> RoutineChange:
    """The loop's change to ``config``'s routine (already adjusted), from cycle
    ``from_cycle`` (0-based: the cycles run before it) on."""
    parts, plan = build_leg_parts(config)
    legs = tuple(LEG_CODES[lp.leg] for lp in plan.legs)
    return RoutineChange(legs, tuple(p.trajectory.routine for p in parts), from_cycle)


def changed_settings(before: RuntimeConfig, after: RuntimeConfig) -> dict[str, Any]:
    """{setting: [before, after]} of the routine settings that differ (SI)."""
    out: dict[str, Any] = {}
    for name in ADJUSTABLE[before.session.routine]:
        a, b = _setting(before, name), _setting(after, name)
        if a != b:
            out[name] = [_plain(a), _plain(b)]
    return out


def _setting(config: RuntimeConfig, name: str) -> Any:
    """A routine setting as the session runs it (a cycle left to the routine's default
    resolved to that default)."""
    value = getattr(config.session, name)
    if name == "cycle_duration" and value is None:
        return PAPER_CYCLE if config.session.routine == "acl" else GAIT_PERIOD
    return value


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [float(v) for v in value]
    return None if value is None or (isinstance(value, float) and math.isnan(value)) \
        else value


__all__ = ["ADJUSTABLE", "adjusted_config", "changed_settings", "routine_change"]
