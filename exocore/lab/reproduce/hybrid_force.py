"""Paper 002 (a demonstration: its results section is empty): position-only vs hybrid
position–force control against a resisting virtual user."""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from exocore.anthropometry import segment
from exocore.catalogue import builtin_catalogue
from exocore.controllers import hybrid
from exocore.lab.reproduce.comparison import md_table
from exocore.lab.reproduce.experiment import ExperimentOutcome, ReproduceOptions, unstated_table
from exocore.lab.reproduce.figures import FigureWriter, Line, Panel, figure_links
from exocore.metrics import leg_metrics, metrics_document
from exocore.models import gait_hip_knee
from exocore.models.virtual_user import CuffParams, Resist
from exocore.routines.force_reference import aux_reference
from exocore.routines.gait import GaitTrajectory
from exocore.session.config import SENSOR_PRESETS, Patient, SessionConfig
from exocore.session.plan import build_session
from exocore.session.result import simulate_plan
from exocore.simulator import SensorConfig

log = logging.getLogger(__name__)


HYBRID_BODY = (75.0, 1.75)  # [kg], [m] the clinical default patient
#: The gait of the demonstration: the clinical session defaults (A, ramp) and 6 s cycles.
HYBRID_GAIT: dict[str, float] = {"amplitude": 0.6, "period": 6.0, "ramp_time": 9.0}
HYBRID_CYCLES = 3
HYBRID_UNCERTAINTY = 0.2  # [-] nominal-model error (the session default)
#: The sensor preset (exocore.session.SENSOR_PRESETS) of the third run: the clinical
#: encoder, whose ESO is told the measured interaction torque (simulate's eso_interaction).
HYBRID_ENCODER = "encoder"
#: [rad] the margin of the metrics' ``rom_margin_time`` (the session default). The sessions
#: themselves run with ``rom_margin = 0``: the demonstration's gait starts at the standing
#: pose, the knee's ROM end, and is run as the gait, not fitted 5° away from that end.
HYBRID_METRICS_MARGIN = math.radians(5.0)
#: Law (11) alone: force mode can never be entered (|F| > √(F*² + 100²) N·m, γ ≤ 0).
POSITION_ONLY_GAINS: dict[str, Any] = {"band": 100.0, "gamma_on": 0.0,
                                       "force_upper": [200.0, 200.0],
                                       "force_lower": [-200.0, -200.0]}


def cuff_joint_damping(cuffs: Any, l1: float) -> tuple[float, float]:
    """Largest joint-space damping the cuffs put on the exoskeleton [N·m·s/rad] (hip, knee):
    :func:`exocore.controllers.hybrid.cuff_joint_damping` (c_c JᵀJ per cuff, at the straight
    knee, where the hip's is largest), the B of the hybrid's force-rate condition."""
    return hybrid.cuff_joint_damping(cuffs, l1)


def hybrid_config(cycles: int, gains: dict[str, Any], sensor: SensorConfig) -> SessionConfig:
    """The demonstration's session: the clinical default patient, the resisting user on the
    default cuffs (:class:`CuffParams`), the gait with its interaction profile, the hybrid
    controller with ``gains`` over its defaults (``coupling_damping`` kept at its default,
    not the session's cuff damping), started at the gait's first point with no lead-in."""
    gait = GaitTrajectory(amplitude=HYBRID_GAIT["amplitude"], period=HYBRID_GAIT["period"],
                          ramp_time=HYBRID_GAIT["ramp_time"])
    first = gait.evaluate(np.array([0.0]))[0, 0:2]
    start = gait_hip_knee.DEVICE.to_clinical(first)
    defaults = hybrid.HybridGains()
    return SessionConfig(
        routine="gait", controller=hybrid.NAME, legs="right",
        patient=Patient(body_mass=HYBRID_BODY[0], height=HYBRID_BODY[1]),
        repetitions=cycles, cycle_duration=HYBRID_GAIT["period"],
        amplitude=HYBRID_GAIT["amplitude"], ramp_time=HYBRID_GAIT["ramp_time"],
        rom_margin=0.0, start_pose=(float(start[0]), float(start[1])), lead_in=0.0,
        lead_out=0.0, uncertainty=HYBRID_UNCERTAINTY, seed=0, sensor=sensor,
        user="resist", cuffs=CuffParams(), force_reference="gait",
        gains={"coupling_damping": list(defaults.coupling_damping), **gains})


def experiment_hybrid(figs: FigureWriter, opt: ReproduceOptions) -> ExperimentOutcome:
    """Paper 002: a demonstration, three sessions through :class:`SessionConfig`."""
    log.info("paper 002: position-only vs hybrid against a resisting virtual user")
    cycles = 1 if opt.quick else HYBRID_CYCLES
    exact, encoder = SensorConfig(), SENSOR_PRESETS[HYBRID_ENCODER]
    # name: (what, gain overrides, sensor)
    runs: dict[str, tuple[str, dict[str, Any], SensorConfig]] = {
        "position_only": ("position only: law (11) alone (force mode disabled)",
                          POSITION_ONLY_GAINS, exact),
        "hybrid": ("hybrid, every gain at its default", {}, exact),
        "hybrid_encoder": ("hybrid, every gain at its default, 12-bit encoder + ESO", {},
                           encoder),
    }
    plans = {k: build_session(hybrid_config(cycles, g, s)) for k, (_, g, s) in runs.items()}
    # The ESO is told the measured interaction torque (the session does so for the hybrid
    # with a user); with exact sensing there is no ESO to tell.
    spec = builtin_catalogue().get(hybrid.NAME)
    # name: (what, gains as the session resolved them, sensor, the ESO told F?)
    variants: dict[str, tuple[str, Any, SensorConfig, bool]] = {
        k: (what, spec.gains(plans[k].config.gains), s, s.estimator == "eso")
        for k, (what, _, s) in runs.items()}
    first = plans["hybrid"].legs[0]
    assert first.user is not None  # a resisting user is configured
    exo = first.user.exo
    cuffs, resist = first.user.user.cuffs, first.user.user.behaviour
    assert isinstance(resist, Resist)
    body = plans["hybrid"].config.patient.body
    thigh, shank = segment(body, "thigh").length, segment(body, "shank").length
    signs = first.nominal_signs
    start = first.trajectory.start_pose
    dt = plans["hybrid"].config.dt
    device = plans["hybrid"].device
    limits = device.torque_limits
    n = round(first.trajectory.duration / dt) + 1
    t = np.arange(n) * dt
    ref = first.trajectory.evaluate(t)
    assert first.force_reference is not None  # force_reference = "gait"
    aux = aux_reference(first.force_reference, t)

    defaults = hybrid.HybridGains()
    # The force-rate condition on these cuffs: c·K2·B with the defaults' bounded K̄2*, and
    # what the unbounded design K2* would give.
    b_joint = cuff_joint_damping(cuffs, exo.l1)
    condition = [defaults.compliance[j] * defaults.rate_gain[j] * b_joint[j]
                 for j in range(2)]
    unbounded = [defaults.compliance[j] * defaults.K2_star[j] * b_joint[j] for j in range(2)]
    sensors = {"position_only": "exact", "hybrid": "exact",
               "hybrid_encoder": f"{HYBRID_ENCODER} (ESO told F)"}
    results: dict[str, Any] = {}
    metrics: dict[str, dict[str, Any]] = {}
    interaction: dict[str, dict[str, Any]] = {}
    rom_lo, rom_hi = device.model_rom()
    margin = HYBRID_METRICS_MARGIN
    joints = device.joint_names
    bounds = (defaults.force_upper, defaults.force_lower)
    for name, plan in plans.items():
        r = simulate_plan(plan)[plan.legs[0].leg]
        results[name] = r
        upto = max(r.completed, 2)
        window = (0.0, float(t[upto - 1]))
        metrics[name] = metrics_document(
            leg_metrics(r.t[:upto], r.error[:upto], r.tau_cmd[:upto], r.q[:upto], limits,
                        rom_lo, rom_hi, margin, joints, window), window, "whole run", margin)
        names = list(r.internal_names)
        mode = r.internals[:upto][:, [names.index("mode1"), names.index("mode2")]]
        f = r.interaction[:upto]
        outside = (f > np.asarray(bounds[0])) | (f < np.asarray(bounds[1]))
        step = np.abs(np.diff(r.tau_cmd[:upto], axis=0))
        vel_err = r.measured[:upto, 2:4] - r.x[:upto, 2:4]
        interaction[name] = {
            j: {"peak": float(np.abs(f[:, i]).max()),
                "rms": float(math.sqrt(float(np.mean(f[:, i] ** 2)))),
                "outside_constraint_fraction": float(outside[:, i].mean()),
                "force_mode_fraction": float(mode[:, i].mean()),
                "handovers": int(np.count_nonzero(np.diff(mode[:, i]))),
                "max_torque_step": float(step[:, i].max()) if step.size else 0.0,
                "velocity_estimate_rms": float(math.sqrt(float(np.mean(vel_err[:, i] ** 2))))}
            for i, j in enumerate(joints)}
        interaction[name]["diverged"] = bool(r.diverged)

    envelope = np.hypot(aux[:, 2:4], defaults.band)
    rows = []
    for name, (what, _, _, _) in variants.items():
        m, it = metrics[name]["joints"], interaction[name]
        rows.append((what, sensors[name],
                     *(f"{it[j]['peak']:.2f} / {it[j]['rms']:.2f}" for j in joints),
                     *(f"{m[j]['rmse']:.4f} / {m[j]['max_abs']:.3f}" for j in joints),
                     " / ".join(f"{100 * it[j]['force_mode_fraction']:.0f} %" for j in joints),
                     " / ".join(f"{m[j]['torque_peak']:.1f}" for j in joints),
                     " / ".join(f"{100 * m[j]['saturation_fraction']:.1f} %" for j in joints)))
    table = md_table(("controller", "sensors",
                      *(f"{j} |F| peak / RMS [N·m]" for j in joints),
                      *(f"{j} RMSE / max |e| [rad]" for j in joints), "force mode (hip / knee)",
                      "peak τ_cmd [N·m]", "saturated"), rows)
    pos = interaction["position_only"]

    def verdict(label: str) -> str:
        h = interaction[label]
        lower = [j for j in joints if h[j]["peak"] < pos[j]["peak"]]
        sat = max(metrics[label]["joints"][j]["saturation_fraction"] for j in joints)
        where = ("both joints" if len(lower) == len(joints)
                 else ", ".join(lower) or "neither joint")
        text = f"peak interaction below position-only's on {where}"
        steps = max(h[j]["max_torque_step"] for j in joints)
        text += (f", largest torque step {steps:.3f} N·m per sample (handover bound "
                 f"{hybrid.HANDOVER_STEP_BOUND:g})")
        if sat > 0.01:
            text += (f"; the command saturates {100 * sat:.0f} % of the time — a sign that "
                     "the force loop is not stable on this user")
        return text

    cond_text = ", ".join(f"{j} {condition[i]:.2f}" for i, j in enumerate(joints))
    unbounded_text = " / ".join(f"{v:.1f}" for v in unbounded)
    cond_ok = all(c < 1.0 for c in condition)
    k2_used = defaults.rate_gain
    unstated = [
        {"condition": "results", "paper": "sections 4–7 empty",
         "choice": "a demonstration: no paper numbers to compare with"},
        {"condition": "user", "paper": "a virtual human coupled at the thigh and shank",
         "choice": f"de Leva segments of a {HYBRID_BODY[0]:g} kg, {HYBRID_BODY[1]:g} m male "
                   f"(thigh {thigh:.3f} m, shank {shank:.3f} m), Cartesian cuffs (defaults), "
                   f"resisting: an impedance of K_h = {resist.stiffness} N·m/rad, D_h = "
                   f"{resist.damping} N·m·s/rad holding its start pose"},
        {"condition": "trajectory", "paper": "gait (OpenSim)",
         "choice": f"paper 001's gait at the session defaults: A = {HYBRID_GAIT['amplitude']}, "
                   f"{HYBRID_GAIT['period']:g} s cycle, {cycles} cycle(s), A ramped over "
                   f"{HYBRID_GAIT['ramp_time']:g} s"},
        {"condition": "force reference", "paper": "OpenSim total fibre force (not published)",
         "choice": "GaitInteractionProfile (exocore/routines/force_reference.py), same period "
                   "and ramp, scaled by the patient's body mass (the session's "
                   "force_reference = 'gait')"},
        {"condition": "position-only controller", "paper": "—",
         "choice": "the hybrid's own position law (11) with the same gains, force mode "
                   "disabled: the comparison isolates the handover"},
        {"condition": "controller's model, sensing", "paper": "not stated",
         "choice": f"the exoskeleton links alone, ±{HYBRID_UNCERTAINTY:.0%} (seed 0); exact "
                   "q, q̇ and interaction torque, 1 kHz, RK4; the third row reads the "
                   f"session's `{HYBRID_ENCODER}` sensor (12-bit, 0.2 mrad noise, ESO told "
                   "the measured interaction torque)"},
        {"condition": "hybrid gains", "paper": "K* of (15) not given numerically",
         "choice": "every gain at its default, coupling_damping included (the session's "
                   "default cuffs; these cuffs sit nearer the joints, so their damping is "
                   "lower and the force-rate bound holds with room)"},
    ]
    section = "\n\n".join([
        "## 4. Paper 002 — position-only vs hybrid position–force control (demonstration)",
        f"Command: `{opt.command}` (experiment `paper002_hybrid`). Paper 002's results "
        "section is empty, so there is nothing to compare with: this shows what the hybrid "
        "controller (exocore/controllers/hybrid.py) does against a resisting virtual user "
        "(exocore/models/virtual_user.py). Conditions:",
        unstated_table(unstated),
        table,
        f"Computed: hybrid at its defaults — {verdict('hybrid')}; on the encoder — "
        f"{verdict('hybrid_encoder')}.",
        f"Stability condition. hybrid.py's force loop differentiates the measured force, "
        f"which holds the acceleration through the coupling's damping B; it needs c·K2·B < 1. "
        f"These cuffs (damping {cuffs.damping} N·s/m at {cuffs.proximal_position:g} / "
        f"{cuffs.distal_position:g} m) give B = {b_joint[0]:.1f} / {b_joint[1]:.1f} "
        f"N·m·s/rad (hip / knee, largest over the ROM). The design K2* = "
        f"{defaults.K2_star[0]:g} / {defaults.K2_star[1]:g} 1/s would give c·K2*·B = "
        f"{unbounded_text}; the defaults bound it by κ*/(c·B_n) (κ* = "
        f"{defaults.rate_margin:g}, B_n = {defaults.coupling_damping[0]:g} / "
        f"{defaults.coupling_damping[1]:g} N·m·s/rad) to K̄2* = {k2_used[0]:.3g} / "
        f"{k2_used[1]:.3g} 1/s, so c·K̄2*·B = {cond_text}: the condition is "
        f"{'met' if cond_ok else 'violated'} (the bound follows from the condition, not "
        "from a result).",
    ])
    colors = {"position_only": "tab:orange", "hybrid": "tab:blue",
              "hybrid_encoder": "tab:green"}
    short = {"position_only": "position only", "hybrid": "hybrid (defaults)",
             "hybrid_encoder": "hybrid (defaults, encoder + ESO)"}

    def done(k: str) -> int:
        return int(results[k].completed)

    shown = ("position_only", "hybrid")
    figures = [figs.save(
        "p002_interaction", "Paper 002 demo — interaction torque, resisting user",
        "interaction torque F (user on exoskeleton) per joint, position-only vs hybrid "
        "(defaults) [N·m]; the force-reference envelope ±√(F*² + w²) dotted, the "
        "constraint F⁺, F⁻ dashed",
        [Panel(f"{j}", f"F{i + 1} [N·m]",
               (*(Line(t[:done(k)], results[k].interaction[:done(k), i], short[k], "-",
                       colors[k], 0.9) for k in shown),
                Line(t, envelope[:, i], "±envelope", ":", "black", 0.8),
                Line(t, -envelope[:, i], "", ":", "black", 0.8)),
               hlines=((float(bounds[0][i]), "F⁺, F⁻"), (float(bounds[1][i]), "")))
         for i, j in enumerate(joints)])]
    figures.append(figs.save(
        "p002_tracking", "Paper 002 demo — tracking against a resisting user",
        "reference q_d (dotted) and q, position-only vs hybrid (defaults) [rad]; the user "
        "holds its start pose",
        [Panel(f"{j}", f"q{i + 1} [rad]",
               (Line(t, ref[:, i], "q_d", ":", "red", 1.4),
                *(Line(t[:done(k)], results[k].q[:done(k), i], short[k], "-", colors[k],
                       0.9) for k in shown)))
         for i, j in enumerate(joints)]))
    hk = results["hybrid"]
    names = list(hk.internal_names)
    figures.append(figs.save(
        "p002_modes_torques", "Paper 002 demo — hybrid modes and commanded torques",
        "hybrid (defaults): mode per joint (0 position, 1 force); commanded torques of "
        "position-only and hybrid [N·m]",
        [Panel("mode (0 position, 1 force)", "mode",
               tuple(Line(t[:done("hybrid")],
                          hk.internals[:done("hybrid"), names.index(f"mode{i + 1}")], j, "-",
                          c, 0.9)
                     for i, (j, c) in enumerate(zip(joints, ("tab:blue", "tab:green"),
                                                    strict=True)))),
         *(Panel(f"τ{i + 1} ({j})", f"τ{i + 1} [N·m]",
                 tuple(Line(t[:done(k)], results[k].tau_cmd[:done(k), i], short[k], "-",
                            colors[k], 0.7) for k in shown),
                 hlines=((float(limits[i]), "limit"), (-float(limits[i]), "")))
           for i, j in enumerate(joints))]))
    he = "hybrid_encoder"
    figures.append(figs.save(
        "p002_hybrid_encoder", "Paper 002 demo — hybrid on the encoder (ESO told F)",
        "hybrid at its defaults on the session's 12-bit encoder with the extended-state "
        "observer told the measured interaction torque: interaction torque beside the "
        "exact-sensor run, and commanded torque per joint",
        [*(Panel(f"F{i + 1} ({j})", f"F{i + 1} [N·m]",
                 tuple(Line(t[:done(k)], results[k].interaction[:done(k), i], short[k], "-",
                            colors[k], 0.7) for k in ("hybrid", he)),
                 hlines=((float(bounds[0][i]), "F⁺, F⁻"), (float(bounds[1][i]), "")))
           for i, j in enumerate(joints)),
         *(Panel(f"τ{i + 1} ({j})", f"τ{i + 1} [N·m]",
                 (Line(t[:done(he)], results[he].tau_cmd[:done(he), i], "commanded", "-",
                       colors[he], 0.6),),
                 hlines=((float(limits[i]), "limit"), (-float(limits[i]), "")))
           for i, j in enumerate(joints))], ncols=2))
    section += "\n\n" + figure_links(figures)
    document = {
        "title": "Paper 002: position-only vs hybrid position–force control (demonstration)",
        "source": "paper 002 §2–3 (results section empty)",
        "protocol": {"body": {"mass": HYBRID_BODY[0], "height": HYBRID_BODY[1],
                              "thigh_length": thigh, "shank_length": shank},
                     "gait": {**HYBRID_GAIT, "cycles": cycles},
                     "user": {"behaviour": "resist", "stiffness": list(resist.stiffness),
                              "damping": list(resist.damping), "pose": list(start)},
                     "cuffs": {"proximal_position": cuffs.proximal_position,
                               "distal_position": cuffs.distal_position,
                               "stiffness": list(cuffs.stiffness),
                               "damping": list(cuffs.damping)},
                     "nominal_uncertainty": HYBRID_UNCERTAINTY, "nominal_signs": signs,
                     "dt": dt, "sensors": sensors,
                     "gains": {k: {"K2_star": list(g.K2_star), "rate_gain": list(g.rate_gain),
                                   "coupling_damping": list(g.coupling_damping),
                                   "rate_margin": g.rate_margin, "band": g.band,
                                   "gamma_on": g.gamma_on}
                               for k, (_, g, _, _) in variants.items()}},
        "unstated": unstated,
        "controllers": metrics,
        "runs": {k: {"what": what, "sensors": sensors[k], "eso_interaction": told,
                     "diverged": bool(results[k].diverged),
                     "completed": int(results[k].completed), "samples": int(n),
                     "config": plans[k].config.to_dict()}
                 for k, (what, _, _, told) in variants.items()},
        "variants": {},
        "paper": {"source": "paper 002", "values": None,
                  "note": "sections 4–7 of the draft are empty: nothing to compare with"},
        "comparison": {"interaction": interaction,
                       "handover_step_bound": hybrid.HANDOVER_STEP_BOUND,
                       "stability_condition": {"cuff_joint_damping": list(b_joint),
                                               "c_K2_B_defaults": condition,
                                               "c_K2star_B_unbounded": unbounded,
                                               "met": cond_ok,
                                               "K2_star_used": list(k2_used)}},
        "figures": figures, "command": opt.command, "skipped": None,
    }
    return ExperimentOutcome("paper002_hybrid", document, section)

