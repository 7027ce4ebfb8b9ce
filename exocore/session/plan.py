"""Plan building: :func:`build_session` turns a :class:`~exocore.session.config.SessionConfig`
into the concrete parts of each leg — plant, controller, trajectory, start state — and refuses
an impossible configuration before anything runs.

The plant (every option off by default, so a default configuration runs the rigid lumped
model exactly as before, bit for bit):

* ``plant = "sea"``: series elastic joints (:mod:`exocore.models.sea`, paper 001 §6.2), the
  link model on the motor's springs; ``sea`` = None takes :class:`SeaParams`' defaults
  (§6.2's 10 / 30 N·m/° and the documented motor assumptions) for either device — paper 001
  gives the only published springs, so the knee–ankle device gets them too. The start state
  is at rest with the springs wound to hold gravity (:func:`equilibrium_state`).
  ``sensor.measure = "motor"`` closes the loop on the motor encoders (SEA only);
* ``effects``: joint friction (at the joint of a rigid plant, on the motor of a SEA) and
  backlash (SEA only: it needs the motor as its own body); ``delays``: sensing and
  actuation delays in whole control periods;
* ``user``: a virtual user (:mod:`exocore.models.virtual_user`) — the exoskeleton's own links
  and the patient's de Leva segments split out of the lumped model (:func:`split_gait`,
  :func:`split_knee_ankle`; exoskeleton + user = the lumped model), strapped together by two
  cuffs (at :data:`CUFF_FRACTION` of each link, the model's default stiffness and damping,
  unless ``cuffs`` is given), started aligned (:func:`aligned_state`). The controller's
  nominal model (``nominal_model = "auto"``) stays the (perturbed) lumped one for a position
  controller — it is what the console knows, the leg strapped in; what the user does with
  its own leg is the plant's business — and becomes the exoskeleton's own links for a
  controller that compensates the measured interaction torque (the hybrid: its −F already
  carries the leg, the lumped model would count it twice). Behaviours (the main parameters
  in the configuration):
  ``follow`` (passive), ``resist`` (holds its start pose with ``user_stiffness`` /
  ``user_damping``), ``intention`` (its muscles track its own version of the session
  trajectory, see :class:`IntendedRoutine`), ``spasm`` (seeded torque pulses at
  ``spasm_rate``);
* ``force_reference``: the interaction-torque reference F*, Ḟ* put into the controller's aux
  slots (the hybrid controller tracks it in force mode): ``gait`` — the
  :class:`GaitInteractionProfile` aligned with the gait routine (its period, the leg's phase,
  its ramp, started at the end of the lead-in, scaled by the patient's body mass);
  ``table`` — ``force_table`` rows (t [s] from the session start, F1, F2 [N·m]), PCHIP.

With a user, :meth:`SessionResult.summary` adds ``metrics.interaction`` (peak |F|, RMS and
mean F per joint over the metrics window, of the true cuff torque) and every leg reports its
``plant_kind`` (``rigid``, ``sea``, ``rigid+effects``, ``sea+user:resist`` …).

The hybrid with a user (see tests/exocore/session/test_session_plants.py): its gains get the
cuffs' joint damping as ``coupling_damping`` unless the configuration sets it
(:func:`exocore.controllers.hybrid.cuff_joint_damping` — the force-rate condition
c·K2·B_n ≤ κ* of hybrid.py: the cuffs' ≈ 46 N·m·s/rad at the hip made the massless-spring
K2* = 30 1/s diverge), and the ESO is told the measured interaction torque
(``simulate(..., eso_interaction=True)`` whenever :func:`nominal_is_exoskeleton`: the
exoskeleton's links are its model and the user's torque acts on them; told only τ, it
lagged and the hybrid diverged even with a passive user). So it runs on the clinical
``encoder`` sensor at its defaults; the model-free ``observer`` still cannot include F and
a warning is logged. Paper 001's ANTSMC with the lumped model chatters the light
exoskeleton links against the cuffs (its gains assume the leg's inertia is rigidly
"""


from __future__ import annotations

import logging
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from exocore.anthropometry import segment
from exocore.catalogue import default_catalogue
from exocore.controllers import hybrid
from exocore.controllers.base import CompiledController
from exocore.disturbances import PaperDisturbance, SpasmPulses
from exocore.models import gait_hip_knee, knee_ankle
from exocore.models.device import DeviceSpec
from exocore.models.joint_effects import (
    CompiledPlant,
    rigid_plant,
)
from exocore.models.patient import gait_model, knee_ankle_model
from exocore.models.sea import SeaParams, equilibrium_state, sea_plant
from exocore.models.two_link import TwoLinkParams
from exocore.models.virtual_user import (
    Behaviour,
    CoupledModel,
    CuffParams,
    Follow,
    Intention,
    Resist,
    Spasm,
    VirtualUser,
    aligned_state,
    coupled_plant,
    split_gait,
    split_knee_ankle,
)
from exocore.routines.acl import PAPER_CYCLE, AclStraightLegExtension
from exocore.routines.base import (
    REF_WIDTH,
    Routine,
    SessionTrajectory,
    fit_into_rom,
    transition_duration,
)
from exocore.routines.force_reference import (
    ForceReference,
    GaitInteractionProfile,
)
from exocore.routines.gait import GaitTrajectory
from exocore.routines.table import TabulatedRoutine, leg_columns, table_legs
from exocore.session.config import (
    GAIT_PERIOD,
    PAPER_PROTOCOLS,
    ROUTINE_DEVICES,
    Patient,
    SessionConfig,
    nominal_is_exoskeleton,
)
from exocore.simulator import (
    Disturbance,
)
from exocore.validation import (
    ConfigError,
    check_range,
)

log = logging.getLogger(__name__)

#: Where the session straps the cuffs, as a fraction of each link's length (mid-thigh and
#: mid-shank on the gait device, mid-calf and mid-foot on the knee–ankle one): the devices'
#: cuffs sit on the segments' fleshy middles, and a fraction adapts to the patient's limbs.
CUFF_FRACTION = 0.5

@dataclass(frozen=True, slots=True)
class LegPlan:
    """Everything one leg's run needs, built and checked before the run.

    ``plant`` is the leg's link model (the lumped exoskeleton + patient model, or the paper's
    table): the rigid plant itself, and what the nominal model is drawn from. ``compiled`` is
    the plant actually simulated when it is not that rigid model (a SEA, friction, a coupled
    user); ``x0`` is the initial state of whichever is simulated (4 elements for the rigid
    plant, ``compiled.n_state`` otherwise).
    """

    leg: str
    plant: TwoLinkParams
    controller: CompiledController
    trajectory: SessionTrajectory
    x0: np.ndarray
    nominal_signs: dict[str, int]
    rom_low: np.ndarray  # [rad] effective ROM, model coordinates
    rom_high: np.ndarray
    compiled: CompiledPlant | None = None
    user: CoupledModel | None = None  # exoskeleton links, user's leg, cuffs, behaviour
    force_reference: ForceReference | None = None  # F*, Ḟ* for the controller's aux slots

    @property
    def simulated_plant(self) -> TwoLinkParams | CompiledPlant:
        return self.plant if self.compiled is None else self.compiled

    @property
    def plant_kind(self) -> str:
        """``rigid`` or ``sea``, with ``+effects`` / ``+user:<behaviour>`` when present."""
        return "rigid" if self.compiled is None else self.compiled.name


@dataclass(frozen=True, slots=True)
class SessionPlan:
    config: SessionConfig
    device: DeviceSpec
    legs: tuple[LegPlan, ...]
    disturbance: Disturbance | None
    window: tuple[float, float]
    window_name: str

    @property
    def duration(self) -> float:
        return self.legs[0].trajectory.duration


def default_gains(controller: str, paper: bool = False) -> Any:
    """Defaults: the papers' gains, except THOSMC's K (and, outside the paper's conditions,
    its model compensation), see :data:`exocore.catalogue.THOSMC_K`."""
    return default_catalogue().get(controller).default_gains(paper)


def make_controller(name: str, overrides: dict[str, Any], nominal: TwoLinkParams,
                    paper: bool = False) -> CompiledController:
    return default_catalogue().get(name).build(overrides, nominal, paper)


def controller_catalogue() -> dict[str, Any]:
    """Each controller's gains with defaults and valid ranges (for the CLI and the API)."""
    return default_catalogue().describe()


def default_lengths(routine: str, patient: Patient) -> tuple[float, float]:
    if patient.link_lengths is not None:
        return patient.link_lengths
    body = patient.body
    if routine == "acl":
        return segment(body, "shank").length, segment(body, "foot").length
    return segment(body, "thigh").length, segment(body, "shank").length


def _routine(config: SessionConfig, phase: float, leg: str) -> Routine:
    table = config.tabulated_routine(leg)
    if table is not None:
        return table
    if config.routine == "acl":
        cycle = _cycle(config)
        reps = config.repetitions
        if config.duration is not None:
            reps = max(1, math.ceil(config.duration / cycle - 1e-9))
        acl = AclStraightLegExtension(repetitions=reps, cycle_duration=cycle,
                                      rom_scale=config.rom_scale)
        return acl if config.duration is None else _Truncated(acl, config.duration)
    period = _cycle(config)
    cycles = config.repetitions
    if config.duration is not None:
        cycles = max(1, math.ceil(config.duration / period - 1e-9))
    gait = GaitTrajectory(amplitude=config.amplitude, period=period, cycles=cycles,
                          ramp_time=config.ramp_time, phase=phase)
    return gait if config.duration is None else _Truncated(gait, config.duration)


@dataclass(frozen=True, slots=True)
class _Truncated:
    """A routine cut at ``duration`` (a session asked for by time, not by repetitions)."""

    base: Routine
    cut: float

    @property
    def duration(self) -> float:
        return self.cut

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        return self.base.evaluate(t)


def _effective_rom(device: DeviceSpec, patient: Patient, margin: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Patient ROM ∩ device ROM, minus the braking margin, in model coordinates."""
    lo, hi = [], []
    for i, j in enumerate(device.joints):
        cmin = j.rom_min if patient.rom_min is None else max(j.rom_min, patient.rom_min[i])
        cmax = j.rom_max if patient.rom_max is None else min(j.rom_max, patient.rom_max[i])
        if cmin >= cmax:
            raise ConfigError(f"patient.rom_min[{i}]",
                              f"{j.name}: the patient's ROM ({math.degrees(cmin):.1f}° to "
                              f"{math.degrees(cmax):.1f}°) does not overlap the device's "
                              f"({math.degrees(j.rom_min):.1f}° to {math.degrees(j.rom_max):.1f}°)")
        if cmax - cmin <= 2.0 * margin:
            raise ConfigError(f"patient.rom_min[{i}]",
                              f"{j.name}: the range of motion {math.degrees(cmin):.1f}° to "
                              f"{math.degrees(cmax):.1f}° leaves no room once the "
                              f"{math.degrees(margin):.1f}° braking margin is kept free at "
                              "each end")
        a, b = j.model_rom(cmin + margin, cmax - margin)
        lo.append(a)
        hi.append(b)
    return np.array(lo), np.array(hi)


def _check_table_fits(routine: TabulatedRoutine, device: DeviceSpec, rom_low: np.ndarray,
                      rom_high: np.ndarray, margin: float, config: SessionConfig,
                      leg: str) -> None:
    """A custom routine inside ``leg``'s effective ROM (model coordinates, margin removed),
    or a :class:`ConfigError` naming the first row outside and that leg's column of the
    table, in clinical degrees."""
    outside = routine.first_outside(rom_low, rom_high)
    if outside is None:
        return
    row, j, t, q = outside
    spec = device.joints[j]
    assert config.routine_table is not None
    n_legs = table_legs(config.routine_table)
    column = leg_columns(n_legs, leg).start + j
    whose = f"the {leg} leg's " if n_legs == 2 else "the "
    lo, hi = sorted(float(spec.to_clinical(x)) for x in (rom_low[j], rom_high[j]))
    raise ConfigError(
        f"routine_table[{row}][{column}]",
        f"routine_table[{row}][{column}] (t = {t:.3f} s): the custom routine takes "
        f"{whose}{spec.name} to {math.degrees(float(spec.to_clinical(q))):.1f}°, outside the "
        f"effective ROM {math.degrees(lo):.1f}° to {math.degrees(hi):.1f}° (the patient's ∩ the "
        f"device's, minus the {math.degrees(margin):.1f}° braking margin at each end); a "
        "custom routine is played as recorded, never scaled")


def _rest_and_start(config: SessionConfig, device: DeviceSpec, routine: Routine,
                    rom_low: np.ndarray, rom_high: np.ndarray
                    ) -> tuple[tuple[float, float], tuple[float, float]]:
    """(start pose, rest pose) in model coordinates."""
    first = routine.evaluate(np.array([0.0]))[0, 0:2]
    rest = (float(first[0]), float(first[1]))
    if config.start_pose is not None:
        for i, j in enumerate(device.joints):
            check_range(f"start_pose[{i}]", config.start_pose[i], j.rom_min, j.rom_max, "rad")
        s = device.to_model(np.array(config.start_pose))
        return (float(s[0]), float(s[1])), rest
    # Default measured pose: a few degrees off the routine's first point, as after fitting,
    # kept inside the effective ROM (a measured start_pose may lie in the braking zone; the
    # lead-in then brings it out).
    offset = np.array([math.radians(5.0), math.radians(-5.0)])
    s = device.to_model(device.to_clinical(first) + offset)
    s = np.clip(s, rom_low, rom_high)
    return (float(s[0]), float(s[1])), rest


@dataclass(frozen=True, slots=True, eq=False)
class IntendedRoutine:
    """A user's own version of a routine: ``lead`` seconds ahead and its excursion scaled.

        r(t) = a + s·(q_d(t + lead) − a),   ṙ = s·q̇_d(t + lead),   r̈ = s·q̈_d(t + lead)

    with a = q_d(0), the routine's first point (the standing pose of a gait that ramps from
    zero, the rest pose of the ACL cycle — the poses the routines' own amplitude and
    ``rom_scale`` scale about). The routines are periodic series, so evaluating them past
    either end is defined (a gait's amplitude ramp holds at 0 before t = 0).
    """

    base: Routine
    scale: float  # [-]
    lead: float  # [s]

    @property
    def duration(self) -> float:
        return self.base.duration

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        anchor = self.base.evaluate(np.array([0.0]))[0, 0:2]
        out = np.array(self.base.evaluate(t + self.lead), dtype=float)
        out[:, 0:2] = anchor + self.scale * (out[:, 0:2] - anchor)
        out[:, 2:REF_WIDTH] *= self.scale
        return out


@dataclass(frozen=True, slots=True, eq=False)
class DelayedForceReference:
    """A force reference started at ``start`` [s]: F*(t) = base(t − start)."""

    base: ForceReference
    start: float  # [s]

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        return self.base.evaluate(np.asarray(t, dtype=float) - self.start)


def _cycle(config: SessionConfig) -> float:
    """[s] one cycle of the session's routine."""
    if config.cycle_duration is not None:
        return config.cycle_duration
    return PAPER_CYCLE if config.routine == "acl" else GAIT_PERIOD


def _behaviour(config: SessionConfig, trajectory: SessionTrajectory, total: float,
               seed: int) -> Behaviour:
    """The user's behaviour of ``config`` for one leg (its routine in ``trajectory``)."""
    support = config.user_gravity_support
    stiff: dict[str, Any] = {}
    if config.user_stiffness is not None:
        stiff["stiffness"] = config.user_stiffness
    if config.user_damping is not None:
        stiff["damping"] = config.user_damping
    if config.user == "resist":
        return Resist(gravity_support=support, **stiff)
    if config.user == "intention":
        lead = config.intention_phase / (2.0 * math.pi) * _cycle(config)
        intended = IntendedRoutine(trajectory.routine, config.intention_amplitude, lead)
        wish = SessionTrajectory(intended, trajectory.start_pose, trajectory.rest_pose,
                                 trajectory.lead_in, trajectory.lead_out)
        return Intention(wish, gravity_support=support, **stiff)
    if config.user == "spasm":
        return Spasm(SpasmPulses.random(total, seed, rate=config.spasm_rate,
                                        amplitude=config.spasm_amplitude),
                     gravity_support=support)
    return Follow(gravity_support=support)

def _split(config: SessionConfig) -> tuple[TwoLinkParams, TwoLinkParams]:
    """(exoskeleton links alone, the patient's leg) of the session's device."""
    body = config.patient.body
    lengths = default_lengths(config.routine, config.patient)
    return (split_knee_ankle(body, *lengths) if config.routine == "acl"
            else split_gait(body, *lengths))


def _session_cuffs(config: SessionConfig) -> CuffParams:
    """The session's cuffs: ``config.cuffs``, or at :data:`CUFF_FRACTION` of each link."""
    lengths = default_lengths(config.routine, config.patient)
    return config.cuffs or CuffParams(proximal_position=CUFF_FRACTION * lengths[0],
                                      distal_position=CUFF_FRACTION * lengths[1])


def _coupled_gains(config: SessionConfig,
                   split: tuple[TwoLinkParams, TwoLinkParams] | None) -> dict[str, Any]:
    """The gain overrides, with the cuffs' joint damping for a controller whose gains have a
    ``coupling_damping`` (the hybrid's force-rate condition c·K2·B_n ≤ κ*) when a user is
    strapped in and the configuration does not set it: the controller knows the cuffs the
    session straps on (:func:`exocore.controllers.hybrid.cuff_joint_damping`); and, outside
    paper conditions, the device's actuator limits as ``torque_limit`` (the hybrid's
    anti-windup)."""
    declared = {f.name for f in fields(default_gains(config.controller))}
    gains = dict(config.gains)
    if (split is not None and "coupling_damping" in declared
            and "coupling_damping" not in gains):
        gains["coupling_damping"] = hybrid.cuff_joint_damping(_session_cuffs(config),
                                                              split[0].l1)
    # The hybrid's anti-windup (its docstring) stops the integral at the device's limits;
    # paper conditions keep paper 002's law as printed (no limit).
    if ("torque_limit" in declared and "torque_limit" not in gains
            and not config.paper_conditions):
        gains["torque_limit"] = tuple(float(x) for x in
                                      ROUTINE_DEVICES[config.routine].torque_limits)
    return gains


def _leg_plant(config: SessionConfig, link: TwoLinkParams,
               split: tuple[TwoLinkParams, TwoLinkParams] | None,
               trajectory: SessionTrajectory, seed: int
               ) -> tuple[CompiledPlant | None, CoupledModel | None, np.ndarray]:
    """(simulated plant or None for the rigid model, the user's model, x0) of one leg."""
    start = trajectory.start_pose
    q0 = np.array(start, dtype=float)
    sea = (config.sea or SeaParams()) if config.plant == "sea" else None
    effects = config.effects
    if split is not None:
        exo, leg = split
        cuffs = _session_cuffs(config)
        behaviour = _behaviour(config, trajectory, trajectory.duration, seed)
        plant, model = coupled_plant(exo, VirtualUser(leg, cuffs, behaviour), sea, effects,
                                     start_pose=start)
        return plant, model, aligned_state(model, q0)
    if sea is not None:
        return sea_plant(link, sea, effects), None, equilibrium_state(link, sea, q0, effects)
    if effects.friction.enabled:
        return rigid_plant(link, effects), None, np.array([start[0], start[1], 0.0, 0.0])
    return None, None, np.array([start[0], start[1], 0.0, 0.0])


def _force_reference(config: SessionConfig, trajectory: SessionTrajectory,
                     phase: float) -> ForceReference | None:
    if config.force_reference == "gait":
        # The profile's mass scale is the patient's (the moments are per kg of body mass);
        # the profile accepts up to 200 kg, the patient model 250 kg.
        profile = GaitInteractionProfile(
            period=_cycle(config), phase=phase, body_mass=min(config.patient.body_mass, 200.0),
            participation=config.force_participation, ramp_time=config.ramp_time)
        return DelayedForceReference(profile, trajectory.lead_in)
    if config.force_reference == "table":
        return config.tabulated_force()
    return None


@dataclass(frozen=True, slots=True)
class _LegMotion:
    """One leg's routine fitted into its ROM, its plant and its poses (before the lead times
    are shared between the legs)."""

    leg: str
    phase: float
    plant: TwoLinkParams
    fitted: Routine
    rom_low: np.ndarray
    rom_high: np.ndarray
    start: tuple[float, float]
    rest: tuple[float, float]
    lead_in: float
    lead_out: float


def _leg_motion(config: SessionConfig, device: DeviceSpec, leg: str) -> _LegMotion:
    # In gait the contralateral leg runs half a cycle behind; "right" leads. (A custom
    # routine's legs play their own columns: the phase is not applied to a table.)
    phase = math.pi if (config.routine == "gait" and leg == "left"
                        and config.legs == "both") else 0.0
    routine = _routine(config, phase, leg)
    if config.paper_conditions:
        plant = (knee_ankle.PAPER_PARAMS if config.routine == "acl"
                 else gait_hip_knee.PAPER_PARAMS)
        rom_low, rom_high = device.model_rom()
        fitted: Routine = routine
    else:
        lengths = default_lengths(config.routine, config.patient)
        try:
            plant = (knee_ankle_model(config.patient.body, *lengths)
                     if config.routine == "acl"
                     else gait_model(config.patient.body, *lengths))
        except ConfigError as err:
            if config.patient.link_lengths is not None:
                raise
            raise ConfigError("patient.link_lengths",
                              f"{err} (estimated from the patient's height "
                              f"{config.patient.height:.2f} m; measure the "
                              f"{' and '.join(link.name for link in device.links)} and enter "
                              "them in the patient's profile, or patient.link_lengths in a "
                              "script)") from err
        # The patient's ROM is one per joint (Patient.rom_min/rom_max), the same for both
        # legs; each leg's routine is checked against it.
        rom_low, rom_high = _effective_rom(device, config.patient, config.rom_margin)
        if isinstance(routine, TabulatedRoutine):
            _check_table_fits(routine, device, rom_low, rom_high, config.rom_margin, config,
                              leg)
            fitted = routine  # played as recorded (exocore.routines.table)
        else:
            fitted = fit_into_rom(routine, rom_low, rom_high, device.joint_names)
    if config.paper_conditions:
        q0 = (np.radians(PAPER_PROTOCOLS["acl"]["q0_deg"]) if config.routine == "acl"
              else np.array(PAPER_PROTOCOLS["gait"]["q0"]))
        start = (float(q0[0]), float(q0[1]))
        rest = start
    else:
        start, rest = _rest_and_start(config, device, fitted, rom_low, rom_high)
    first = fitted.evaluate(np.array([0.0]))[0]
    last = fitted.evaluate(np.array([fitted.duration]))[0]
    s6 = np.zeros(6)
    s6[0:2] = start
    r6 = np.zeros(6)
    r6[0:2] = rest
    max_speed, minimum = math.radians(30.0), 2.0
    lead_in = (config.lead_in if config.lead_in is not None
               else transition_duration(s6, first, max_speed, minimum))
    lead_out = (config.lead_out if config.lead_out is not None
                else transition_duration(last, r6, max_speed, minimum))
    return _LegMotion(leg, phase, plant, fitted, rom_low, rom_high, start, rest, lead_in,
                      lead_out)


def build_session(config: SessionConfig) -> SessionPlan:
    """Resolve a configuration into per-leg plans; raises :class:`ConfigError` when impossible."""
    device = ROUTINE_DEVICES[config.routine]
    legs = ("left", "right") if config.legs == "both" else (config.legs,)
    motions = [_leg_motion(config, device, leg) for leg in legs]
    # Both legs share the longest lead-in and lead-out, so their routines start and end in
    # the same period (a two-leg custom table's legs start at different poses; the built-in
    # gait's legs start alike, and this changes nothing for it).
    lead_in = max(m.lead_in for m in motions)
    lead_out = max(m.lead_out for m in motions)
    plans: list[LegPlan] = []
    for m in motions:
        plant = m.plant
        split = _split(config) if config.user != "none" else None
        exo_nominal = split is not None and nominal_is_exoskeleton(config)
        model_of = split[0] if split is not None and exo_nominal else plant
        if exo_nominal and config.sensor.estimator == "observer" and not plans:
            # Measured (12 s gait, follow user): the hybrid holds the gait to 0.04° with
            # exact velocities and diverges with the model-free observer, which lags the
            # ~110 rad/s mode of the light exoskeleton links on the cuffs. The ESO is told
            # the measured interaction torque (simulate's eso_interaction) and holds it.
            log.warning("the %s controller's nominal model is the exoskeleton's links alone "
                        "(a user is present) while the sensor estimates velocity with the "
                        "model-free 'observer', which cannot include the measured "
                        "interaction torque: expect poor or unstable control; sensors "
                        "'encoder' (ESO), 'quantised' or 'ideal' hold it",
                        config.controller)
        if config.uncertainty > 0.0:
            nominal, signs = model_of.perturbed(config.uncertainty, config.seed)
        else:
            nominal, signs = model_of, {}
        controller = make_controller(config.controller, _coupled_gains(config, split),
                                     nominal, config.paper_conditions)
        trajectory = SessionTrajectory(m.fitted, m.start, m.rest, lead_in, lead_out)
        index = len(plans)
        compiled, user, x0 = _leg_plant(config, plant, split, trajectory, config.seed + index)
        plans.append(LegPlan(m.leg, plant, controller, trajectory, x0, signs, m.rom_low,
                             m.rom_high, compiled, user,
                             _force_reference(config, trajectory, m.phase)))
    total = plans[0].trajectory.duration
    disturbance: Disturbance | None = None
    if config.disturbance == "paper":
        disturbance = PaperDisturbance()
    elif config.disturbance == "spasm":
        disturbance = SpasmPulses.random(total, config.seed)
    elif config.disturbance == "table":
        disturbance = config.tabulated_disturbance()
    if config.paper_conditions:
        window, name = (0.0, total), "whole run"
    else:
        window, name = plans[0].trajectory.routine_window, "routine (lead-in and lead-out excluded)"
    if config.window_start is not None:
        if config.window_start >= window[1]:
            raise ConfigError("window_start", f"window_start = {config.window_start:g} s is not "
                                              f"before the window's end {window[1]:g} s")
        window, name = (config.window_start, window[1]), f"from {config.window_start:g} s"
    return SessionPlan(config, device, tuple(plans), disturbance, window, name)
