"""Paper 001 §5: Table III (Fig. 11), the ANTSMC run of figs. 7–10, and Fig. 12's gains."""

from __future__ import annotations

import itertools
import logging
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from exocore.lab.reproduce.comparison import (
    concordant_pairs,
    controller_label,
    convergence_times,
    eq18_sliding_time,
    is_increasing,
    md_table,
    ordering_statement,
    pct,
    percent_difference,
    ranking,
    seconds_text,
)
from exocore.lab.reproduce.experiment import (
    ExperimentOutcome,
    ReproduceOptions,
    diverged_note,
    first_leg,
    joint_metrics,
    metrics_of,
    run_document,
    unstated_table,
)
from exocore.lab.reproduce.figures import FigureWriter, Line, Panel, figure_links
from exocore.session.config import PAPER_PROTOCOLS, paper_config
from exocore.session.plan import SessionPlan, build_session
from exocore.session.result import SessionResult, run_session
from exocore.validation import ConfigError, check_range

log = logging.getLogger(__name__)

#: Paper 001 Table III, RMSE [rad].
PAPER_001_TABLE_III: dict[str, dict[str, float]] = {
    "pd": {"hip": 0.0215, "knee": 0.0231},
    "smc": {"hip": 0.0148, "knee": 0.0213},
    "aitsmc": {"hip": 0.0192, "knee": 0.0274},
    "antsmc": {"hip": 0.0142, "knee": 0.0155},
}
TABLE_III_CONTROLLERS = ("pd", "smc", "aitsmc", "antsmc")
FIGS_7_10_Q0 = (-0.2, 0.0)  # [rad] paper 001 §5
#: Fig. 12: K = scale × diag(0.3, 0.2) (the §5 gains at scale 1).
FIG12_K_SCALES = (0.5, 1.0, 2.0, 4.0)
FIG12_K_BASE = (0.3, 0.2)  # [s^(a/b)]
SETTLING_BAND = 0.1  # [-] fraction of ‖q̃(0)‖


def with_initial_position(plan: SessionPlan, q0: Sequence[float]) -> SessionPlan:
    """The same plan started from q(0) = ``q0`` [rad, model coordinates], q̇(0) = 0.

    Paper conditions fix q(0) to the protocol's; figs. 7–10 of paper 001 start elsewhere.
    The reference is unchanged (no lead-in: the trajectory starts at the routine's t = 0),
    the start/rest poses are updated so the plan describes itself correctly.
    """
    if len(q0) != 2:
        raise ConfigError("q0", f"q0 needs one value per joint (2), got {len(q0)}")
    lo, hi = plan.device.model_rom()
    for i in range(2):
        check_range(f"q0[{i}]", float(q0[i]), float(min(lo[i], hi[i])),
                    float(max(lo[i], hi[i])), "rad")
    start = (float(q0[0]), float(q0[1]))
    legs = []
    for lp in plan.legs:
        x0 = np.array([start[0], start[1], 0.0, 0.0])
        trajectory = replace(lp.trajectory, start_pose=start, rest_pose=start)
        legs.append(replace(lp, x0=x0, trajectory=trajectory))
    return replace(plan, legs=tuple(legs))



def _common_gait_unstated(quick: bool) -> list[dict[str, str]]:
    proto = PAPER_PROTOCOLS["gait"]
    cycles = 1 if quick else proto["cycles"]
    return [
        {"condition": "gait amplitude A, phase p(t)", "paper": "not stated for §5",
         "choice": f"A = {proto['amplitude']:g} (the recorded gait), period "
                   f"{proto['period']:.4f} s so p is the time in seconds; {proto['why']}"},
        {"condition": "run length, metrics window", "paper": "not stated",
         "choice": f"{cycles} cycle(s) of {proto['period']:.3f} s, RMSE over the "
                   f"{proto['window']} (the initial offset included)"},
        {"condition": "20 % model error: which way per parameter", "paper": "not stated",
         "choice": f"{proto['nominal_model']}; the signs drawn are in results.json "
                   "(runs.*.legs.right.nominal_signs)"},
        {"condition": "integration, sensing", "paper": "not stated",
         "choice": "controller at 1 kHz with zero-order hold, RK4 plant; exact q, q̇, q̈ "
                   "(`ideal` sensors: the paper simulates no encoder)"},
    ]



def _gait_over(opt: ReproduceOptions) -> dict[str, Any]:
    return {"repetitions": 1} if opt.quick else {}


def experiment_table3(figs: FigureWriter, opt: ReproduceOptions) -> ExperimentOutcome:
    """Paper 001 §5.1, Table III and Fig. 11: four controllers, one protocol."""
    log.info("paper 001 Table III: %s", ", ".join(TABLE_III_CONTROLLERS))
    over = _gait_over(opt)
    runs = {c: run_session(paper_config("gait", c, **over)) for c in TABLE_III_CONTROLLERS}
    proto = PAPER_PROTOCOLS["gait"]
    duration = runs["antsmc"].plan.duration
    late_start = float(proto["period"]) if not opt.quick else duration / 2.0
    late = {c: run_session(paper_config("gait", c, window_start=late_start, **over))
            for c in TABLE_III_CONTROLLERS}
    joints = runs["antsmc"].plan.device.joint_names
    ours = {c: {j: joint_metrics(r)[j]["rmse"] for j in joints} for c, r in runs.items()}
    paper = PAPER_001_TABLE_III
    # Share of the whole-run mean-square error accumulated before late_start: how much of the
    # RMSE is the initial transient from q(0) (computed, backs the explanation below).
    transient_share: dict[str, dict[str, float]] = {}
    for c, r in runs.items():
        leg = first_leg(r)
        e2 = leg.error**2
        early = leg.t < late_start
        transient_share[c] = {j: float(e2[early, i].sum() / max(e2[:, i].sum(), 1e-300))
                              for i, j in enumerate(joints)}
    comparison: dict[str, Any] = {
        "rmse": {c: {j: {"ours": ours[c][j], "paper": paper[c][j],
                         "difference_percent": percent_difference(ours[c][j], paper[c][j])}
                     for j in joints} for c in TABLE_III_CONTROLLERS},
        "ordering": {}, "transient_share": transient_share,
        "late_window_start": late_start,
    }
    statements = []
    for j in joints:
        o = {c: ours[c][j] for c in TABLE_III_CONTROLLERS}
        p = {c: paper[c][j] for c in TABLE_III_CONTROLLERS}
        same, total = concordant_pairs(ranking(o), ranking(p))
        comparison["ordering"][j] = {"ours": list(ranking(o)), "paper": list(ranking(p)),
                                     "concordant_pairs": same, "pairs": total}
        statements.append("* " + ordering_statement(f"**{j}**", o, p))
    o_mean = {c: float(np.mean([ours[c][j] for j in joints])) for c in TABLE_III_CONTROLLERS}
    p_mean = {c: float(np.mean([paper[c][j] for j in joints])) for c in TABLE_III_CONTROLLERS}
    same, total = concordant_pairs(ranking(o_mean), ranking(p_mean))
    comparison["ordering"]["mean"] = {"ours": list(ranking(o_mean)),
                                      "paper": list(ranking(p_mean)),
                                      "concordant_pairs": same, "pairs": total}
    statements.append("* " + ordering_statement("**mean of both joints**", o_mean, p_mean))

    rows = []
    for c in TABLE_III_CONTROLLERS:
        cells = [controller_label(c)]
        for j in joints:
            cells += [f"{ours[c][j]:.4f}", f"{paper[c][j]:.4f}", pct(ours[c][j], paper[c][j])]
        lj = joint_metrics(late[c])
        cells += [" / ".join(f"{lj[j]['rmse']:.4f}" for j in joints),
                  " / ".join(f"{100 * transient_share[c][j]:.0f} %" for j in joints)]
        rows.append(cells)
    headers = ["RMSE [rad]"]
    for j in joints:
        headers += [f"{j} ours", f"{j} paper", "Δ"]
    headers += [f"ours from t = {late_start:.3f} s ({' / '.join(joints)})",
                f"MSE share before {late_start:.3f} s"]
    table = md_table(headers, rows)

    reasons = {
        "pd": "the paper's law and gains (eq. 21, Kp = diag(15, 8), Kd = diag(5, 2)) without "
              "gravity compensation: its error is the gravity and inertial torque divided by "
              "the gains, so it scales with the reference's amplitude and speed, which §5 does "
              "not state (ours: A = 1, 2π s cycle).",
        "smc": "§5.1 prints only the surface (22) and β; the control law and the boundary "
               "layer (Slotine–Li form, φ = 0.2 rad/s) are our reconstruction "
               "(exocore/controllers/smc.py), so this is a textbook SMC with the paper's "
               "gains, not necessarily the paper's SMC.",
        "aitsmc": "only the surface (23) of ref. [24] is printed, with powers that are not "
                  "terminal as printed; ours inverts them (3/5, 3/7) and completes the law "
                  "and adaptation (exocore/controllers/aitsmc.py) — our reading, not the "
                  "paper's implementation.",
        "antsmc": "the paper's law and gains with our reading of the garbled (11c)/(19) "
                  "(C1 = (a/b)K, a boundary layer ‖s‖/η on the same direction, β̂(0) = 0); "
                  "the dead zone ϵ = 0.06 rad stops adaptation while ‖s‖ < 0.06, which leaves "
                  "a residual error of the order of the layer.",
    }
    why = []
    for c in TABLE_III_CONTROLLERS:
        diffs = ", ".join(f"{j} {pct(ours[c][j], paper[c][j])}" for j in joints)
        share = " / ".join(f"{100 * transient_share[c][j]:.0f} %" for j in joints)
        why.append(f"* **{controller_label(c)}** ({diffs}): {reasons[c]} Of its whole-run "
                   f"mean-square error, {share} ({'/'.join(joints)}) accrues before "
                   f"t = {late_start:.3f} s.")
    mostly = [c for c in TABLE_III_CONTROLLERS
              if min(transient_share[c].values()) > 0.5]
    if mostly:
        why.append(f"* For {', '.join(controller_label(c) for c in mostly)} more than half of the "
                   f"whole-run mean-square error on both joints accrues before "
                   f"t = {late_start:.3f} s: their whole-run RMSE mostly measures how fast "
                   "they remove the initial offset of q(0) (set by their surfaces and, for "
                   "the adaptive ones, by β̂(0) = 0), not their tracking afterwards (column "
                   "'ours from t = …').")
    why.append("* For every controller the protocol (A, period, ramp, run length, window, the "
               "signs of the 20 % model error) is ours (table above); the paper states none "
               "of it, so no figure of Table III can be matched without guessing it.")

    t = first_leg(runs["antsmc"]).t
    colors = {"pd": "tab:orange", "smc": "tab:green", "aitsmc": "tab:purple",
              "antsmc": "tab:blue"}
    figures = [figs.save(
        "p001_fig11_tracking_errors", "Paper 001 Fig. 11 — tracking errors q̃ = q − q_d",
        "tracking errors of PD, SMC, AITSMC and ANTSMC, hip and knee [rad]",
        [Panel(f"{j}", f"q̃{i + 1} [rad]",
               tuple(Line(t, -first_leg(runs[c]).error[:, i], controller_label(c), "-",
                          colors[c], 0.8) for c in TABLE_III_CONTROLLERS))
         for i, j in enumerate(joints)])]
    for c in TABLE_III_CONTROLLERS:
        leg = first_leg(runs[c])
        figures.append(figs.save(
            f"p001_table3_{c}_tracking", f"Paper 001 §5.1 — {controller_label(c)} tracking",
            f"{controller_label(c)}: reference q_d (dotted) and q, hip and knee [rad]",
            [Panel(f"{j}", f"q{i + 1} [rad]",
                   (Line(t, leg.ref[:, i], "q_d", ":", "red", 1.4),
                    Line(t, leg.q[:, i], f"q{i + 1}", "-", colors[c])))
             for i, j in enumerate(joints)]))
    limits = first_leg(runs["antsmc"]).torque_limit
    figures.append(figs.save(
        "p001_table3_control_inputs", "Paper 001 §5.1 — control inputs",
        "commanded torques per controller and joint [N·m]; actuator limits dashed",
        [Panel(f"{controller_label(c)} — {j}", f"τ{i + 1} [N·m]",
               (Line(t, first_leg(runs[c]).tau_cmd[:, i], "", "-", colors[c], 0.6),),
               hlines=((float(limits[i]), "limit"), (-float(limits[i]), "")))
         for c in TABLE_III_CONTROLLERS for i, j in enumerate(joints)], ncols=2))
    figures.append(_adaptive_figure(figs, "p001_table3_antsmc_adaptive",
                                    "Paper 001 §5.1 — ANTSMC adaptive estimates (Table III run)",
                                    first_leg(runs["antsmc"])))

    quick_note = " (quick run: one cycle)" if opt.quick else ""
    section = "\n\n".join([
        "## 2. Paper 001 §5.1 — Table III: PD, SMC, AITSMC, ANTSMC (Fig. 11)",
        f"Command: `{opt.command}` (experiment `paper001_table3`; one controller alone: "
        "`exoconsole simulate --routine gait --controller antsmc --paper-conditions --json`)"
        f"{quick_note}.",
        f"Stated by the paper: Table II plant, q(0) = {proto['q0']} rad, q̇(0) = 0, "
        f"{proto['disturbance']}, 20 % model error, the gains of §5/§5.1. Unstated:",
        unstated_table(_common_gait_unstated(opt.quick)),
        f"RMSE over the {runs['antsmc'].metrics['window']['name']} "
        f"(0–{duration:.3f} s) beside Table III; Δ = (ours − paper)/paper:",
        table,
        "Ordering by RMSE (best first), computed from the two tables:",
        "\n".join(statements),
        "Differences and why:",
        "\n".join(why) + diverged_note(runs),
        figure_links(figures),
    ])
    document = {
        "title": "Paper 001 §5.1 Table III: PD, SMC, AITSMC, ANTSMC",
        "source": proto["source"], "protocol": proto,
        "unstated": _common_gait_unstated(opt.quick),
        "controllers": {c: metrics_of(r) for c, r in runs.items()},
        "runs": {c: run_document(r) for c, r in runs.items()},
        "variants": {f"{c}_late": {"what": f"the same run, metrics from t = {late_start:.3f} s",
                                   "metrics": metrics_of(late[c])} for c in TABLE_III_CONTROLLERS},
        "paper": {"source": "paper 001 Table III", "unit": "rad", "metric": "rmse",
                  "rmse": paper, "figures": [11]},
        "comparison": comparison, "figures": figures, "command": opt.command,
    }
    return ExperimentOutcome("paper001_table3", document, section)


def _adaptive_figure(figs: FigureWriter, name: str, title: str, leg: Any) -> dict[str, str]:
    names = leg.internal_names
    units = {"beta_hat0": "b̂0 [N·m]", "beta_hat1": "b̂1 [N·m/rad]",
             "beta_hat2": "b̂2 [N·m·s²/rad²]"}
    panels = [Panel(key.replace("beta_hat", "β̂"), units[key],
                    (Line(leg.t, leg.internals[:, names.index(key)], "", "-", "tab:blue"),))
              for key in ("beta_hat0", "beta_hat1", "beta_hat2") if key in names]
    return figs.save(name, title, "ANTSMC adaptive estimates β̂ = [b̂0, b̂1, b̂2] of the "
                     "uncertainty bound (6), adaptive law (20)", panels)


def experiment_figs7_10(figs: FigureWriter, opt: ReproduceOptions) -> ExperimentOutcome:
    """Paper 001 §5, figs. 7–10: ANTSMC from q(0) = [−0.2, 0]."""
    log.info("paper 001 figs. 7–10: ANTSMC from q(0) = %s", FIGS_7_10_Q0)
    plan = with_initial_position(build_session(paper_config("gait", "antsmc",
                                                            **_gait_over(opt))), FIGS_7_10_Q0)
    result = run_session(plan)
    leg = first_leg(result)
    joints = plan.device.joint_names
    proto = dict(PAPER_PROTOCOLS["gait"])
    proto["q0"] = list(FIGS_7_10_Q0)
    proto["source"] = "paper 001 §5, figs. 7–10"
    unstated = [
        {"condition": "disturbance for figs. 7–10", "paper": "stated only for §5.1",
         "choice": "the §5.1 d(t): Fig. 10 shows the estimated bound of the uncertainties "
                   "'and external disturbances', so they were present"},
        *_common_gait_unstated(opt.quick),
        {"condition": "how q(0) is set", "paper": "q(0) = [−0.2, 0], q̇(0) = 0",
         "choice": "the Table III plan with x0 replaced (paper conditions fix q(0) to the "
                   "protocol's); the reference is unchanged"},
    ]
    m = joint_metrics(result)
    t = leg.t
    figures = []
    for i, (num, j) in enumerate(((7, joints[0]), (8, joints[1]))):
        figures.append(figs.save(
            f"p001_fig{num:02d}_{j}_tracking", f"Paper 001 Fig. {num} — {j} tracking (ANTSMC)",
            f"{j}: q_d (dotted) and q{i + 1} from q(0) = {list(FIGS_7_10_Q0)} [rad]",
            [Panel(f"{j}", f"q{i + 1} [rad]",
                   (Line(t, leg.ref[:, i], "q_d", ":", "red", 1.4),
                    Line(t, leg.q[:, i], f"q{i + 1}", "-", "tab:blue"))),
             Panel(f"{j}: q̃{i + 1} = q{i + 1} − q_d{i + 1}", f"q̃{i + 1} [rad]",
                   (Line(t, -leg.error[:, i], f"q̃{i + 1}", "-", "tab:blue"),))]))
    limits = leg.torque_limit
    figures.append(figs.save(
        "p001_fig09_control_inputs", "Paper 001 Fig. 9 — control inputs (ANTSMC)",
        "commanded torques τ1 (hip), τ2 (knee) [N·m]; actuator limits dashed",
        [Panel(f"{j}", f"τ{i + 1} [N·m]",
               (Line(t, leg.tau_cmd[:, i], f"τ{i + 1}", "-", "tab:blue", 0.7),),
               hlines=((float(limits[i]), "limit"), (-float(limits[i]), "")))
         for i, j in enumerate(joints)]))
    figures.append(_adaptive_figure(figs, "p001_fig10_adaptive",
                                    "Paper 001 Fig. 10 — ANTSMC adaptive estimates", leg))
    rows = [(j, f"{m[j]['rmse']:.4f}", f"{m[j]['mae']:.4f}", f"{m[j]['max_abs']:.4f}",
             f"{m[j]['torque_peak']:.2f}", f"{100 * m[j]['saturation_fraction']:.1f} %",
             f"{m[j]['chattering']:.0f}") for j in joints]
    beta_end = leg.internals[max(leg.completed - 1, 0), 2:5] if leg.internals.shape[1] >= 5 \
        else np.zeros(3)
    section = "\n\n".join([
        "### 2b. Paper 001 §5 — ANTSMC from q(0) = [−0.2, 0] (figs. 7–10)",
        f"Command: `{opt.command}` (experiment `paper001_figs7_10`).",
        "The paper reports no number for this run, only figures; ours are given for "
        "reference. Unstated conditions:",
        unstated_table(unstated),
        md_table(("joint", "RMSE [rad]", "MAE [rad]", "max |q̃| [rad]", "peak τ_cmd [N·m]",
                  "saturated", "chattering [N·m/s]"), rows),
        f"Final adaptive estimates β̂ = [{beta_end[0]:.3f}, {beta_end[1]:.3f}, "
        f"{beta_end[2]:.3f}] (starting from 0)." + diverged_note({"antsmc": result}),
        figure_links(figures),
    ])
    document = {
        "title": "Paper 001 §5 figs. 7–10: ANTSMC from q(0) = [−0.2, 0]",
        "source": proto["source"], "protocol": proto, "unstated": unstated,
        "controllers": {"antsmc": metrics_of(result)},
        "runs": {"antsmc": run_document(result)},
        "variants": {},
        "paper": {"source": "paper 001 §5", "q0": list(FIGS_7_10_Q0), "values": None,
                  "figures": [7, 8, 9, 10], "note": "figures only, no numbers"},
        "comparison": {"final_beta_hat": [float(x) for x in beta_end]},
        "figures": figures, "command": opt.command,
    }
    return ExperimentOutcome("paper001_figs7_10", document, section)


def _k_label(k: tuple[float, float]) -> str:
    return f"antsmc K=({k[0]:g}, {k[1]:g})"


def experiment_fig12(figs: FigureWriter, opt: ReproduceOptions) -> ExperimentOutcome:
    """Paper 001 Fig. 12: ANTSMC convergence for different manifold gains K."""
    log.info("paper 001 Fig. 12: ANTSMC, K × %s", FIG12_K_SCALES)
    over = _gait_over(opt)
    runs: dict[str, SessionResult] = {}
    ks: dict[str, tuple[float, float]] = {}
    for scale in FIG12_K_SCALES:
        k = (round(FIG12_K_BASE[0] * scale, 6), round(FIG12_K_BASE[1] * scale, 6))
        name = _k_label(k)
        ks[name] = k
        runs[name] = run_session(paper_config("gait", "antsmc", gains={"K": k}, **over))
    joints = next(iter(runs.values())).plan.device.joint_names
    gains = next(iter(runs.values())).plan.legs[0].controller.describe()["gains"]
    a, b, eta = float(gains["a"]), float(gains["b"]), float(gains["eta"])
    duration = next(iter(runs.values())).plan.duration
    late_start = float(PAPER_PROTOCOLS["gait"]["period"]) if not opt.quick else duration / 2.0
    rows: list[tuple[str, ...]] = []
    comp: dict[str, dict[str, Any]] = {}
    curves: list[Line] = []
    colors = ("tab:green", "tab:blue", "tab:orange", "tab:red", "tab:purple", "tab:brown")
    for idx, (name, r) in enumerate(runs.items()):
        leg = first_leg(r)
        norm = np.linalg.norm(leg.error, axis=1)
        band = SETTLING_BAND * float(norm[0])
        first, settled = convergence_times(leg.t, norm, band)
        # Reaching phase: the first time the sliding variable enters the boundary layer
        # ‖s‖ ≤ η, from the controller's own internals (s1, s2).
        names = leg.internal_names
        s_norm = np.hypot(leg.internals[:, names.index("s1")],
                          leg.internals[:, names.index("s2")])
        reach, _ = convergence_times(leg.t, s_norm, eta)
        late = leg.t >= late_start
        residual = float(norm[late].max()) if late.any() else None
        e0 = np.abs(leg.error[0])
        eq18 = [eq18_sliding_time(ks[name][i], float(e0[i]), a, b) for i in range(2)]
        m = joint_metrics(r)
        comp[name] = {"K": list(ks[name]), "band": band, "convergence_time": first,
                      "settling_time": settled, "reaching_time": reach,
                      "max_error_norm_after": residual, "eq18_sliding_time": eq18,
                      "rmse": {j: m[j]["rmse"] for j in joints}}
        rows.append((f"({ks[name][0]:g}, {ks[name][1]:g})", seconds_text(reach),
                     seconds_text(first),
                     seconds_text(None if first is None or reach is None else first - reach),
                     " / ".join(f"{x:.3f} s" for x in eq18), seconds_text(settled),
                     "—" if residual is None else f"{residual:.4f}",
                     " / ".join(f"{m[j]['rmse']:.4f}" for j in joints),
                     f"{m[joints[0]]['chattering']:.0f} / {m[joints[1]]['chattering']:.0f}"))
        curves.append(Line(leg.t, norm, f"K = ({ks[name][0]:g}, {ks[name][1]:g})", "-",
                           colors[idx % len(colors)], 0.8))
    band0 = comp[next(iter(comp))]["band"]
    figures = [figs.save(
        "p001_fig12_gain_convergence", "Paper 001 Fig. 12 — ANTSMC with different gains K",
        "error norm ‖q̃(t)‖ [rad] on a log axis, per K; the 10 % band dashed",
        [Panel("first 4 s", "‖q̃‖ [rad]", tuple(curves), logy=True,
               hlines=((band0, f"band {SETTLING_BAND:.0%} of ‖q̃(0)‖"),),
               xlim=(0.0, min(4.0, duration))),
         Panel("whole run", "‖q̃‖ [rad]", tuple(curves), logy=True,
               hlines=((band0, "band"),))])]
    conv = [comp[n]["convergence_time"] for n in runs]
    if any(c is None for c in conv):
        verdict = ("not every K reached the band, so the trend cannot be read "
                   "(see the table)")
        agrees: bool | None = None
    else:
        agrees = is_increasing([float(c) for c in conv])
        trend = ", ".join(f"{float(c):.3f} s" for c in conv)
        verdict = (f"our convergence times for increasing K are {trend}: "
                   + ("they increase with K, as the paper states"
                      if agrees else "they do not increase monotonically with K, so this "
                                     "run does not show the paper's trend"))
    reach_all = [comp[n]["reaching_time"] for n in runs]
    if all(x is not None for x in reach_all):
        times = [float(x) for x in reach_all]
        shorter = all(y < x for x, y in itertools.pairwise(times))
        reach_text = ("The reaching phase t_r (from s(0) = q̃(0) into ‖s‖ ≤ η, while β̂ "
                      "adapts from 0) takes " + ", ".join(f"{x:.3f} s" for x in times)
                      + (" — shorter as K grows" if shorter else "")
                      + "; eq. (18) describes the sliding phase only.")
    else:
        reach_text = "Not every run entered the boundary layer ‖s‖ ≤ η."
    sliding = [None if comp[n]["convergence_time"] is None or comp[n]["reaching_time"] is None
               else float(comp[n]["convergence_time"]) - float(comp[n]["reaching_time"])
               for n in runs]
    if all(x is not None and x > 0.0 for x in sliding):
        phases = [float(x) for x in sliding if x is not None]
        ratios = [y / x for x, y in itertools.pairwise(phases)]
        steps = [FIG12_K_SCALES[i + 1] / FIG12_K_SCALES[i] for i in range(len(ratios))]
        predicted = [st ** (b / a) for st in steps]
        reach_text += (
            " The sliding phase (convergence − t_r) "
            + ("increases" if is_increasing(phases) else "does not increase")
            + " with K: successive ratios " + ", ".join(f"{r:.2f}" for r in ratios)
            + " against eq. (18)'s (K ratio)^{b/a} = "
            + ", ".join(f"{p:.2f}" for p in predicted) + ".")
        comparison_sliding: dict[str, Any] = {"sliding_phase": phases, "ratios": ratios,
                                              "eq18_ratios": predicted,
                                              "increasing": is_increasing(phases)}
    else:
        comparison_sliding = {"sliding_phase": sliding}
    residuals = [comp[n]["max_error_norm_after"] for n in runs]
    above = [n for n, x in zip(runs, residuals, strict=True) if x is not None and x > band0]
    settle_text = (
        f"After t = {late_start:.3f} s the error norm peaks at "
        + ", ".join("—" if x is None else f"{x:.4f}" for x in residuals)
        + f" rad against a band of {band0:.4f} rad"
        + (f": {len(above)} of {len(residuals)} runs leave the band again, so their "
           "settling time is the time of the last excursion late in the run — the residual "
           "error that d(t), the boundary layer η and the dead zone ϵ leave, not the "
           "convergence the figure shows." if above else
           ": every run stays in the band after its convergence."))
    comparison = {"per_gain": comp, "paper_claim": "smaller K converges faster",
                  "sliding": comparison_sliding,
                  "ours_increasing_with_K": agrees}
    unstated = [
        {"condition": "which gain, which values", "paper": "\"different gains\"; values in the "
                                                           "figure only",
         "choice": f"K of (8), both joints scaled by {FIG12_K_SCALES} × diag{FIG12_K_BASE}: "
                   "(18) makes the convergence time depend on K alone"},
        {"condition": "q(0), disturbance, model error", "paper": "not restated for Fig. 12",
         "choice": "Table III's comparison conditions (q(0) = [−0.1, −0.1], d(t), 20 %)"},
        {"condition": "convergence / settling", "paper": "not defined",
         "choice": f"band = {SETTLING_BAND:.0%} of ‖q̃(0)‖ = {band0:.4f} rad; convergence "
                   "= first entry into the band, settling = no exit afterwards"},
        *_common_gait_unstated(opt.quick),
    ]
    section = "\n\n".join([
        "## 3. Paper 001 Fig. 12 — ANTSMC convergence with different gains",
        f"Command: `{opt.command}` (experiment `paper001_fig12_gains`; one gain alone: "
        "`exoconsole simulate --routine gait --controller antsmc --paper-conditions "
        "--gain K=0.6,0.4 --json`).",
        "The paper: \"with smaller gains, the convergence to the desired trajectory is "
        "faster\", as eq. (18), t_s = K^{b/a} a/(a − b) |q̃(t_r)|^{1−b/a}, implies. It "
        "gives no numbers. Unstated conditions:",
        unstated_table(unstated),
        md_table(("K (hip, knee)", f"reaching t_r (‖s‖ ≤ η = {eta:g})", "convergence",
                  "convergence − t_r", "eq. (18) from q̃(0), hip / knee", "settling",
                  f"max ‖q̃‖ after {late_start:.3f} s [rad]", "RMSE [rad] hip / knee",
                  "chattering [N·m/s] hip / knee"), rows),
        f"Computed: {verdict}. {reach_text} Eq. (18) is the sliding phase alone (s = 0 "
        "reached at t_r), with q̃(t_r) = q̃(0) as an upper value; it scales as K^{3/5}. "
        f"{settle_text}"
        + diverged_note(runs),
        figure_links(figures),
    ])
    document = {
        "title": "Paper 001 Fig. 12: ANTSMC with different gains K",
        "source": "paper 001 §5.1, Fig. 12", "protocol": dict(PAPER_PROTOCOLS["gait"]),
        "unstated": unstated,
        "controllers": {n: metrics_of(r) for n, r in runs.items()},
        "runs": {n: run_document(r) for n, r in runs.items()},
        "variants": {},
        "paper": {"source": "paper 001 §5.1, Fig. 12", "claim": "smaller gains converge faster",
                  "equation": "(18)", "values": None, "figures": [12]},
        "comparison": comparison, "figures": figures, "command": opt.command,
    }
    return ExperimentOutcome("paper001_fig12_gains", document, section)

