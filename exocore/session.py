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

The hybrid with a user (see tests/test_session_plants.py): its gains get the cuffs' joint
damping as ``coupling_damping`` unless the configuration sets it
(:func:`exocore.controllers.hybrid.cuff_joint_damping` — the force-rate condition
c·K2·B_n ≤ κ* of hybrid.py: the cuffs' ≈ 46 N·m·s/rad at the hip made the massless-spring
K2* = 30 1/s diverge), and the ESO is told the measured interaction torque
(``simulate(..., eso_interaction=True)`` whenever :func:`nominal_is_exoskeleton`: the
exoskeleton's links are its model and the user's torque acts on them; told only τ, it
lagged and the hybrid diverged even with a passive user). So it runs on the clinical
``encoder`` sensor at its defaults; the model-free ``observer`` still cannot include F and
a warning is logged. Paper 001's ANTSMC with the lumped model chatters the light
exoskeleton links against the cuffs (its gains assume the leg's inertia is rigidly
attached).
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Literal

import numpy as np

from exocore.anthropometry import BodyMeasurements, segment
from exocore.catalogue import Catalogue, builtin_catalogue, default_catalogue
from exocore.config import (
    Document,
    check_fields,
    param,
    prefixed,
)
from exocore.controllers import hybrid
from exocore.controllers.base import CompiledController
from exocore.controllers.spec import CONTROLLER_NAME
from exocore.disturbances import PaperDisturbance, SpasmPulses, TabulatedDisturbance
from exocore.metrics import leg_metrics, metrics_document, window_mask
from exocore.models import gait_hip_knee, knee_ankle
from exocore.models.device import DeviceSpec
from exocore.models.joint_effects import (
    CompiledPlant,
    Delays,
    JointEffects,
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
from exocore.routines.compiled import session_reference
from exocore.routines.force_reference import (
    ForceReference,
    GaitInteractionProfile,
    TabulatedProfile,
    aux_reference,
)
from exocore.routines.gait import GaitTrajectory
from exocore.routines.table import TabulatedRoutine, check_table
from exocore.simulator import (
    Disturbance,
    SensorConfig,
    SimulationConfig,
    SimulationResult,
    simulate,
)
from exocore.tables import MAX_TORQUE as MAX_FORCE_TABLE_TORQUE
from exocore.validation import (
    ConfigError,
    check_range,
)

log = logging.getLogger(__name__)

ROUTINES = ("acl", "gait")
LEGS = ("left", "right", "both")
DISTURBANCES = ("none", "paper", "spasm", "table")
PLANTS = ("rigid", "sea")
USERS = ("none", "follow", "resist", "intention", "spasm")
FORCE_REFERENCES = ("none", "gait", "table")
#: Where the session straps the cuffs, as a fraction of each link's length (mid-thigh and
#: mid-shank on the gait device, mid-calf and mid-foot on the knee–ankle one): the devices'
#: cuffs sit on the segments' fleshy middles, and a fraction adapts to the patient's limbs.
CUFF_FRACTION = 0.5
NOMINAL_MODELS = ("auto", "lumped", "exoskeleton")
#: Controllers whose law compensates the measured interaction torque F (paper 002's hybrid,
#: τ = M0 a + C0 q̇ + g0 + B0 q̇ − F): F already carries the user's leg, so their nominal
#: model must be the exoskeleton's links alone — with the lumped model the leg would be
#: counted twice and M0 would be ~17× the inertia the motor actually drives (gait device).
INTERACTION_COMPENSATING = frozenset({hybrid.NAME})


#: Sensor models by name. ``encoder`` (clinical default): what the AMT203 gives — 12-bit
#: position with 0.2 mrad noise — with velocity and acceleration from the extended-state
#: observer (nominal model + applied torque, 50 rad/s). ``quantised``: 12-bit position with
#: exact velocity and acceleration (a tachometer and accelerometer stand-in). ``observer``:
#: the encoder with a model-free tracking observer, kept to show why the model matters
#: (THOSMC's surface needs ë; lagging ë breaks its sliding). ``ideal``: the papers' runs.
SENSOR_PRESETS: dict[str, SensorConfig] = {
    "ideal": SensorConfig(),
    "quantised": SensorConfig(encoder_bits=12),
    "encoder": SensorConfig(position_noise=2e-4, encoder_bits=12, estimator="eso",
                            observer_bandwidth=50.0),
    "observer": SensorConfig(position_noise=2e-4, encoder_bits=12, estimator="observer",
                             observer_bandwidth=50.0),
}

ROUTINE_DEVICES: dict[str, DeviceSpec] = {"acl": knee_ankle.DEVICE, "gait": gait_hip_knee.DEVICE}
#: [s] the gait period when the configuration gives none.
GAIT_PERIOD = 6.0
#: Each routine's default controller: the first of its report card by the rule of
#: :mod:`exocore.lab.report_card` (why: ``DEFAULT_REASONS`` there, ``exoconsole controllers``).
DEFAULT_CONTROLLER = {"acl": "hybrid", "gait": "antsmc"}
#: The controller of each paper's own experiment (``paper_config``'s default).
PAPER_CONTROLLER = {"acl": "thosmc", "gait": "antsmc"}

#: The conditions each paper leaves open, fixed once (the "paper protocol").
PAPER_PROTOCOLS: dict[str, dict[str, Any]] = {
    "acl": {
        "source": "paper 000 §6.1",
        "plant": "Table 3 as printed (base pitch 0: eq. 3's g(q) with the thigh along gravity)",
        "nominal_model": "the plant (the paper states no model error for this simulation)",
        "gains": "Table 4, evaluated in degrees, with K raised to diag(5000, 5000) °/s³",
        "q0_deg": [-90.0, 0.0],
        "repetitions": 3,
        "cycle_duration": PAPER_CYCLE,
        "ankle": "our designed ankle routine (the paper omits its coefficients); it starts at "
                 "35°, so q2(0) = 0 begins 35° off the reference",
        "window": "whole run",
    },
    "gait": {
        "source": "paper 001 §5.1, Table III",
        "plant": "Table II",
        "nominal_model": "Table II with ±20% on m, lc, I (signs seeded, reported)",
        "disturbance": "d(t) = [0.72 sin 10t sin t, 0.55 sin 25t cos 2t] N·m",
        "q0": [-0.1, -0.1],
        "amplitude": 1.0,
        "period": 2.0 * math.pi,
        "ramp_time": 9.0,
        "cycles": 5,
        "window": "whole run",
        "why": "A = 1 is the recorded gait; period 2π s makes the fit's phase p the time in "
               "seconds; the amplitude ramps from 0 over 9 s (the paper's experiment) so the "
               "reference starts at the standing pose that q(0) = [−0.1, −0.1] is near",
    },
}


@dataclass(frozen=True, slots=True)
class Patient:
    """The patient profile a session needs (SI; angles are clinical, in radians)."""

    body_mass: float = param(75.0, 20.0, 250.0, "kg", "body mass")
    height: float = param(1.75, 1.0, 2.3, "m", "stature")
    sex: Literal["male", "female"] = param("male", doc="sex (selects de Leva's segment table)")
    link_lengths: tuple[float, float] | None = param(
        None, 0.1, 0.7, "m", "device adjustments set to the patient's limbs: (calf, foot) on "
        "the knee–ankle device, (thigh, shank) on the gait device; null: from the height")
    rom_min: tuple[float, float] | None = param(
        None, -math.pi, math.pi, "rad", "measured ROM lower end per joint, clinical; null: the "
        "device's")
    rom_max: tuple[float, float] | None = param(
        None, -math.pi, math.pi, "rad", "measured ROM upper end per joint, clinical; null: the "
        "device's")

    def __post_init__(self) -> None:
        check_fields(self)
        BodyMeasurements(self.body_mass, self.height, self.sex)  # validates the three
        if self.rom_min is not None and self.rom_max is not None:
            for i in range(2):
                if not self.rom_min[i] < self.rom_max[i]:
                    raise ConfigError(f"rom_min[{i}]", f"rom_min[{i}] must be below rom_max[{i}]")

    @property
    def body(self) -> BodyMeasurements:
        return BodyMeasurements(self.body_mass, self.height, self.sex)


_PAIR = tuple[float, float]
_TABLE = tuple[tuple[float, float, float], ...]
#: [s] the routine's cycle (ACL cycle, gait period) each routine accepts.
CYCLE_RANGE = {"acl": (8.0, 120.0), "gait": (1.0, 60.0)}


@dataclass(frozen=True, slots=True)
class SessionConfig(Document):
    """A simulated (or runtime) therapy session: routine, controller, patient, plant."""

    routine: Literal["acl", "gait"] = param(
        "acl", doc="the routine: seated ACL leg extension (knee–ankle device) or gait")
    controller: str = param("thosmc", doc="a name in the controller catalogue (built-in or "
                                          "plug-in)")
    gains: dict[str, Any] = param(
        factory=dict, doc="overrides of the controller's default gains: name → number, "
                          "true/false, or a list (one value per joint)")
    legs: Literal["left", "right", "both"] = param("right", doc="the affected leg, or both")
    patient: Patient = param(factory=Patient, doc="the patient profile")
    repetitions: int = param(3, 1, 1000, "", "ACL cycles / gait cycles, unless duration is "
                                             "given")
    duration: float | None = param(None, 0.1, 36000.0, "s", "routine duration (overrides "
                                                             "repetitions); null: repetitions")
    cycle_duration: float | None = param(
        None, 1.0, 120.0, "s", "ACL cycle (8–120 s) or gait period (1–60 s); null: the "
                                "routine's default")
    amplitude: float = param(0.6, 0.0, 1.0, "", "gait amplitude A")
    ramp_time: float = param(9.0, 0.0, 120.0, "s", "gait amplitude ramp")
    rom_scale: _PAIR = param((1.0, 1.0), 0.0, 1.0, "", "ACL excursion scale per joint")
    rom_margin: float = param(math.radians(5.0), 0.0, math.radians(20.0), "rad",
                              "braking zone kept free at each ROM end")
    start_pose: _PAIR | None = param(None, -math.pi, math.pi, "rad",
                                     "measured start pose, clinical; null: near the routine's "
                                     "first point")
    lead_in: float | None = param(None, 0.0, 600.0, "s", "lead-in duration; null: from the "
                                                          "distance (≤ 30 °/s peak, ≥ 2 s)")
    lead_out: float | None = param(None, 0.0, 600.0, "s", "lead-out duration; null: from the "
                                                            "distance")
    uncertainty: float = param(0.2, 0.0, 0.5, "", "nominal-model error fraction")
    seed: int = param(0, 0, 2**63 - 1, "", "seed of every random number of the session")
    disturbance: Literal["none", "paper", "spasm", "table"] = param(
        "none", doc="external torque d(t): none, the paper's, seeded spasms, or a table")
    disturbance_table: _TABLE | None = param(
        None, doc="rows (t [s], d1 [N·m], d2 [N·m]) for disturbance = 'table'")
    sensor: SensorConfig = param(factory=lambda: SENSOR_PRESETS["encoder"],
                                 doc="how the controller sees the plant")
    dt: float = param(1e-3, 1e-5, 0.02, "s", "control period")
    substeps: int = param(1, 1, 100, "", "RK4 steps per control period")
    paper_conditions: bool = param(False, doc="run the paper's own numerical experiment")
    window_start: float | None = param(None, 0.0, 36000.0, "s",
                                       "start of the metrics window; null: the routine's")
    # --- the plant (module docstring); every default is the rigid lumped model ------------
    plant: Literal["rigid", "sea"] = param("rigid", doc="rigid links or series elastic joints")
    sea: SeaParams | None = param(None, doc="plant = 'sea' only; null: paper 001 §6.2's")
    effects: JointEffects = param(factory=JointEffects, doc="joint friction and backlash")
    delays: Delays = param(factory=Delays, doc="sensing and actuation delays")
    user: Literal["none", "follow", "resist", "intention", "spasm"] = param(
        "none", doc="the virtual user's behaviour (none: the leg is lumped into the links)")
    user_stiffness: _PAIR | None = param(
        None, 0.0, 2000.0, "N·m/rad", "K_h of a resisting / intending user; null: the "
        "behaviour's default (resist (40, 20), intention (80, 40))")
    user_damping: _PAIR | None = param(
        None, 0.0, 200.0, "N·m·s/rad", "D_h of a resisting / intending user; null: the "
        "behaviour's default (resist (2, 1), intention (8, 4))")
    user_gravity_support: float = param(1.0, 0.0, 1.0, "",
                                        "share of its own limb weight the user carries")
    intention_amplitude: float = param(1.0, 0.0, 1.5, "", "intended excursion / the routine's")
    intention_phase: float = param(0.0, -math.pi, math.pi, "rad",
                                   "lead of the intended motion, in cycle phase")
    spasm_rate: float = param(0.1, 0.0, 10.0, "1/s", "mean rate of the user's spasms "
                                                      "(Poisson, seeded)")
    spasm_amplitude: _PAIR = param((4.0, 1.5), -100.0, 100.0, "N·m",
                                   "peak of each spasm pulse per joint")
    cuffs: CuffParams | None = param(None, doc="null: at CUFF_FRACTION of each link, default "
                                               "stiffness and damping")
    force_reference: Literal["none", "gait", "table"] = param(
        "none", doc="interaction-torque reference F* for the controller's aux slots")
    force_table: _TABLE | None = param(
        None, doc="rows (t [s] from the session start, F1 [N·m], F2 [N·m]) for "
                  "force_reference = 'table', human on exoskeleton, model coordinates")
    force_participation: float = param(0.08, 0.0, 1.0, "", "κ of the gait interaction profile")
    routine_table: _TABLE | None = param(
        None, doc="a custom routine played instead of the routine's own on its device: rows "
                  "(t [s], q1 [rad], q2 [rad]) of clinical angles sampled uniformly at 20–500 "
                  "Hz (exocore.routines.table); played as recorded (never scaled), "
                  "repetitions times (a repeated table must end where it starts); it must "
                  "fit the effective ROM")
    nominal_model: Literal["auto", "lumped", "exoskeleton"] = param(
        "auto", doc="the controller's nominal model: lumped (exoskeleton + patient), "
                    "exoskeleton (its own links; needs a user), or auto (the exoskeleton's "
                    "for a controller compensating the measured interaction torque)")

    def __post_init__(self) -> None:
        check_fields(self)
        if self.cycle_duration is not None:
            lo, hi = CYCLE_RANGE[self.routine]
            check_range("cycle_duration", self.cycle_duration, lo, hi, "s")
        if (self.disturbance == "table") != (self.disturbance_table is not None):
            raise ConfigError("disturbance_table", "disturbance_table is given exactly when "
                                                   "disturbance = 'table'")
        if self.disturbance_table is not None:
            self.tabulated_disturbance()  # validates times and torques
        self._check_plant()
        self._check_gains()
        if self.routine_table is not None:
            self._check_table()

    def _check_table(self) -> None:
        """A custom routine's table (:func:`exocore.routines.table.check_table`) and the
        options it leaves no meaning to."""
        assert self.routine_table is not None
        if self.paper_conditions:
            raise ConfigError("routine_table", "the paper's conditions run the paper's "
                                               "routine: routine_table must be null")
        if self.duration is not None:
            raise ConfigError("duration", "a custom routine lasts as long as its table "
                                          "(times repetitions): duration must be null")
        if self.legs == "both":
            raise ConfigError("legs", "a custom routine's table drives one leg: legs must "
                                      "be 'left' or 'right'")
        check_table(self.routine_table, ROUTINE_DEVICES[self.routine].joint_names,
                    self.repetitions)

    def tabulated_routine(self) -> TabulatedRoutine | None:
        """The custom routine of ``routine_table`` on the session's device (None without)."""
        if self.routine_table is None:
            return None
        device = ROUTINE_DEVICES[self.routine]
        times, clinical = check_table(self.routine_table, device.joint_names,
                                      self.repetitions)
        return TabulatedRoutine(times, device.to_model(clinical), self.repetitions)

    def _check_gains(self) -> None:
        """Each gain override is a number, a bool or a list of numbers; a built-in controller's
        are checked against its gains now (a plug-in's against the catalogue it is resolved
        in: :meth:`check_catalogue`, called by :func:`exocore.config.from_dict`, and by
        :func:`build_session`). The name is looked up among the built-ins only, so
        validating a configuration never scans the installed plug-ins."""
        if not CONTROLLER_NAME.match(self.controller):
            raise ConfigError("controller", f"controller = {self.controller!r} is not a "
                                            "controller name (lower-case letters, digits, '_')")
        # Lists (from JSON) become tuples so a stored configuration equals the one it was
        # made from; the gains class then checks each one's type and range.
        gains: dict[str, Any] = {}
        for k, v in self.gains.items():
            if isinstance(v, (list, tuple)):
                # Numbers as floats (as they are stored); anything else is refused below.
                v = tuple(float(x) if isinstance(x, (int, float)) and not isinstance(x, bool)
                          else x for x in v)
            elif not isinstance(v, (bool, int, float)):
                raise ConfigError(f"gains.{k}", f"gains.{k} must be a number, true/false or a "
                                                f"list of numbers, got {v!r}")
            gains[k] = v
        object.__setattr__(self, "gains", gains)
        builtin = builtin_catalogue()
        if self.controller in builtin.specs:
            self.check_catalogue(builtin)

    def check_catalogue(self, catalogue: Catalogue | None) -> None:
        """Resolve the controller against ``catalogue`` (None: the built-ins) and check the
        gain overrides against its gains; errors name ``controller`` or ``gains.<name>``."""
        spec = (catalogue or builtin_catalogue()).get(self.controller)
        try:
            spec.gains(self.gains, self.paper_conditions)
        except ConfigError as err:
            raise prefixed(err, "gains") from err

    def _check_plant(self) -> None:
        """The plant, user and force-reference options (refused naming the field)."""
        if self.sea is not None and self.plant != "sea":
            raise ConfigError("sea", "sea parameters are given only with plant = 'sea'")
        if self.effects.backlash.enabled and self.plant != "sea":
            raise ConfigError("effects.backlash", "backlash needs the motor as its own body: "
                                                  "it is modelled with plant = 'sea' only")
        if self.sensor.measure == "motor" and self.plant != "sea":
            raise ConfigError("sensor.measure", "measure = 'motor' reads the motor encoders "
                                                "of series elastic joints: it needs "
                                                "plant = 'sea'")
        if self.user != "none" and self.paper_conditions:
            raise ConfigError("user", "a virtual user is the patient's own leg, split out of "
                                      "the session's patient model; the paper's conditions "
                                      "lump it into the links (user must be 'none')")
        for name in ("user_stiffness", "user_damping"):
            value = getattr(self, name)
            if value is None:
                continue
            if self.user not in ("resist", "intention"):
                raise ConfigError(name, f"{name} applies to user = 'resist' or 'intention' "
                                        f"(user = {self.user!r})")
        if self.cuffs is not None and self.user == "none":
            raise ConfigError("cuffs", "cuffs are given only with a user")
        if self.force_reference == "gait" and self.routine != "gait":
            raise ConfigError("force_reference", "force_reference = 'gait' is the gait "
                                                 "cycle's interaction profile: it needs "
                                                 "routine = 'gait' (use a table otherwise)")
        if (self.force_reference == "table") != (self.force_table is not None):
            raise ConfigError("force_table", "force_table is given exactly when "
                                             "force_reference = 'table'")
        if self.force_table is not None:
            for i, row in enumerate(self.force_table):
                for j in (1, 2):
                    check_range(f"force_table[{i}][{j}]", row[j], -MAX_FORCE_TABLE_TORQUE,
                                MAX_FORCE_TABLE_TORQUE, "N·m")
            self.tabulated_force()  # validates the times
        if self.nominal_model == "exoskeleton" and self.user == "none":
            raise ConfigError("nominal_model", "nominal_model = 'exoskeleton' leaves the "
                                               "patient's leg out of the model: it needs a "
                                               "user (the leg as its own body)")

    def tabulated_force(self) -> TabulatedProfile | None:
        """The force_table as a PCHIP :class:`TabulatedProfile` (None without a table)."""
        if self.force_table is None:
            return None
        try:
            return TabulatedProfile(np.array([r[0] for r in self.force_table]),
                                    np.array([(r[1], r[2]) for r in self.force_table]))
        except ConfigError as err:
            raise ConfigError("force_table", f"force_table: {err}") from err

    def tabulated_disturbance(self) -> TabulatedDisturbance | None:
        if self.disturbance_table is None:
            return None
        return TabulatedDisturbance(times=tuple(r[0] for r in self.disturbance_table),
                                    torques=tuple((r[1], r[2]) for r in self.disturbance_table))



    @classmethod
    def schema_extra(cls, catalogue: Catalogue | None) -> dict[str, Any]:
        """What :func:`exocore.config.json_schema` adds: each controller's gains (name,
        default, range, unit, doc) under ``x-controllers``, for the gains form."""
        return {"x-controllers": (catalogue or builtin_catalogue()).describe()}


def paper_config(routine: Literal["acl", "gait"], controller: str | None = None,
                 **overrides: Any) -> SessionConfig:
    """The configuration of the paper's own experiment for ``routine``."""
    proto = PAPER_PROTOCOLS[routine]
    base: dict[str, Any] = {
        "routine": routine, "controller": controller or PAPER_CONTROLLER[routine],
        "paper_conditions": True, "sensor": SensorConfig(), "lead_in": 0.0, "lead_out": 0.0,
    }
    if routine == "acl":
        base.update(repetitions=proto["repetitions"], uncertainty=0.0,
                    cycle_duration=proto["cycle_duration"], disturbance="none")
    else:
        base.update(repetitions=proto["cycles"], uncertainty=0.2, amplitude=proto["amplitude"],
                    cycle_duration=proto["period"], ramp_time=proto["ramp_time"],
                    disturbance="paper")
    base.update(overrides)
    return SessionConfig(**base)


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


def _default_lengths(routine: str, patient: Patient) -> tuple[float, float]:
    if patient.link_lengths is not None:
        return patient.link_lengths
    body = patient.body
    if routine == "acl":
        return segment(body, "shank").length, segment(body, "foot").length
    return segment(body, "thigh").length, segment(body, "shank").length


def _routine(config: SessionConfig, phase: float) -> Routine:
    table = config.tabulated_routine()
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
                      rom_high: np.ndarray, margin: float) -> None:
    """A custom routine inside the effective ROM (model coordinates, margin removed), or a
    :class:`ConfigError` naming the first row outside, in clinical degrees."""
    outside = routine.first_outside(rom_low, rom_high)
    if outside is None:
        return
    row, j, t, q = outside
    spec = device.joints[j]
    lo, hi = sorted(float(spec.to_clinical(x)) for x in (rom_low[j], rom_high[j]))
    raise ConfigError(
        f"routine_table[{row}][{j + 1}]",
        f"routine_table[{row}][{j + 1}] (t = {t:.3f} s): the custom routine takes the "
        f"{spec.name} to {math.degrees(float(spec.to_clinical(q))):.1f}°, outside the "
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


def nominal_is_exoskeleton(config: SessionConfig) -> bool:
    """Whether the controller's nominal model is the exoskeleton's own links (see
    ``SessionConfig.nominal_model``) rather than the lumped exoskeleton + patient model."""
    if config.nominal_model == "auto":
        return config.user != "none" and config.controller in INTERACTION_COMPENSATING
    return config.nominal_model == "exoskeleton"


def _split(config: SessionConfig) -> tuple[TwoLinkParams, TwoLinkParams]:
    """(exoskeleton links alone, the patient's leg) of the session's device."""
    body = config.patient.body
    lengths = _default_lengths(config.routine, config.patient)
    return (split_knee_ankle(body, *lengths) if config.routine == "acl"
            else split_gait(body, *lengths))


def _session_cuffs(config: SessionConfig) -> CuffParams:
    """The session's cuffs: ``config.cuffs``, or at :data:`CUFF_FRACTION` of each link."""
    lengths = _default_lengths(config.routine, config.patient)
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


def build_session(config: SessionConfig) -> SessionPlan:
    """Resolve a configuration into per-leg plans; raises :class:`ConfigError` when impossible."""
    device = ROUTINE_DEVICES[config.routine]
    legs = ("left", "right") if config.legs == "both" else (config.legs,)
    plans: list[LegPlan] = []
    for leg in legs:
        # In gait the contralateral leg runs half a cycle behind; "right" leads.
        phase = math.pi if (config.routine == "gait" and leg == "left"
                            and config.legs == "both") else 0.0
        routine = _routine(config, phase)
        if config.paper_conditions:
            plant = (knee_ankle.PAPER_PARAMS if config.routine == "acl"
                     else gait_hip_knee.PAPER_PARAMS)
            rom_low, rom_high = device.model_rom()
            fitted: Routine = routine
        else:
            lengths = _default_lengths(config.routine, config.patient)
            try:
                plant = (knee_ankle_model(config.patient.body, *lengths)
                         if config.routine == "acl"
                         else gait_model(config.patient.body, *lengths))
            except ConfigError as err:
                if config.patient.link_lengths is not None:
                    raise
                raise ConfigError("patient.link_lengths",
                                  f"{err} (estimated from the patient's height "
                                  f"{config.patient.height:.2f} m; measure the limbs and set "
                                  "patient.link_lengths)") from err
            rom_low, rom_high = _effective_rom(device, config.patient, config.rom_margin)
            if isinstance(routine, TabulatedRoutine):
                _check_table_fits(routine, device, rom_low, rom_high, config.rom_margin)
                fitted = routine  # played as recorded (exocore.routines.table)
            else:
                fitted = fit_into_rom(routine, rom_low, rom_high, device.joint_names)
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
        trajectory = SessionTrajectory(fitted, start, rest, lead_in, lead_out)
        index = len(plans)
        compiled, user, x0 = _leg_plant(config, plant, split, trajectory, config.seed + index)
        plans.append(LegPlan(leg, plant, controller, trajectory, x0, signs, rom_low, rom_high,
                             compiled, user, _force_reference(config, trajectory, phase)))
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


@dataclass(frozen=True, slots=True)
class SessionResult:
    plan: SessionPlan
    results: dict[str, SimulationResult]  # by leg
    metrics: dict[str, Any]

    def summary(self) -> dict[str, Any]:
        """The JSON document the CLI prints and the API returns."""
        cfg = self.plan.config
        legs = {}
        for lp in self.plan.legs:
            r = self.results[lp.leg]
            legs[lp.leg] = {
                "plant": lp.plant.to_dict(),
                "controller": lp.controller.describe(),
                "nominal_signs": lp.nominal_signs,
                "x0": lp.x0.tolist(),
                "effective_rom_model": {"low": lp.rom_low.tolist(), "high": lp.rom_high.tolist()},
                "lead_in": lp.trajectory.lead_in,
                "routine_duration": lp.trajectory.routine.duration,
                "lead_out": lp.trajectory.lead_out,
                "samples": int(r.t.size),
                "completed": r.completed,
                "diverged": r.diverged,
                "plant_kind": lp.plant_kind,
                "state_names": list(r.state_names),
            }
            if lp.user is not None:
                legs[lp.leg]["user"] = {
                    "behaviour": cfg.user,
                    "exoskeleton_links": lp.user.exo.to_dict(),
                    "leg": lp.user.user.leg.to_dict(),
                    "cuffs": asdict(lp.user.user.cuffs),
                }
        return {
            "config": cfg.to_dict(),
            "device": self.plan.device.name,
            "joints": list(self.plan.device.joint_names),
            "protocol": PAPER_PROTOCOLS[cfg.routine] if cfg.paper_conditions else None,
            "disturbance": (self.plan.disturbance.describe() if self.plan.disturbance
                            else {"kind": "none"}),
            "duration": self.plan.duration,
            "plant": {"kind": cfg.plant, "user": cfg.user,
                      "sea": (asdict(cfg.sea or SeaParams()) if cfg.plant == "sea" else None),
                      "measure": cfg.sensor.measure,
                      "friction": cfg.effects.friction.enabled,
                      "backlash": cfg.effects.backlash.enabled,
                      "delays": asdict(cfg.delays),
                      "force_reference": cfg.force_reference},
            "legs": legs,
            "metrics": self.metrics,
        }


def simulate_plan(plan: SessionPlan) -> dict[str, SimulationResult]:
    """Every leg's recorded samples: reference, closed loop, recording (no metrics)."""
    cfg = plan.config
    results: dict[str, SimulationResult] = {}
    sim = SimulationConfig(dt=cfg.dt, substeps=cfg.substeps, seed=cfg.seed, sensor=cfg.sensor,
                           delays=cfg.delays)
    for i, lp in enumerate(plan.legs):
        n = round(lp.trajectory.duration / cfg.dt) + 1
        t = np.arange(n) * cfg.dt
        # One compiled pass (routines/compiled.py); the papers' runs keep the NumPy reference
        # bit for bit (the two differ by an ulp during the gait's ramp, see there).
        ref = (lp.trajectory.evaluate(t) if cfg.paper_conditions
               else session_reference(lp.trajectory, t))
        aux = None if lp.force_reference is None else aux_reference(lp.force_reference, t)
        # Each leg's sensor noise is its own seeded stream. A controller modelling the
        # exoskeleton's own links has the ESO told the measured interaction torque (the
        # user's input to that model); every other run is the simulator's default.
        results[lp.leg] = simulate(lp.simulated_plant, lp.controller, ref, lp.x0,
                                   plan.device.torque_limits, replace(sim, seed=cfg.seed + i),
                                   plan.disturbance, aux_reference=aux,
                                   eso_interaction=lp.user is not None
                                   and nominal_is_exoskeleton(cfg))
    return results


def interaction_metrics(plan: SessionPlan, results: dict[str, SimulationResult]
                        ) -> dict[str, Any]:
    """Interaction torque (human on exoskeleton) per joint over the metrics window:
    ``peak`` = max |F|, ``rms`` = √mean F², ``mean`` = mean F [N·m] — of the true torque
    (what the cuffs carry), not the measured one."""
    joints: dict[str, dict[str, float]] = {}
    for lp in plan.legs:
        res = results[lp.leg]
        prefix = f"{lp.leg}_" if len(plan.legs) > 1 else ""
        upto = max(res.completed, 2)
        m = window_mask(res.t[:upto], *plan.window)
        f = res.interaction[:upto][m]
        for j, name in enumerate(plan.device.joint_names):
            col = f[:, j] if f.size else np.zeros(1)
            joints[f"{prefix}{name}"] = {
                "peak": float(np.abs(col).max()),
                "rms": float(math.sqrt(float(np.mean(col ** 2)))),
                "mean": float(col.mean()),
            }
    return {"what": "interaction torque, human on exoskeleton, per joint (model coordinates)",
            "units": {"peak": "N·m", "rms": "N·m", "mean": "N·m"}, "joints": joints}


def run_session(config: SessionConfig | SessionPlan) -> SessionResult:
    """Simulate every leg of a session and compute its metrics."""
    plan = config if isinstance(config, SessionPlan) else build_session(config)
    cfg = plan.config
    results = simulate_plan(plan)
    joints: dict[str, dict[str, float]] = {}
    for lp in plan.legs:
        res = results[lp.leg]
        prefix = f"{lp.leg}_" if len(plan.legs) > 1 else ""
        dev_lo, dev_hi = plan.device.model_rom()
        upto = max(res.completed, 2)
        joints.update(leg_metrics(
            res.t[:upto], res.error[:upto], res.tau_cmd[:upto], res.q[:upto],
            plan.device.torque_limits, dev_lo, dev_hi, cfg.rom_margin,
            plan.device.joint_names, plan.window, prefix))
    metrics = metrics_document(joints, plan.window, plan.window_name, cfg.rom_margin)
    if cfg.user != "none":
        metrics["interaction"] = interaction_metrics(plan, results)
    return SessionResult(plan, results, metrics)
