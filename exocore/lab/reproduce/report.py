"""The whole reproduction: every experiment in turn, then ``results.json`` and ``report.md``."""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from exocore.lab.reproduce.acl_thosmc import experiment_acl
from exocore.lab.reproduce.experiment import ExperimentOutcome, ReproduceOptions
from exocore.lab.reproduce.figures import FigureWriter
from exocore.lab.reproduce.gait_antsmc import (
    experiment_fig12,
    experiment_figs7_10,
    experiment_table3,
)
from exocore.lab.reproduce.hybrid_force import experiment_hybrid
from exocore.metrics import SCHEMA_VERSION
from exocore.validation import ConfigError

log = logging.getLogger(__name__)

REPORT_SCHEMA: dict[str, Any] = {"name": "exoconsole.reproduce", "version": 1,
                                 "metrics_schema_version": SCHEMA_VERSION}


# ------------------------------------------------------------------------------------------
# The whole reproduction

EXPERIMENTS: tuple[Callable[[FigureWriter, ReproduceOptions], ExperimentOutcome], ...] = (
    experiment_acl, experiment_table3, experiment_figs7_10, experiment_fig12,
    experiment_hybrid,
)


@dataclass(frozen=True, slots=True)
class ReproduceResult:
    out_dir: Path
    document: dict[str, Any]  # what results.json holds
    report: Path
    results: Path
    figures: tuple[Path, ...] = field(default_factory=tuple)

    def summary_lines(self) -> list[str]:
        """A few lines for the terminal: where things are and the headline numbers."""
        lines = [f"report:  {self.report}", f"results: {self.results}",
                 f"figures: {len(self.figures)} in {self.out_dir / 'figures'}"]
        for name, exp in self.document["experiments"].items():
            if exp.get("skipped"):
                lines.append(f"{name}: skipped — {exp['skipped']}")
                continue
            lines.append(f"{name}: {', '.join(exp['controllers'])}")
        return lines


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _finite(obj: Any) -> Any:
    """JSON has no NaN/inf: they become None (and the report says what is missing)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def reproduce(out_dir: str | Path, options: ReproduceOptions | None = None) -> ReproduceResult:
    """Run every experiment, write ``report.md``, ``results.json`` and ``figures/*.png``."""
    opt = options or ReproduceOptions()
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError("out", f"--out: {str(out)!r} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("out", f"--out: cannot create {str(out)!r} ({exc.strerror})") from exc
    figs = FigureWriter(out, opt.dpi)
    outcomes = []
    for k, experiment in enumerate(EXPERIMENTS, 1):
        log.info("experiment %d/%d", k, len(EXPERIMENTS))
        outcomes.append(experiment(figs, opt))
    document = _finite({
        "schema": REPORT_SCHEMA, "quick": opt.quick, "command": opt.command,
        "experiments": {o.name: o.document for o in outcomes},
    })
    results = out / "results.json"
    results.write_text(json.dumps(document, indent=2, default=_json_default, allow_nan=False)
                       + "\n", encoding="utf-8")
    report = out / "report.md"
    report.write_text(_report(outcomes, opt), encoding="utf-8")
    log.info("wrote %s, %s and %d figures", report, results, len(figs.written))
    return ReproduceResult(out, document, report, results, tuple(figs.written))


def _report(outcomes: Sequence[ExperimentOutcome], opt: ReproduceOptions) -> str:
    head = [
        "# exoconsole reproduce — the papers' numerical experiments, re-run",
        f"Made by `{opt.command}`. Every number below is computed by that run; the papers' "
        "numbers are quoted beside ours with the difference Δ = (ours − paper)/paper. "
        "Nothing was tuned to a paper's figure. Metrics follow the schema-v1 document of "
        "`exoconsole simulate --json` (results.json, `experiments.<name>.controllers`). "
        "SI units unless a column says degrees.",
    ]
    if opt.quick:
        head.append("**Quick run:** every experiment is shortened to one routine cycle; the "
                    "numbers are NOT comparable with the papers'. Run without `--quick` for "
                    "the reproduction.")
    head.append("Contents: " + ", ".join(f"`{o.name}`" for o in outcomes) + ".")
    return "\n\n".join(head + [o.section for o in outcomes]) + "\n"

