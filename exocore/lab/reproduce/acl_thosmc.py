"""Paper 000 §6.1 (figs. 10–13): THOSMC on the knee–ankle model, MAE and std per joint."""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from exocore.lab.reproduce.comparison import md_table, pct, percent_difference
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
from exocore.session.result import run_session

log = logging.getLogger(__name__)

#: Paper 000 §6.1, numerical results [deg].
PAPER_000_SIMULATION: dict[str, dict[str, float]] = {
    "knee": {"mae_deg": 0.0262, "std_deg": 0.0836},
    "ankle": {"mae_deg": 0.4477, "std_deg": 0.9917},
}
ACL_LATE_WINDOW = 10.0  # [s] the ankle's initial 35° offset has decayed by then
TABLE4_K = (10.0, 10.0)  # [°/s³] paper 000 Table 4 as printed


def experiment_acl(figs: FigureWriter, opt: ReproduceOptions) -> ExperimentOutcome:
    """Paper 000 §6.1: THOSMC on the knee–ankle model (Table 3 plant, Table 4 gains)."""
    log.info("paper 000 §6.1: THOSMC, ACL routine")
    over: dict[str, Any] = {"repetitions": 1} if opt.quick else {}
    main = run_session(paper_config("acl", "thosmc", **over))
    duration = main.plan.duration
    late_start = min(ACL_LATE_WINDOW, duration / 2.0)
    late = run_session(paper_config("acl", "thosmc", window_start=late_start, **over))
    table4 = run_session(paper_config("acl", "thosmc", gains={"K": TABLE4_K}, **over))
    proto = PAPER_PROTOCOLS["acl"]
    ours, paper = joint_metrics(main), PAPER_000_SIMULATION
    joints = main.plan.device.joint_names
    leg = first_leg(main)
    e0_deg = np.degrees(np.abs(leg.error[0]))

    unstated = [
        {"condition": "ankle reference", "paper": "coefficients omitted",
         "choice": proto["ankle"]},
        {"condition": "gravity direction (base pitch)", "paper": "eq. (3) as printed",
         "choice": proto["plant"]},
        {"condition": "units of Table 4's gains; K", "paper": "Table 4, K = diag(10, 10)",
         "choice": proto["gains"] + ": Table 4's K cannot hold the leg against gravity "
                   "(variant below)"},
        {"condition": "nominal model, disturbance", "paper": "not stated",
         "choice": proto["nominal_model"] + "; no disturbance"},
        {"condition": "run length", "paper": "not stated (the experiment: 3 cycles)",
         "choice": f"{main.plan.config.repetitions} cycle(s) of {proto['cycle_duration']:.3f}"
                   " s, the knee series' own period 2π/0.35 s"},
        {"condition": "MAE/std window; std of what", "paper": "not stated",
         "choice": f"{proto['window']}; std is the population std of e = q_d − q"},
        {"condition": "integration, sensing", "paper": "not stated",
         "choice": "1 kHz control with zero-order hold, RK4 plant; exact q, q̇, q̈ (THOSMC "
                   "needs ë; `ideal` sensors)"},
    ]
    comparison = {j: {m: {"ours": ours[j][m], "paper": paper[j][m],
                          "difference_percent": percent_difference(ours[j][m], paper[j][m])}
                      for m in ("mae_deg", "std_deg")} for j in joints}
    rows = [(j, f"{ours[j]['mae_deg']:.4f}°", f"{paper[j]['mae_deg']:.4f}°",
             pct(ours[j]["mae_deg"], paper[j]["mae_deg"]), f"{ours[j]['std_deg']:.4f}°",
             f"{paper[j]['std_deg']:.4f}°", pct(ours[j]["std_deg"], paper[j]["std_deg"]),
             f"{ours[j]['torque_peak']:.2f} N·m", f"{100 * ours[j]['saturation_fraction']:.1f} %")
            for j in joints]
    table = md_table(("joint", "MAE ours", "MAE paper", "Δ", "std ours", "std paper", "Δ",
                      "peak τ_cmd", "saturated"), rows)
    lj, tj = joint_metrics(late), joint_metrics(table4)
    var_rows = [("whole run (the protocol)", *(f"{ours[j]['mae_deg']:.4f}° / "
                                              f"{ours[j]['std_deg']:.4f}°" for j in joints)),
                (f"from t = {late_start:g} s", *(f"{lj[j]['mae_deg']:.4f}° / "
                                                 f"{lj[j]['std_deg']:.4f}°" for j in joints)),
                (f"Table 4's K = diag{TABLE4_K} °/s³, whole run",
                 *(f"{tj[j]['mae_deg']:.4f}° / {tj[j]['std_deg']:.4f}°" for j in joints))]
    variants = {
        "window_late": {"what": f"the same run, metrics from t = {late_start:g} s",
                        "metrics": metrics_of(late)},
        "table4_K": {"what": f"Table 4's K = diag{TABLE4_K} °/s³ (as printed)",
                     "metrics": metrics_of(table4)},
    }

    def direction(j: str, m: str) -> str:
        d = percent_difference(ours[j][m], paper[j][m])
        return f"{abs(d):.0f} % {'below' if d < 0 else 'above'}"

    knee, ankle = joints
    why = [
        f"* **{knee}**: our MAE is {direction(knee, 'mae_deg')} the paper's and our std "
        f"{direction(knee, 'std_deg')}. The law and Table 4's gains are the paper's except "
        f"K, raised from diag{TABLE4_K} to diag{tuple(main.plan.legs[0].controller.describe()['gains']['K'])} "  # noqa: E501
        f"°/s³: with Table 4's K the knee MAE is {tj[knee]['mae_deg']:.3f}° "
        f"({pct(tj[knee]['mae_deg'], paper[knee]['mae_deg'])} from the paper), so the paper's "
        "figure was not obtained with K as printed (or not in the units we read). A larger K "
        "tracks better and chatters more (README, THOSMC K trade-off); we did not tune K to "
        f"the paper's MAE. The knee starts {e0_deg[0]:.2f}° off its reference; from "
        f"t = {late_start:g} s its std is {lj[knee]['std_deg']:.4f}°, so our whole-run std "
        "is that initial transient.",
        f"* **{ankle}**: not comparable in figure. The paper omits its ankle coefficients; "
        f"our ankle routine rests at 35°, so the paper's q2(0) = 0 starts it "
        f"{e0_deg[1]:.1f}° off, and the whole-run MAE is the decay of that offset "
        f"({direction(ankle, 'mae_deg')} the paper's). From t = {late_start:g} s the ankle "
        f"MAE is {lj[ankle]['mae_deg']:.4f}° (knee {lj[knee]['mae_deg']:.4f}°).",
    ]
    t = leg.t
    ref_deg, q_deg = np.degrees(leg.ref[:, 0:2]), np.degrees(leg.q)
    err_deg = np.degrees(leg.error)
    limits = leg.torque_limit
    figures = []
    for i, (num, j) in enumerate(((10, knee), (11, ankle))):
        figures.append(figs.save(
            f"p000_fig{num}_{j}_tracking", f"Paper 000 Fig. {num} — {j} tracking (THOSMC)",
            f"{j}: reference q_d{i + 1} (dotted) and q{i + 1} [deg]",
            [Panel(f"{j} joint", f"q{i + 1} [deg] (model coordinates)",
                   (Line(t, ref_deg[:, i], "q_d (reference)", ":", "red", 1.4),
                    Line(t, q_deg[:, i], f"q{i + 1}", "-", "tab:blue" if i == 0 else "green")))]))
    for i, (num, j) in enumerate(((12, knee), (13, ankle))):
        figures.append(figs.save(
            f"p000_fig{num}_{j}_error", f"Paper 000 Fig. {num} — {j} tracking error (THOSMC)",
            f"{j}: tracking error e{i + 1} = q_d{i + 1} − q{i + 1} [deg]",
            [Panel(f"{j} joint", f"e{i + 1} [deg]",
                   (Line(t, err_deg[:, i], f"e{i + 1}", "-", "tab:blue"),)),
             Panel(f"{j} joint, from t = {late_start:g} s", f"e{i + 1} [deg]",
                   (Line(t, err_deg[:, i], f"e{i + 1}", "-", "tab:blue"),),
                   xlim=(late_start, float(t[-1])))]))
    figures.append(figs.save(
        "p000_control_inputs", "Paper 000 §6.1 — control inputs (THOSMC)",
        "commanded torques τ1 (knee), τ2 (ankle) [N·m]; actuator limits dashed",
        [Panel(f"{j}", f"τ{i + 1} [N·m]",
               (Line(t, leg.tau_cmd[:, i], f"τ{i + 1} commanded", "-", "tab:purple", 0.7),),
               hlines=((float(limits[i]), "limit"), (-float(limits[i]), "")))
         for i, j in enumerate(joints)]))

    quick_note = " (quick run: one cycle)" if opt.quick else ""
    section = "\n\n".join([
        "## 1. Paper 000 §6.1 — THOSMC on the knee–ankle exoskeleton (figs. 10–13)",
        f"Command: `{opt.command}` (experiment `paper000_acl_thosmc`; the same run alone: "
        "`exoconsole simulate --routine acl --controller thosmc --paper-conditions --json`)"
        f"{quick_note}.",
        "Stated by the paper: Table 3 plant, Table 4 gains, q(0) = [−90°, 0], q̇(0) = 0, "
        "the straight-leg-extension routine. Conditions it leaves unstated:",
        unstated_table(unstated),
        f"Results, {main.metrics['window']['name']} "
        f"({main.metrics['window']['start']:.3f}–{main.metrics['window']['end']:.3f} s):",
        table,
        "Variants (MAE / std):",
        md_table(("run", *joints), var_rows),
        "Differences and why:",
        "\n".join(why) + diverged_note({"thosmc": main}),
        figure_links(figures),
    ])
    document = {
        "title": "Paper 000 §6.1: THOSMC, knee–ankle, straight-leg extension",
        "source": proto["source"], "protocol": proto, "unstated": unstated,
        "controllers": {"thosmc": metrics_of(main)},
        "runs": {"thosmc": run_document(main)},
        "variants": variants,
        "paper": {"source": "paper 000 §6.1", "unit": "deg", "joints": paper,
                  "figures": [10, 11, 12, 13]},
        "comparison": comparison, "figures": figures, "command": opt.command,
    }
    return ExperimentOutcome("paper000_acl_thosmc", document, section)

