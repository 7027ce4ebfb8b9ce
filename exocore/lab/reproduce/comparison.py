"""Comparing our numbers with a paper's: differences, orderings, convergence times, tables.

Pure functions of numbers and names (tested directly), shared by every paper's experiment.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence

import numpy as np

from exocore.validation import ConfigError

LABELS = {"pd": "PD", "smc": "SMC", "aitsmc": "AITSMC", "antsmc": "ANTSMC", "thosmc": "THOSMC"}


def percent_difference(ours: float, paper: float) -> float:
    """(ours − paper) / paper in per cent."""
    if paper == 0.0:
        raise ConfigError("paper", "the paper's value is 0: no relative difference")
    return 100.0 * (ours - paper) / paper


def ranking(values: dict[str, float]) -> tuple[str, ...]:
    """Keys by ascending value (best first for an error), ties broken by name."""
    return tuple(sorted(values, key=lambda k: (values[k], k)))


def concordant_pairs(ours: Sequence[str], paper: Sequence[str]) -> tuple[int, int]:
    """(pairs ordered as in ``paper``, all pairs) of two orderings of the same names."""
    if set(ours) != set(paper):
        raise ConfigError("ordering", "the two orderings do not hold the same names")
    pos = {k: i for i, k in enumerate(paper)}
    same = total = 0
    for i in range(len(ours)):
        for j in range(i + 1, len(ours)):
            total += 1
            same += pos[ours[i]] < pos[ours[j]]
    return same, total


def controller_label(name: str) -> str:
    return LABELS.get(name, name)


def ordering_statement(what: str, ours: dict[str, float], paper: dict[str, float]) -> str:
    """One sentence comparing the paper's ordering with ours (computed from the values)."""
    o, p = ranking(ours), ranking(paper)
    same, total = concordant_pairs(o, p)
    verdict = ("the same order" if o == p
               else f"{same} of {total} pairs in the paper's order")
    best = (f"both best with {controller_label(o[0])}" if o[0] == p[0]
            else f"best: paper {controller_label(p[0])}, ours {controller_label(o[0])}")
    return (f"{what} — paper: {' < '.join(controller_label(k) for k in p)}; "
            f"ours: {' < '.join(controller_label(k) for k in o)} ({verdict}; {best}).")


def convergence_times(t: np.ndarray, norm: np.ndarray, band: float
                      ) -> tuple[float | None, float | None]:
    """(first time ``norm`` ≤ band, time from which it stays ≤ band); None when never."""
    inside = norm <= band
    if not inside.any():
        return None, None
    first = float(t[int(np.argmax(inside))])
    if not inside[-1]:
        return first, None
    outside = np.flatnonzero(~inside)
    settled = float(t[0]) if outside.size == 0 else float(t[outside[-1] + 1])
    return first, settled


def eq18_sliding_time(k: float, error0: float, a: float, b: float) -> float:
    """Paper 001 eq. (18): the time on s = 0 from q̃(t_r) to 0,
    t_s = K^{b/a} · a/(a − b) · |q̃(t_r)|^{1 − b/a}  [s]."""
    return float(k ** (b / a) * a / (a - b) * abs(error0) ** (1.0 - b / a))


def is_increasing(values: Sequence[float]) -> bool:
    return all(x < y for x, y in itertools.pairwise(values))


def md_table(headers: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A markdown table; a "|" inside a cell (|F|, max |e|) is escaped so it stays one cell."""
    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    out = [line(headers), "|" + "---|" * len(headers)]
    out.extend(line(r) for r in rows)
    return "\n".join(out)


def pct(ours: float, paper: float) -> str:
    return f"{percent_difference(ours, paper):+.0f} %"


def seconds_text(value: float | None) -> str:
    return "—" if value is None else f"{value:.3f} s"

