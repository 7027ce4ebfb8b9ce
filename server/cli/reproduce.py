"""``exoconsole reproduce``: re-run the papers' numerical experiments.

    exoconsole reproduce [--out DIR] [--quick] [--json]

Writes ``DIR/report.md`` (ours beside the papers' numbers, the protocol choices, figure
links), ``DIR/results.json`` (schema-v1 metrics per experiment and controller) and
``DIR/figures/*.png``; see :mod:`exocore.lab.reproduce`. ``--quick`` shortens every run to
one routine cycle (for tests; not comparable with the papers). ``--json`` prints
results.json to stdout instead of the summary lines. Progress goes to the log (stderr).

Wired into :mod:`server.cli.main` by :func:`add_parser`.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from typing import Any

from exocore.lab.reproduce import ReproduceOptions, reproduce
from server.cli.options import check_output_dir

DEFAULT_OUT = "reproduce-out"


def _command(args: argparse.Namespace) -> str:
    """The command line that reproduces this run, as written into the report."""
    parts = ["exoconsole", "reproduce", "--out", shlex.quote(args.out)]
    if args.quick:
        parts.append("--quick")
    return " ".join(parts)


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Run every experiment into ``args.out``; 0 on success (bad --out raises ConfigError)."""
    check_output_dir(args.out, "--out")
    options = ReproduceOptions(quick=args.quick, command=_command(args))
    result = reproduce(args.out, options)
    if args.json:
        json.dump(result.document, sys.stdout, indent=2, allow_nan=False)
        sys.stdout.write("\n")
    else:
        sys.stdout.write("exoconsole reproduce: " + ("quick run, " if args.quick else "")
                         + f"{len(result.document['experiments'])} experiments\n")
        for line in result.summary_lines():
            sys.stdout.write(line + "\n")
    return 0


def add_parser(subparsers: Any) -> None:
    """Add the ``reproduce`` subcommand to ``subparsers`` (from ``add_subparsers()``)."""
    rep = subparsers.add_parser(
        "reproduce", help="re-run the papers' numerical experiments (report.md, results.json, "
                          "PNG figures)")
    rep.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                     help=f"output directory (default: {DEFAULT_OUT}; created if missing)")
    rep.add_argument("--quick", action="store_true",
                     help="one routine cycle per run (tests); not comparable with the papers")
    rep.add_argument("--json", action="store_true", help="print results.json to stdout")
    rep.set_defaults(func=cmd_reproduce)


__all__ = ["DEFAULT_OUT", "add_parser", "cmd_reproduce"]
