"""Mutation score per file from ``mutmut results --all true`` (stdin), for ``make mutate``.

Equivalent mutants are listed in tests/mutation_equivalents.md, one per line as
``- `mutant name`: reason``; the score is killed / (generated − equivalent).
"""

from __future__ import annotations

import re
import sys
from collections import Counter, defaultdict
from pathlib import Path

FILES = {"exocore.supervisor": "exocore/supervisor.py",
         "exocore.runtime.states": "exocore/runtime/states.py",
         "exocore.runtime.stop_sequence": "exocore/runtime/stop_sequence.py",
         "exocore.runtime.loop": "exocore/runtime/loop.py"}
KILLED = {"killed", "timeout", "segfault"}  # a mutant that crashes or hangs the tests is caught
#: The ControlLoop methods that start, cut and end a stop (the Makefile's STOP_SEQUENCE, with
#: the whole of stop_sequence.py); the rest of loop.py is not run.
STOP_SEQUENCE = ("_handle", "_supervise", "_fault", "_enter_stop", "_cut", "_stop_progress",
                 "_torque_off")


def _selected(name: str) -> bool:
    if not name.startswith("exocore.runtime.loop."):
        return True
    return any(f"ǁControlLoopǁ{m}__mutmut_" in name for m in STOP_SEQUENCE)


def _rank(status: str) -> int:
    return 3 if status in KILLED else 0 if status == "not checked" else 1 if status == "no tests" \
        else 2


def main() -> int:
    listed = Path(__file__).with_name("mutation_equivalents.md").read_text(encoding="utf-8")
    equivalent = set(re.findall(r"^- `([^`]+)`", listed, flags=re.M))
    counts: dict[str, Counter[str]] = defaultdict(Counter)
    survivors: list[str] = []
    # Results of several runs may be concatenated (a file checked in parts, each in its own
    # copy of the tree): a mutant counts as killed if any run killed it.
    best: dict[str, str] = {}
    for line in sys.stdin:
        name, _, status = line.strip().rpartition(": ")
        if "__mutmut_" not in name:
            continue
        if _rank(status) > _rank(best.get(name, "not checked")) or name not in best:
            best[name] = status
    for name, status in best.items():
        module = next((m for m in FILES if name.startswith(m + ".")), None)
        if module is None or not _selected(name):
            continue
        c = counts[FILES[module]]
        c["generated"] += 1
        if name in equivalent:
            c["equivalent"] += 1
        elif status in KILLED:
            c["killed"] += 1
        elif status == "not checked":
            c["not checked"] += 1
        else:
            c[status] += 1
            survivors.append(f"{name}: {status}")
    out = sys.stdout
    out.write(f"{'file':<34}{'generated':>10}{'checked':>8}{'killed':>8}{'equivalent':>11}"
              f"{'alive':>7}{'score':>9}\n")
    for path in FILES.values():
        c = counts[path]
        checked = c["generated"] - c["not checked"]
        alive = checked - c["killed"] - c["equivalent"]
        live = checked - c["equivalent"]
        # Score over the mutants checked (killed / (checked − equivalent)).
        score = f"{100.0 * c['killed'] / live:.1f} %" if live else "-"
        out.write(f"{path:<34}{c['generated']:>10}{checked:>8}{c['killed']:>8}"
                  f"{c['equivalent']:>11}{alive:>7}{score:>9}\n")
    for s in survivors:
        out.write(f"not killed: {s}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
