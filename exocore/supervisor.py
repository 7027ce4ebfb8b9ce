"""The safety supervisor: a pure function between the controller and the actuators.

Every control period the loop calls :func:`supervise` with the measurement, the reference,
the controller's command and the supervisor's previous state; it returns the torque that may
be sent and the new state. It reads no clock (time comes in), keeps no hidden state and
knows nothing of the controller, so a controller — built-in, plug-in or buggy — cannot talk
it out of its limits.

Torque shaping (:func:`shape_torque`), per joint, in this order:

1. rate: τ is kept within τ_prev ± ṙ·dt of the torque sent last period;
2. magnitude: |τ| ≤ τ_max, the stricter of the actuator's and the patient's cap;
3. range of motion: within the braking zone of width w before an end, torque pushing toward
   that end is scaled by the distance to it, d/w, and is zero at and past the end;
4. speed: above the joint's speed limit, torque that would accelerate it further (same sign
   as q̇) is zero.

Steps 2–4 only ever move τ toward zero, so the torque sent always lies in
[min(0, τ_prev − ṙ dt), max(0, τ_prev + ṙ dt)]: a limit may cut torque at once, nothing may
raise it faster than ṙ. When every limit holds with margin — inside the ROM and clear of the
braking zones, below the speed limit, |τ_cmd| ≤ τ_max and |τ_cmd − τ_prev| ≤ ṙ dt — the
command passes unchanged (bit for bit).

Protective stops (:func:`supervise`), latched with a :class:`~exocore.runtime.states.Fault`:
a non-finite or implausible reading (beyond the ROM by ``plausible_margin``) or a non-finite
speed estimate; a non-finite reference or command; a reading frozen while the reference
moves, or frozen while the torque sent and the nominal model say the joint must move (see
:func:`_frozen_joint`); tracking error above ``tracking_error`` for longer than
``tracking_time``; a joint faster than ``speed_fault_factor`` × its limit; bridge errors in a
row beyond ``bridge_error_budget``; missed deadlines in a row beyond ``overrun_budget``; one
period later than ``stall_time``; a joint's two position sensors disagreeing beyond
``redundancy_tolerance`` (see :func:`_disagreeing_joint`); no heartbeat for
``heartbeat_timeout`` while a real-time session drives the joints; the recorder's buffer
full. Faults stay latched in the returned state until :func:`acknowledge`.

Any number of joints: every per-joint tuple has one value per joint (two for one leg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from exocore.lifecycle import Fault
from exocore.validation import ConfigError, check_range

#: [rad/s] Below this a joint counts as at rest for the frozen-reading check: one count of
#: a 12-bit encoder (1.53 mrad) per ``frozen_window`` of 50 ms. A joint slower than this may
#: rightly show the same reading for a whole window.
FROZEN_REST_SPEED = 0.03
#: How many ``frozen_window`` a joint the moving stage still predicts moving stays in it.
FROZEN_MOVING_WINDOWS = 2.0
#: How many ``frozen_window`` the frozen-reading check waits, judging nothing, after a period
#: that ran a whole period or more late (see :func:`_frozen_watch`, *after a gap*).
FROZEN_GAP_WINDOWS = 2.0


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """The effective limits of one leg: the stricter of the device's and the patient's.

    Angles in model coordinates (those the controller uses), per joint.
    """

    rom_low: tuple[float, ...]  # [rad] hard ends: no outward torque past them
    rom_high: tuple[float, ...]  # [rad]
    braking_zone: float  # [rad] width before each end where outward torque tapers to zero
    max_speed: tuple[float, ...]  # [rad/s]
    torque_limit: tuple[float, ...]  # [N·m] min(actuator, patient cap)
    torque_rate: tuple[float, ...] = (2000.0, 2000.0)  # [N·m/s]
    tracking_error: float = math.radians(10.0)  # [rad] protective-stop threshold
    tracking_time: float = 0.5  # [s] …sustained this long
    speed_fault_factor: float = 1.5  # fault above this × max_speed
    plausible_margin: float = math.radians(15.0)  # [rad] beyond the ROM: sensor implausible
    stuck_time: float = 0.3  # [s] identical readings while the reference moves this long
    stuck_speed: float = 0.1  # [rad/s] the reference speed above which a joint must move
    bridge_error_budget: int = 3  # failed bridge transactions in a row before a fault
    overrun_budget: int = 5  # missed deadlines in a row before a fault
    stall_time: float = 0.05  # [s] a period this late is a stalled loop
    heartbeat_timeout: float = 1.0  # [s] (real-time sessions only)
    # A reading frozen while the joint must move: within ``frozen_window``
    # of the reading's last change, the motion the nominal model predicts from the speed
    # then and the torque sent since exceeds ``frozen_travel``. 10 mrad is 6.5 counts of a
    # 12-bit encoder and 2.5 times the most a normal ACL session predicted while its
    # counts stood still (4.0 mrad, 20 % model error); a joint at 0.33 rad/s (the ACL
    # ankle's peak) trips it in 30 ms.
    frozen_travel: float = 0.01  # [rad]
    frozen_window: float = 0.05  # [s]
    # Past the window, a joint whose reading has not changed is at rest, held by the torque
    # sent then; a departure of the torque from it moves the joint like a critically damped
    # pendulum: its gravity stiffness (from the model, ``u.rest_stiffness``) plus what the
    # tissues add, over its inertia, and never slower than ``frozen_rest_frequency`` (see
    # :func:`_frozen_watch`). The tissue term is counted only where gravity does not push
    # the joint away from its rest; 1 N·m/rad, less than a relaxed ankle's passive stiffness,
    # so the pendulum never holds a joint more firmly than a patient's tissues would.
    frozen_tissue_stiffness: float = 1.0  # [N·m/rad]
    frozen_rest_frequency: float = 0.5  # [Hz]
    # Redundant position sensing: per joint, how far its two position sensors may disagree
    # (backlash and compliance, or a series elastic joint's spring at the torque limit, plus
    # both sensors' accuracy); NaN where a joint has no second sensor. () — no joint has one
    # — reads as NaN per joint. A disagreement beyond it for ``disagree_periods`` periods in
    # a row, or for as many as fit in ``disagree_time`` if that is fewer, is
    # ``sensor_disagree`` (category 0): a few periods ride over one noisy read, and the
    # fault still comes within 10 ms at any rate. A missing second reading counts towards
    # ``disagree_periods`` only (see :func:`_disagreeing_joint`).
    redundancy_tolerance: tuple[float, ...] = ()  # [rad]
    disagree_periods: int = 3
    disagree_time: float = 0.01  # [s]

    @property
    def n_joints(self) -> int:
        return len(self.rom_low)

    def __post_init__(self) -> None:
        n = len(self.rom_low)
        if n < 1:
            raise ConfigError("rom_low", "rom_low needs one value per joint (at least one)")
        for name in ("rom_high", "max_speed", "torque_limit", "torque_rate"):
            if len(getattr(self, name)) != n:
                raise ConfigError(name, f"{name} needs one value per joint ({n}, as rom_low)")
        for i in range(n):
            check_range(f"rom_low[{i}]", self.rom_low[i], -2 * math.pi, 2 * math.pi, "rad")
            check_range(f"rom_high[{i}]", self.rom_high[i], self.rom_low[i] + 1e-3,
                        2 * math.pi, "rad")
            check_range(f"max_speed[{i}]", self.max_speed[i], 0.01, 20.0, "rad/s")
            check_range(f"torque_limit[{i}]", self.torque_limit[i], 0.0, 200.0, "N·m")
            check_range(f"torque_rate[{i}]", self.torque_rate[i], 1.0, 1e5, "N·m/s")
            span = self.rom_high[i] - self.rom_low[i]
            check_range("braking_zone", self.braking_zone, 0.0, span / 2.0, "rad")
        check_range("tracking_error", self.tracking_error, 1e-3, math.pi, "rad")
        check_range("tracking_time", self.tracking_time, 0.0, 10.0, "s")
        check_range("speed_fault_factor", self.speed_fault_factor, 1.0, 10.0)
        check_range("plausible_margin", self.plausible_margin, 0.0, math.pi, "rad")
        check_range("stuck_time", self.stuck_time, 0.01, 10.0, "s")
        check_range("stuck_speed", self.stuck_speed, 0.0, 10.0, "rad/s")
        check_range("bridge_error_budget", self.bridge_error_budget, 0, 1000)
        check_range("overrun_budget", self.overrun_budget, 0, 100000)
        check_range("stall_time", self.stall_time, 1e-4, 10.0, "s")
        check_range("heartbeat_timeout", self.heartbeat_timeout, 0.05, 600.0, "s")
        check_range("frozen_travel", self.frozen_travel, 1e-4, 1.0, "rad")
        check_range("frozen_window", self.frozen_window, 1e-3, 1.0, "s")
        check_range("frozen_tissue_stiffness", self.frozen_tissue_stiffness, 0.0, 1000.0,
                    "N·m/rad")
        check_range("frozen_rest_frequency", self.frozen_rest_frequency, 0.05, 20.0, "Hz")
        if not self.redundancy_tolerance:
            object.__setattr__(self, "redundancy_tolerance", (math.nan,) * n)
        if len(self.redundancy_tolerance) != n:
            raise ConfigError("redundancy_tolerance", f"redundancy_tolerance needs one value "
                                                      f"per joint ({n}, as rom_low; NaN: no "
                                                      f"second sensor)")
        for i, tol in enumerate(self.redundancy_tolerance):
            if not math.isnan(tol):
                check_range(f"redundancy_tolerance[{i}]", tol, 1e-5, 1.0, "rad")
        check_range("disagree_periods", self.disagree_periods, 1, 1000)
        check_range("disagree_time", self.disagree_time, 1e-4, 1.0, "s")

    def within_actuators(self, torque_limits: tuple[float, ...]) -> SafetyLimits:
        """These limits with each joint's torque limit no higher than ``torque_limits``
        (what a bridge declares its actuators can take)."""
        if len(torque_limits) != self.n_joints:
            raise ConfigError("torque_limits", f"torque_limits needs one value per joint "
                                               f"({self.n_joints})")
        torque = tuple(min(float(a), float(b)) for a, b in zip(self.torque_limit,
                                                                torque_limits, strict=True))
        return replace(self, torque_limit=torque)

    def with_redundancy(self, tolerance: tuple[float, ...]) -> SafetyLimits:
        """These limits with the second position sensors a bridge declares: ``tolerance``
        [rad] per joint, NaN where a joint has none (``()``: none has one)."""
        return replace(self, redundancy_tolerance=tuple(float(v) for v in tolerance))


@dataclass(frozen=True, slots=True)
class SupervisorState:
    """Everything the supervisor remembers between periods (explicit, so it replays)."""

    tau_prev: tuple[float, ...] = (0.0, 0.0)  # [N·m] torque sent last period
    tracking_since: float = math.nan  # [s] when the error first exceeded its limit (NaN: not)
    stuck_since: float = math.nan  # [s] when readings first stopped changing while moving
    q_prev: tuple[float, ...] = (math.nan, math.nan)  # [rad] last reading
    bridge_errors: int = 0  # in a row
    overruns: int = 0  # missed deadlines in a row
    fault: Fault = Fault.NONE  # latched
    fault_joint: int = -1  # the joint that tripped it (-1: none / not joint-specific)
    # The frozen-reading check, per joint: when the reading last changed [s] and the speed
    # [rad/s] and travel [rad] the nominal model predicts since then (NaN: not judging).
    changed_at: tuple[float, ...] = (math.nan, math.nan)
    predicted_speed: tuple[float, ...] = (math.nan, math.nan)
    predicted_travel: tuple[float, ...] = (math.nan, math.nan)
    model_bias: tuple[float, ...] = (math.nan, math.nan)  # [rad/s²] u.qdd_bias at the change
    detected: Fault = Fault.NONE  # what this period's inputs showed (whatever is latched)
    # [rad/s²] the model's acceleration when a joint was taken to be at rest (the window
    # passed with its reading unchanged): what held it there; NaN while not at rest.
    rest_accel: tuple[float, ...] = (math.nan, math.nan)
    # [rad/s] ∫ of the model's acceleration over the window so far: its mean at the
    # window's end is the rest acceleration (a sliding mode's chatter averages out of it).
    window_accel: tuple[float, ...] = (math.nan, math.nan)
    # Per joint, the periods in a row its two position sensors have disagreed beyond the
    # tolerance (0 for a joint with no second sensor).
    disagree_count: tuple[int, ...] = (0, 0)


@dataclass(frozen=True, slots=True)
class SupervisorInput:
    """One period's facts, as the loop saw them."""

    t: float  # [s] session time
    dt: float  # [s] control period
    q: tuple[float, ...]  # [rad] measured
    qd: tuple[float, ...]  # [rad/s] measured or estimated
    q_ref: tuple[float, ...]  # [rad]
    qd_ref: tuple[float, ...]  # [rad/s]
    tau_cmd: tuple[float, ...]  # [N·m] the controller's (or the hold law's) command
    tracking: bool = True  # the controller drives the joints along a reference (not idle,
    # not a stop's hold law): tracking, stuck and speed faults apply only then
    bridge_ok: bool = True  # this period's bridge transaction succeeded
    missed_deadline: bool = False  # this period started after its successor's deadline
    lateness: float = 0.0  # [s] how late this period started
    heartbeat_age: float = 0.0  # [s] since the last heartbeat
    heartbeat_required: bool = False  # a real-time session driving the joints
    recorder_overflow: bool = False
    calibrated: bool = True  # False for an unhomed device: its angles mean nothing yet
    # [rad/s²] the nominal model's acceleration under the torque sent last period, at this
    # reading and speed estimate; None while torque is off (nothing then says the joint
    # must move: an unpowered leg rests on its stops with unchanging counts).
    qdd_model: tuple[float, ...] | None = None
    # [rad/s²] the observer's estimate of what the nominal model misses (the extended state
    # of the extended-state observer); held from the reading's last change.
    qdd_bias: tuple[float, ...] | None = None
    # [rad/s²] each joint's acceleration from its own row of the nominal model under the
    # torque sent, the other joints moving as the observer estimates
    # (:func:`exocore.models.two_link.row_accelerations`): what the rest stage of the
    # frozen-reading check judges. None: ``qdd_model`` is used.
    qdd_row: tuple[float, ...] | None = None
    # [N·m/rad], [kg·m²] each joint's gravity stiffness and inertia with the other joint
    # held (:func:`exocore.models.two_link.row_stiffness`): the pendulum the rest stage
    # models. None: the pendulum of ``frozen_rest_frequency``.
    rest_stiffness: tuple[float, ...] | None = None
    rest_inertia: tuple[float, ...] | None = None
    # [rad] each joint's second position sensor (the motor side of a geared or series
    # elastic joint), NaN where it has none; None: no joint has one.
    q_redundant: tuple[float, ...] | None = None


def shape_torque(limits: SafetyLimits, q: tuple[float, ...], qd: tuple[float, ...],
                 tau_cmd: tuple[float, ...], tau_prev: tuple[float, ...],
                 dt: float) -> tuple[float, ...]:
    """The torque that may be sent [N·m], per the module docstring's steps 1–4.

    A non-finite command, reading or speed gives zero torque for that joint, and a period
    that is not a positive finite time (no rate limit can be computed) zero on every joint:
    cutting torque is always within the limits, raising it needs a known rate.
    """
    n = limits.n_joints
    out = [0.0] * n
    if not (dt > 0.0 and math.isfinite(dt)):
        return tuple(out)
    w = limits.braking_zone
    for j in range(n):
        t = tau_cmd[j]
        qj, vj = q[j], qd[j]
        if not (math.isfinite(t) and math.isfinite(qj) and math.isfinite(vj)):
            continue
        step = limits.torque_rate[j] * dt
        lo, hi = tau_prev[j] - step, tau_prev[j] + step
        t = lo if t < lo else hi if t > hi else t  # (1) rate
        lim = limits.torque_limit[j]
        t = -lim if t < -lim else lim if t > lim else t  # (2) magnitude
        # (3) ROM: scale torque toward an end by the distance to it over the zone.
        if t > 0.0:
            d = limits.rom_high[j] - qj
            if d <= 0.0:
                t = 0.0
            elif d < w:
                t *= d / w
        elif t < 0.0:
            d = qj - limits.rom_low[j]
            if d <= 0.0:
                t = 0.0
            elif d < w:
                t *= d / w
        # (4) speed: nothing that accelerates a joint already too fast. Signs are compared,
        # not the product: t·q̇ underflows to 0 for a subnormal t.
        if abs(vj) > limits.max_speed[j] and ((t > 0.0 and vj > 0.0) or (t < 0.0 and vj < 0.0)):
            t = 0.0
        out[j] = t
    return tuple(out)


def _nans(n: int) -> tuple[float, ...]:
    return (math.nan,) * n


def _fit(values: tuple[float, ...], n: int) -> tuple[float, ...]:
    """``values`` if it has one per joint, else NaN per joint (a fresh default state)."""
    return values if len(values) == n else _nans(n)


def _fit_counts(values: tuple[int, ...], n: int) -> tuple[int, ...]:
    """``values`` if it has one per joint, else 0 per joint (a fresh default state)."""
    return values if len(values) == n else (0,) * n


@dataclass(slots=True)
class _Watch:
    """This period's counters and timers (the parts of the state every period rewrites).

    Mutable on purpose: it is scratch built afresh by each :func:`_first_fault` call and
    never shared (the state it feeds, :class:`SupervisorState`, is frozen). Assigning a field
    costs about 50 ns where ``dataclasses.replace`` cost about 9 µs, three times a period:
    the supervisor was the largest part of a leg's period (``exoconsole bench loop``).
    """

    tracking_since: float
    stuck_since: float
    bridge_errors: int
    overruns: int
    changed_at: tuple[float, ...]
    predicted_speed: tuple[float, ...]
    predicted_travel: tuple[float, ...]
    model_bias: tuple[float, ...]
    rest_accel: tuple[float, ...]
    window_accel: tuple[float, ...]
    disagree_count: tuple[int, ...]


def _disagreeing_joint(limits: SafetyLimits, s: SupervisorState, u: SupervisorInput
                       ) -> tuple[int, tuple[int, ...]]:
    """(the first joint whose two position sensors disagree for long enough, or −1; each
    joint's periods in a row of disagreement).

    A joint with a second sensor (a finite ``redundancy_tolerance``) disagrees in a period
    when |q − q_redundant| is not within the tolerance — written so that a NaN or infinite
    second reading (a sensor lost) disagrees too. After ``disagree_periods`` such periods in
    a row, or sooner when one more period would take the run past ``disagree_time`` (a slow
    bridge: the fault must still come within it), the sensors are not trusted. A missing
    second reading ends the run by ``disagree_periods`` alone: on a slow bridge one late
    frame (a drive's TPDO that missed its period, which the bridge rides over for a few
    periods) is not yet a lost sensor, while two readings that differ are evidence at once;
    three missing in a row are a lost sensor at any rate. Judged in
    every period with a fresh reading, driving or not: neither reading can be trusted, so no
    hold law can be either (category 0).
    """
    n = limits.n_joints
    counts = list(_fit_counts(s.disagree_count, n))
    # No second reading where a joint has a second sensor is a sensor lost.
    red = u.q_redundant if u.q_redundant is not None else _nans(n)
    found = -1
    for j in range(n):
        tol = limits.redundancy_tolerance[j]
        if math.isnan(tol) or abs(u.q[j] - red[j]) <= tol:
            counts[j] = 0
            continue
        counts[j] += 1
        if found < 0 and (counts[j] >= limits.disagree_periods
                          or (math.isfinite(red[j])
                              and (counts[j] + 1) * u.dt > limits.disagree_time)):
            found = j
    return found, tuple(counts)


def _frozen_watch(limits: SafetyLimits, s: SupervisorState, u: SupervisorInput
                  ) -> tuple[int, tuple[tuple[float, ...], ...]]:
    """(frozen joint or −1, (changed_at, predicted speed, travel, bias, rest acceleration,
    window sum of the acceleration)) of the frozen-reading check, in two stages per joint.

    *Moving* (within ``frozen_window`` of the reading's last change): from the period the
    reading last changed, the speed estimate then is integrated with the nominal model's
    acceleration under the torque sent (``u.qdd_model``) into the travel the joint must have
    made. The model's acceleration is corrected by the observer's estimate of its error at
    the last change (``qdd_bias``, held: after the freeze the observer would learn the frozen
    reading as a braking disturbance). A joint the window still predicts moving — faster than
    :data:`FROZEN_REST_SPEED`, a count per window, and by half of ``frozen_travel`` or more —
    stays in this stage for up to :data:`FROZEN_MOVING_WINDOWS` windows: a reading frozen
    while the joint moves slowly would otherwise pass into the rest stage before it trips,
    and that stage starts from rest.

    *At rest* (the window passed with the reading unchanged): the joint is held where it
    reads. What holds it, ``a_rest``, is the model's mean acceleration over the window — what
    the model misses about the rest (a limb's weight on its support, a model error) is in it
    and cancels, and a sliding mode's chatter averages out of it. (A controller whose input
    froze may change its mean torque within the window itself — a sliding mode no longer
    dithered by the counts settles on another mean — and the window's mean then takes that
    change for the holding torque: the limit of this stage.) From then on only a departure
    of the torque from the holding torque moves the joint, and a leg near rest answers it as
    a pendulum. The travel ``x`` it must make follows

        ẍ = (q̈_row − a_rest) − ω² x − 2 ω ẋ,   ω² = max((K_g + K_t) / M_jj, ω_min²),

    from rest (x = ẋ = 0), with q̈_row the joint's own row of the model (the other joint
    moving as observed), K_g its gravity stiffness and M_jj its inertia with the other
    joint held, K_t = ``frozen_tissue_stiffness`` and ω_min = 2π · ``frozen_rest_frequency``
    (a horizontal limb has no gravity stiffness). A steady departure Δa moves a stable joint
    by Δa/ω², not by ½ Δa t² as a free mass would: a long rest under a torque that drifts a
    little is not called motion, while the torque a controller winds up against a reading
    that never moves — a reading frozen while the reference is slow or holds — is. Where
    gravity pushes the joint away from its rest (K_g < 0, a foot above its ankle) the joint
    is still taken as a pendulum of at least ω_min, not as one falling away (ẍ = … + |K_g|/M
    x): the falling one amplifies any error of the window's holding estimate a_rest by
    e^{ωt}, and over a hold of a few seconds it called a resting foot, held by its
    controller, frozen (``sensor_stuck`` on an ACL session with a knee ROM from 0°). The
    price: a reading frozen there is caught later (the ACL ankle frozen 14 s in).

    *After a gap* (a period started ``u.dt`` or more late, against the period that was due:
    the loop was preempted, or skipped periods, and the reading spans the gap while the
    observer took it as one period's change), the
    check judges nothing for :data:`FROZEN_GAP_WINDOWS` windows, and its next window starts
    then. Why: the observer's speed, which seeds each window, is off for about as long (a
    healthy gait knee, 19.7 ms preempted, read still for 36 ms while its joint, pushed ahead
    of the reference by the gap, waited for it; the seed said 0.4 rad/s, and the check
    stopped the session ``sensor_stuck``). The hold is kept as a window start in the future
    (``changed_at`` > t). The price: a reading frozen within 0.1 s of a gap is judged up to
    0.1 s later, and a loop with a gap every 0.1 s leaves this check blind (its loop health
    says poor; the tracking, speed and ROM rules still act).

    In both stages a reading still bit-identical while the travel exceeds ``frozen_travel``
    is frozen. Only joints with a single position sensor are watched: where a joint has a
    second one (a finite ``redundancy_tolerance``), a frozen reading of either shows as the
    two parting by the tolerance (:func:`_disagreeing_joint`), whatever the reference does,
    and the rigid model this watch needs does not hold for a series elastic joint, whose
    link feels the torque sent only through its spring (a healthy gait session on paper
    001's springs stopped ``sensor_stuck``), nor on a slow rig whose drive chatters (the
    100 Hz knee rig under load: a knee at a turning point read still for two periods).
    Judged while the controller drives (``u.tracking``), where a frozen reading means blind
    torque. A change of the reading, torque off, a stop's hold law, or a joint at
    or past a ROM end (where the hard stop can hold it) starts a new window; a reading frozen
    inside the ROM while the joint heads for an end (the worst case) is judged. (Judging a
    joint at an end one-sidedly — only travel away from the stop — flagged a foot resting on
    its stop as the lead-in began: the stop's preload, which no model sees, held it while
    the torque the model credits pulled it away.)
    """
    n = limits.n_joints
    prev = _fit(s.q_prev, n)
    since, speed, travel, bias, rest, summed = (
        list(_fit(s.changed_at, n)), list(_fit(s.predicted_speed, n)),
        list(_fit(s.predicted_travel, n)), list(_fit(s.model_bias, n)),
        list(_fit(s.rest_accel, n)), list(_fit(s.window_accel, n)))
    slowest = (2.0 * math.pi * limits.frozen_rest_frequency) ** 2  # [1/s²]
    frozen = -1
    # A period started a whole period or more late (False for NaN: a stall fault, judged
    # elsewhere). Not a missed deadline alone: a period that ended a little late moves the
    # next reading by less than a period, and holding after each of those (a loaded machine
    # misses several a second) would leave the watch blind.
    gap = u.lateness >= u.dt
    for j in range(n):
        if gap:
            since[j] = u.t + FROZEN_GAP_WINDOWS * limits.frozen_window
        if u.qdd_model is None or not u.tracking or u.q[j] != prev[j] \
                or not limits.rom_low[j] < u.q[j] < limits.rom_high[j] \
                or not math.isnan(limits.redundancy_tolerance[j]) or u.t < since[j]:
            # Changed, or torque off (nothing says the joint must move), or a stop's hold
            # law drives (bounded, decaying torque; in a release the leg's fast-changing
            # coupling outruns the held model correction), or at or past a ROM end (a leg
            # resting on its hard stop: the stop's reaction, which no model predicts,
            # balances whatever the torque adds), or a joint with a second position sensor
            # (its comparison, _disagreeing_joint, bounds a frozen reading's travel by the
            # tolerance in every phase, without a model), or after a gap: start a window
            # (a gap's hold keeps its start in the future).
            since[j] = since[j] if u.t < since[j] else u.t
            speed[j], travel[j] = u.qd[j], 0.0
            bias[j] = u.qdd_bias[j] if u.qdd_bias is not None else 0.0
            rest[j], summed[j] = math.nan, 0.0
            continue
        a = u.qdd_model[j] + bias[j]
        # What the rest stage judges: the joint's own row, its baseline cancelling the bias.
        a_row = u.qdd_row[j] if u.qdd_row is not None else a
        judged = True
        if math.isnan(rest[j]):
            moving = abs(speed[j]) > FROZEN_REST_SPEED \
                and abs(travel[j]) >= 0.5 * limits.frozen_travel \
                and u.t - since[j] <= FROZEN_MOVING_WINDOWS * limits.frozen_window
            if not u.t - since[j] <= limits.frozen_window and not moving:
                # At rest from here, whatever speed the window predicted (a joint the model
                # says moves, yet whose reading has not changed in a window, has stopped or
                # was never moving that fast): the torque sent over the window, on average,
                # holds it where it reads.
                rest[j] = summed[j] / (u.t - since[j])
                speed[j], travel[j] = 0.0, 0.0
                judged = False
            else:
                summed[j] += a_row * u.dt
                speed[j] += a * u.dt
                travel[j] += speed[j] * u.dt
        else:
            w2 = slowest
            if u.rest_stiffness is not None and u.rest_inertia is not None \
                    and u.rest_inertia[j] > 0.0:
                k = u.rest_stiffness[j]
                w2 = max(w2, (k + limits.frozen_tissue_stiffness) / u.rest_inertia[j])
            # Stepped one period at a time (semi-implicit Euler), the pendulum is stable only
            # for ω·dt < 0.83: a stiffer one (a light joint, a slow loop) is taken at the
            # stiffest it can step, which predicts less travel, never a runaway.
            stiffest = (0.8 / u.dt) * (0.8 / u.dt)
            w2 = min(w2, stiffest)
            damping = 2.0 * math.sqrt(w2) if w2 > 0.0 else 0.0
            speed[j] += ((a_row - rest[j]) - w2 * travel[j] - damping * speed[j]) * u.dt
            travel[j] += speed[j] * u.dt
        if judged and abs(travel[j]) > limits.frozen_travel and frozen < 0:
            frozen = j
    return frozen, (tuple(since), tuple(speed), tuple(travel), tuple(bias), tuple(rest),
                    tuple(summed))


def _first_fault(limits: SafetyLimits, s: SupervisorState, u: SupervisorInput
                 ) -> tuple[Fault, int, _Watch]:
    """(fault, joint, counters and timers) for this period."""
    n = limits.n_joints
    bridge_errors = 0 if u.bridge_ok else s.bridge_errors + 1
    overruns = s.overruns + 1 if u.missed_deadline else 0
    watch = _Watch(s.tracking_since, s.stuck_since, bridge_errors, overruns,
                   _fit(s.changed_at, n), _fit(s.predicted_speed, n),
                   _fit(s.predicted_travel, n), _fit(s.model_bias, n), _fit(s.rest_accel, n),
                   _fit(s.window_accel, n), _fit_counts(s.disagree_count, n))

    def hold(fault: Fault, joint: int = -1) -> tuple[Fault, int, _Watch]:
        return fault, joint, watch

    if u.recorder_overflow:
        return hold(Fault.RECORDER_OVERFLOW)
    if bridge_errors > limits.bridge_error_budget:
        return hold(Fault.BRIDGE)
    # A period of unknown time or lateness is treated as a stalled loop (NaN compares false:
    # written so that NaN trips).
    if not (math.isfinite(u.t) and math.isfinite(u.dt) and u.dt > 0.0
            and math.isfinite(u.lateness) and u.lateness <= limits.stall_time):
        return hold(Fault.STALL)
    if overruns > limits.overrun_budget:
        return hold(Fault.OVERRUN)
    # An age that is not a finite number (NaN, or ±inf from a broken clock) is no heartbeat:
    # −inf would pass a plain comparison (found by the property test).
    if u.heartbeat_required and not (math.isfinite(u.heartbeat_age)
                                     and u.heartbeat_age <= limits.heartbeat_timeout):
        return hold(Fault.HEARTBEAT)
    if not u.bridge_ok or not u.calibrated:
        # No fresh reading this period, or none in model coordinates (an unhomed device,
        # which cannot start): nothing below can be judged on it.
        return hold(Fault.NONE)
    for j in range(n):
        # A NaN speed estimate is as untrustworthy as a NaN reading.
        if not (math.isfinite(u.q[j]) and math.isfinite(u.qd[j])):
            return hold(Fault.SENSOR_NAN, j)
        lo = limits.rom_low[j] - limits.plausible_margin
        hi = limits.rom_high[j] + limits.plausible_margin
        if not lo <= u.q[j] <= hi:
            return hold(Fault.SENSOR_RANGE, j)
    disagreeing, watch.disagree_count = _disagreeing_joint(limits, s, u)
    if disagreeing >= 0:
        return hold(Fault.SENSOR_DISAGREE, disagreeing)
    model = (*(u.qdd_model or ()), *(u.qdd_bias or ()), *(u.qdd_row or ()),
             *(u.rest_stiffness or ()), *(u.rest_inertia or ()))
    for j in range(n):
        if not (math.isfinite(u.q_ref[j]) and math.isfinite(u.qd_ref[j])
                and math.isfinite(u.tau_cmd[j])):
            return hold(Fault.CONTROL_NAN, j)
    for a in model:
        if not math.isfinite(a):
            return hold(Fault.SENSOR_NAN, -1)
    for j in range(n):
        # Only while driving: a therapist may move an unpowered leg briskly.
        if u.tracking and abs(u.qd[j]) > limits.speed_fault_factor * limits.max_speed[j]:
            return hold(Fault.OVERSPEED, j)
    frozen_joint, watched = _frozen_watch(limits, s, u)
    (watch.changed_at, watch.predicted_speed, watch.predicted_travel, watch.model_bias,
     watch.rest_accel, watch.window_accel) = watched
    if frozen_joint >= 0:
        return hold(Fault.SENSOR_STUCK, frozen_joint)
    # Stuck: bit-identical readings on every joint whose reference moves.
    prev = _fit(s.q_prev, n)
    moving = [abs(u.qd_ref[j]) >= limits.stuck_speed for j in range(n)]
    frozen = u.tracking and any(moving) and all(
        u.q[j] == prev[j] for j in range(n) if moving[j])
    stuck_since = s.stuck_since
    if frozen:
        stuck_since = u.t if math.isnan(stuck_since) else stuck_since
        watch.stuck_since = stuck_since
        if u.t - stuck_since >= limits.stuck_time:
            return hold(Fault.SENSOR_STUCK, moving.index(True))
    else:
        watch.stuck_since = math.nan
    errs = [abs(u.q_ref[j] - u.q[j]) for j in range(n)]
    worst = max(range(n), key=errs.__getitem__)
    tracking_since = s.tracking_since
    if u.tracking and errs[worst] > limits.tracking_error:
        tracking_since = u.t if math.isnan(tracking_since) else tracking_since
        watch.tracking_since = tracking_since
        if u.t - tracking_since >= limits.tracking_time:
            return hold(Fault.TRACKING, worst)
    else:
        watch.tracking_since = math.nan
    return hold(Fault.NONE)


def supervise(limits: SafetyLimits, state: SupervisorState, u: SupervisorInput
              ) -> tuple[tuple[float, ...], SupervisorState]:
    """(torque to send [N·m], new state). A latched fault stays until :func:`acknowledge`.

    The torque is shaped whatever the fault state: the stop laws that run after a fault go
    through the same limits. Whether torque is sent at all after a fault is the loop's
    decision (stop category), not the supervisor's; the state's ``detected`` tells it what
    this period showed even while another fault is latched (a second fault during a stop).
    """
    detected, joint, w = _first_fault(limits, state, u)
    fault = detected
    if state.fault is not Fault.NONE:
        fault, joint = state.fault, state.fault_joint
    if u.bridge_ok:
        tau = shape_torque(limits, u.q, u.qd, u.tau_cmd, state.tau_prev, u.dt)
        q_prev = u.q
    else:
        # Nothing was measured and nothing reaches the device: the device keeps what it was
        # last sent, so that is what the rate limit must start from next period.
        tau, q_prev = state.tau_prev, state.q_prev
    return tau, SupervisorState(tau, w.tracking_since, w.stuck_since, q_prev, w.bridge_errors,
                                w.overruns, fault, joint, w.changed_at, w.predicted_speed,
                                w.predicted_travel, w.model_bias, detected, w.rest_accel,
                                w.window_accel, w.disagree_count)


def acknowledge(state: SupervisorState) -> SupervisorState:
    """Clear the latched fault and every counter and timer (the loop checks the cause is
    gone); the last torque sent and the last reading stay, the rate limit starts from it."""
    n = len(state.tau_prev)
    return SupervisorState(tau_prev=state.tau_prev, q_prev=state.q_prev, changed_at=_nans(n),
                           predicted_speed=_nans(n), predicted_travel=_nans(n),
                           model_bias=_nans(n), rest_accel=_nans(n),
                           window_accel=_nans(n), disagree_count=(0,) * n)
