"""Re-run the papers' numerical experiments: ``report.md``, ``results.json`` and PNG figures.

One module per paper (:mod:`.acl_thosmc`, :mod:`.gait_antsmc`, :mod:`.hybrid_force`), the figures
(:mod:`.figures`), the comparisons (:mod:`.comparison`), what experiments share
(:mod:`.experiment`) and the whole run with its report (:mod:`.report`); this package
re-exports their public names.

``exoconsole reproduce --out DIR`` runs, under the protocols fixed in
:data:`exocore.session.PAPER_PROTOCOLS` before any comparison was made:

1. ``paper000_acl_thosmc`` — paper 000 §6.1 (figs. 10–13): THOSMC on the knee–ankle model,
   MAE and std of the tracking error per joint;
2. ``paper001_table3`` — paper 001 §5.1, Table III (Fig. 11): PD, SMC, AITSMC and ANTSMC from
   q(0) = [−0.1, −0.1] rad with d(t) and 20 % model error, RMSE per joint and the controllers'
   ordering; ``paper001_figs7_10`` — the ANTSMC run of §5 (figs. 7–10) from
   q(0) = [−0.2, 0] rad;
3. ``paper001_fig12_gains`` — paper 001 Fig. 12: ANTSMC with different sliding-manifold gains
   K, the error norm ‖q̃(t)‖ and its convergence and settling times;
4. ``paper002_hybrid`` — paper 002 (its results section is empty, so a demonstration, not a
   reproduction): position-only vs hybrid position–force control against a resisting
   virtual user, the peak interaction torque and the tracking.

Every number in the report is computed by the run that writes it — ours beside the paper's,
the difference in per cent, the ordering of the controllers; nothing is tuned to match a
paper (the gains are the papers', or the catalogue defaults where a paper is silent).
Metrics are schema-v1 documents (:func:`exocore.metrics.metrics_document`, i.e.
``SessionResult.summary()["metrics"]``), so results.json reads like ``simulate --json``::

    {"schema": {...}, "quick": bool, "command": str,
     "experiments": {name: {"title", "source", "protocol", "unstated", "controllers":
                            {controller: metrics_document}, "runs": {controller: summary
                            without metrics}, "variants", "paper", "comparison",
                            "figures", "command"}}}

Decisions where the brief and the papers are silent, and why:

* The **q(0) of figs. 7–10** is set by building the paper plan and replacing each leg's x0
  (:func:`with_initial_position`): ``SessionConfig.start_pose`` is ignored under
  ``paper_conditions``, whose q(0) is the protocol's. With no lead-in the trajectory does
  not depend on the start pose, so only x0 changes.
* **Fig. 12's gain** is K of the manifold (8): the text says "with smaller gains the
  convergence … is faster", "proportional to the gains" as in (18), where only K (and a, b)
  appear. Both joints' K are scaled together, keeping the §5 ratio 0.3 : 0.2, by
  :data:`FIG12_K_SCALES`. The figure's q(0) is not stated; it follows Table III's comparison
  ("for all controllers", q(0) = [−0.1, −0.1]).
* **Convergence** (Fig. 12) has no definition in the paper. The band is
  :data:`SETTLING_BAND` (10 %) of ‖q̃(0)‖; the *convergence time* is the first time ‖q̃‖ ≤
  band, the *settling time* the time after which ‖q̃‖ never leaves the band again (None when
  it leaves it before the end: the disturbance and the boundary layer keep a residual error).
* **Orderings** are by RMSE per joint, ascending (best first), ties broken by name; the
  agreement with the paper is the number of controller pairs in the same order.
* **Figures** use each paper's own convention: paper 000 plots degrees and e = q_d − q,
  paper 001 radians and q̃ = q − q_d. The control inputs are the *commanded* torques (before
  saturation, as the metrics' ``torque_peak``), with the actuator limits dashed.
* **Paper 002's demonstration** (no paper numbers exist) runs three sessions through
  :class:`~exocore.session.SessionConfig` (:func:`~.hybrid_force.hybrid_config`: user
  ``resist``, controller ``hybrid``, ``force_reference = "gait"``): the clinical default
  patient (75 kg, 1.75 m, de Leva segments) in the virtual-user plant with the default
  :class:`~exocore.models.virtual_user.CuffParams`, resisting with the default
  :class:`~exocore.models.virtual_user.Resist` impedance about its start pose; paper 001's
  gait at the session defaults (A = 0.6, 6 s cycles, 9 s ramp), started at its first point
  with no lead-in or lead-out, and ``rom_margin = 0`` so the gait is run as the gait (its
  standing pose is the knee's ROM end; a 5° margin would shift it); the metrics keep the
  session's 5° for ``rom_margin_time``. The hybrid's ``coupling_damping`` stays at its
  default (the session would set these cuffs' damping). The force reference is the
  session's: the :class:`~exocore.routines.force_reference.GaitInteractionProfile` scaled
  by the patient's 75 kg — until the split it was built by hand at the profile's default
  75.16 kg (the OpenSim subject's), so the two hybrid runs' figures moved by < 1 %
  (position-only, which ignores F*, is bit-for-bit the same). *Position-only* is the hybrid
  controller's own position law (11) with force mode made unreachable (band 100 N·m,
  γ_on = 0, bounds ±200 N·m), so the comparison isolates the handover. Three runs:
  position-only and the hybrid at every default gain with exact sensing (the papers'
  simulation conditions), and the hybrid at its defaults on the session's clinical sensor
  (:data:`~.hybrid_force.HYBRID_ENCODER`: 12-bit encoder, ESO told the measured interaction
  torque). The report computes hybrid.py's force-rate condition c·K2·B < 1 for these cuffs
  (B the coupling's joint damping, :func:`cuff_joint_damping`) with the defaults' bounded
  K̄2* and with the unbounded design K2* (which violates it).
* **Decimation**: figures draw at most 2000 points per line (:func:`envelope_decimate`:
  the minimum and maximum of each of 1000 buckets), which keeps peaks and chattering
  visible.
* ``quick``: the same experiments, each shortened to one routine cycle, for tests. Its
  numbers are not comparable with the papers', and the report says so at the top.
"""

from exocore.lab.reproduce.acl_thosmc import PAPER_000_SIMULATION, experiment_acl
from exocore.lab.reproduce.comparison import (
    LABELS,
    concordant_pairs,
    convergence_times,
    eq18_sliding_time,
    is_increasing,
    md_table,
    ordering_statement,
    percent_difference,
    ranking,
)
from exocore.lab.reproduce.experiment import ExperimentOutcome, ReproduceOptions
from exocore.lab.reproduce.figures import FigureWriter, Line, Panel, envelope_decimate
from exocore.lab.reproduce.gait_antsmc import (
    FIG12_K_SCALES,
    FIGS_7_10_Q0,
    PAPER_001_TABLE_III,
    SETTLING_BAND,
    TABLE_III_CONTROLLERS,
    experiment_fig12,
    experiment_figs7_10,
    experiment_table3,
    with_initial_position,
)
from exocore.lab.reproduce.hybrid_force import cuff_joint_damping, experiment_hybrid
from exocore.lab.reproduce.report import (
    EXPERIMENTS,
    REPORT_SCHEMA,
    ReproduceResult,
    reproduce,
)

__all__ = [
    "EXPERIMENTS", "FIG12_K_SCALES", "FIGS_7_10_Q0", "LABELS", "PAPER_000_SIMULATION",
    "PAPER_001_TABLE_III", "REPORT_SCHEMA", "SETTLING_BAND", "TABLE_III_CONTROLLERS",
    "ExperimentOutcome", "FigureWriter", "Line", "Panel", "ReproduceOptions",
    "ReproduceResult", "concordant_pairs", "convergence_times", "cuff_joint_damping",
    "envelope_decimate", "eq18_sliding_time", "experiment_acl", "experiment_fig12",
    "experiment_figs7_10", "experiment_hybrid", "experiment_table3", "is_increasing",
    "md_table", "ordering_statement", "percent_difference", "ranking", "reproduce",
    "with_initial_position",
]
