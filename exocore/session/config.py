"""What a session is: :class:`SessionConfig` and its :class:`Patient`, the sensor presets, the
routines' devices and default controllers, and the paper protocols.

Plain data: every field is declared with :func:`exocore.config.param` (default, range, unit,
doc), so ``to_dict``/``from_dict`` round-trip through JSON and the schema is published from
the same declarations. Turning a configuration into the parts that run is
:mod:`exocore.session.plan`'s; running it, :mod:`exocore.session.result`'s.
"""


from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from exocore.anthropometry import BodyMeasurements
from exocore.catalogue import Catalogue, builtin_catalogue
from exocore.config import (
    Document,
    check_fields,
    param,
    prefixed,
)
from exocore.controllers import hybrid
from exocore.controllers.spec import CONTROLLER_NAME
from exocore.disturbances import TabulatedDisturbance
from exocore.models import gait_hip_knee, knee_ankle
from exocore.models.device import DeviceSpec
from exocore.models.joint_effects import (
    Delays,
    JointEffects,
)
from exocore.models.sea import SeaParams
from exocore.models.virtual_user import (
    CuffParams,
)
from exocore.routines.acl import PAPER_CYCLE
from exocore.routines.force_reference import (
    TabulatedProfile,
)
from exocore.routines.table import (
    TWO_LEGS,
    TabulatedRoutine,
    check_table,
    leg_columns,
    table_legs,
)
from exocore.simulator import (
    SensorConfig,
)
from exocore.tables import MAX_TORQUE as MAX_FORCE_TABLE_TORQUE
from exocore.validation import (
    ConfigError,
    check_range,
)

ROUTINES = ("acl", "gait")
LEGS = ("left", "right", "both")
DISTURBANCES = ("none", "paper", "spasm", "table")
PLANTS = ("rigid", "sea")
USERS = ("none", "follow", "resist", "intention", "spasm")
FORCE_REFERENCES = ("none", "gait", "table")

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
#: A custom routine's rows: (t, q1, q2) for one leg or (t, q1_l, q2_l, q1_r, q2_r) for both
#: (:mod:`exocore.routines.table` checks the width).
_ROUTINE_TABLE = tuple[tuple[float, ...], ...]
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
    routine_table: _ROUTINE_TABLE | None = param(
        None, doc="a custom routine played instead of the routine's own on its device: rows "
                  "(t [s], q1 [rad], q2 [rad]) of one leg's clinical angles, or (t [s], "
                  "q1_left, q2_left, q1_right, q2_right [rad]) of each leg's own, sampled "
                  "uniformly at 20–500 Hz (exocore.routines.table); played as recorded "
                  "(never scaled), repetitions times (a repeated table must end where it "
                  "starts); each leg's must fit its effective ROM; legs = 'both' needs a "
                  "two-leg table")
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
        check_table(self.routine_table, ROUTINE_DEVICES[self.routine].joint_names,
                    self.repetitions)
        if self.legs == "both" and table_legs(self.routine_table) == 1:
            # Refused, not mirrored with a half-cycle shift (exocore.routines.table, "A
            # one-leg table does not drive both legs"): the other leg's motion would be
            # invented, not prescribed.
            raise ConfigError("legs", "legs = 'both' needs a two-leg routine_table, rows "
                                      "(t, q1_left, q2_left, q1_right, q2_right); this "
                                      "table has one leg's (t, q1, q2): give each leg's "
                                      "own columns, or set legs to 'left' or 'right'")

    def tabulated_routine(self, leg: str | None = None) -> TabulatedRoutine | None:
        """The custom routine of ``routine_table`` for ``leg`` (default: the session's one
        leg) on the session's device (None without a table): a two-leg table's columns of
        that leg, a one-leg table's whatever the leg."""
        if self.routine_table is None:
            return None
        leg = leg or self.legs
        if leg not in TWO_LEGS:
            raise ValueError(f"tabulated_routine needs one leg ('left' or 'right'), got "
                             f"{leg!r}")
        device = ROUTINE_DEVICES[self.routine]
        times, clinical = check_table(self.routine_table, device.joint_names,
                                      self.repetitions)
        n_legs = table_legs(self.routine_table)
        columns = leg_columns(n_legs, leg)
        own = clinical[:, columns.start - 1:columns.stop - 1]
        return TabulatedRoutine(times, device.to_model(own), self.repetitions)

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


def nominal_is_exoskeleton(config: SessionConfig) -> bool:
    """Whether the controller's nominal model is the exoskeleton's own links (see
    ``SessionConfig.nominal_model``) rather than the lumped exoskeleton + patient model."""
    if config.nominal_model == "auto":
        return config.user != "none" and config.controller in INTERACTION_COMPENSATING
    return config.nominal_model == "exoskeleton"

