"""The ``exoconsole`` command line.

    exoconsole simulate --routine acl|gait --controller NAME [...] [--json]
    exoconsole run --routine acl [--legs left|right|both] [--pace realtime|fast]
                   [--fault KIND@T[:MAG[:JOINT[:LEG]]]] [--json]
    exoconsole faults [--signals] [--fault KIND@T[:MAG] [--legs one|both]] [--json]
    exoconsole bench [sim|loop|estop|api|live|crash] [--legs one|both] [--json]
    exoconsole controllers
    exoconsole schema [--json]
    exoconsole reproduce [--out DIR] [--quick] [--json]
    exoconsole sweep --routine gait --controller NAME --patients N [--out DIR] [--json]
    exoconsole migrate-db --from sqlite:///PATH --to postgresql://... [--json]
    exoconsole mot-check FILE.mot [...] [--json]

JSON output is SI (rad, rad/s, N·m, s) unless a field's name says otherwise (``*_deg``).
Bad input exits with status 2 and one line naming the field and its allowed range.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from exocore.validation import ConfigError
from server.cli import (
    benchmarks,
    catalogue,
    migrate_db,
    mot_check,
    reproduce,
    run,
    serve,
    simulate,
    sweep,
)
from server.cli.options import join_negative_values

log = logging.getLogger("exoconsole")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="exoconsole", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    simulate.add_parser(sub)
    benchmarks.add_parser(sub)
    catalogue.add_parser(sub)
    run.add_parser(sub)
    run.add_faults_parser(sub)
    run.add_freeze_sweep_parser(sub)
    reproduce.add_parser(sub)
    sweep.add_parser(sub)
    serve.add_parser(sub)
    migrate_db.add_parser(sub)
    mot_check.add_parser(sub)
    return parser


#: The flag that sets each configuration field (the first match of the dotted path's
#: prefixes), so a refusal read back from a document still names what the user typed.
FLAG_OF_FIELD = {
    "gains": "--gain", "cycle_duration": "--cycle-duration", "duration": "--duration",
    "repetitions": "--repetitions", "seed": "--seed", "uncertainty": "--uncertainty",
    "amplitude": "--amplitude", "window_start": "--window-start", "substeps": "--substeps",
    "disturbance_table": "--disturbance-csv", "force_table": "--force-reference",
    "delays": "--delay", "effects.friction": "--friction", "effects.backlash": "--backlash",
    "user_stiffness": "--user-stiffness", "user_damping": "--user-damping",
    "user_gravity_support": "--user-support", "intention_phase": "--intention-phase",
    "intention_amplitude": "--intention-amplitude", "sensor.measure": "--measure",
    "simulator.faults": "--fault", "limits.torque_cap": "--torque-cap",
    "session.duration": "--duration",
}


def flag_of(field: str) -> str | None:
    """The command-line flag that sets ``field`` (None when no flag does)."""
    parts = field.replace("[", ".[").split(".")
    for n in range(len(parts), 0, -1):
        flag = FLAG_OF_FIELD.get(".".join(parts[:n]).replace(".[", "["))
        if flag is not None:
            return flag
    return None


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    argv = join_negative_values(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args)
    except ConfigError as exc:
        flag = flag_of(exc.field)
        named = f" ({flag})" if flag is not None and flag not in str(exc) else ""
        field = f"{exc.field}: " if exc.field and exc.field not in str(exc) else ""
        sys.stderr.write(f"exoconsole: invalid configuration{named}: {field}{exc}\n")
        return 2
    except ValueError as exc:
        sys.stderr.write(f"exoconsole: invalid input: {exc}\n")
        return 2
    except OSError as exc:
        sys.stderr.write(f"exoconsole: {exc}\n")
        return 2
    return code


__all__ = ["build_parser", "main"]
