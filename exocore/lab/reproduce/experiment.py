"""What every experiment shares: its options, its outcome, and reading a session's result."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from exocore.config import check_fields, param
from exocore.lab.reproduce.comparison import controller_label, md_table
from exocore.session.result import SessionResult


@dataclass(frozen=True, slots=True)
class ExperimentOutcome:
    name: str
    document: dict[str, Any]  # results.json's experiments[name]
    section: str  # its report.md section (markdown)


@dataclass(frozen=True, slots=True)
class ReproduceOptions:
    quick: bool = param(False, doc="one routine cycle per run (tests); not comparable with "
                                   "the papers")
    dpi: int = param(100, 30, 600, "dots per inch", "of the PNG figures")
    command: str = param("exoconsole reproduce --out reproduce-out",
                         doc="as written into the report")

    def __post_init__(self) -> None:
        check_fields(self)


def run_document(result: SessionResult) -> dict[str, Any]:
    """The run's summary without its metrics (those go under ``controllers``)."""
    s = result.summary()
    s.pop("metrics")
    return s


def metrics_of(result: SessionResult) -> dict[str, Any]:
    m: dict[str, Any] = result.summary()["metrics"]
    return m


def joint_metrics(result: SessionResult) -> dict[str, dict[str, float]]:
    j: dict[str, dict[str, float]] = result.metrics["joints"]
    return j


def first_leg(result: SessionResult) -> Any:
    return result.results[result.plan.legs[0].leg]


def diverged_note(results: dict[str, SessionResult]) -> str:
    bad = [f"{controller_label(k)} (after {first_leg(r).completed} of {first_leg(r).t.size} "
           "samples)" for k, r in results.items() if first_leg(r).diverged]
    return "" if not bad else ("\n\n**Warning:** diverged: " + ", ".join(bad) + ".")


def unstated_table(rows: Sequence[dict[str, str]]) -> str:
    return md_table(("condition", "the paper", "our choice, and why"),
                    ((r["condition"], r["paper"], r["choice"]) for r in rows))

