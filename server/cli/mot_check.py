"""``exoconsole mot-check``: each coordinate of OpenSim ``.mot`` files against gait2392's range.

Reads a ``.mot`` (OpenSim's storage format: a header ending in ``endheader``, then a
whitespace-separated table whose first column is time) as the console exports it or as any
OpenSim tool writes it, and prints, for every column named after a gait2392 coordinate
(``hip_flexion_r``, ``knee_angle_l``, ``ankle_angle_r``…), its minimum and maximum and
gait2392's range (:data:`exocore.models.opensim_coordinates.GAIT2392_RANGES_DEG`), and where
gait2392 sets no anatomical limit (its ankle's ±90°) the full-body model's (Rajagopal 2016:
the ankle's −40°…+30°, ``ANATOMICAL_RANGES_DEG``). Degrees, as the file says
(``inDegrees=yes``; radians are converted). Exit 1 when a coordinate leaves gait2392's range
(OpenSim's model then refuses or clamps it), so a script can check an export before giving
it to OpenSim; a coordinate inside it but past the anatomical range is said, and exits 0.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from exocore.models.opensim_coordinates import ANATOMICAL_RANGES_DEG, GAIT2392_RANGES_DEG


class MotError(ValueError):
    """The file is not a readable ``.mot``."""


def read_mot(text: str) -> tuple[list[str], np.ndarray, bool]:
    """(column names, the table as rows × columns, in degrees) of a ``.mot`` file's text."""
    lines = text.splitlines()
    try:
        end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    except StopIteration:
        raise MotError("no 'endheader' line: not an OpenSim .mot") from None
    degrees = any(line.strip().lower().replace(" ", "") == "indegrees=yes"
                  for line in lines[:end])
    body = [line for line in lines[end + 1:] if line.strip()]
    if not body:
        raise MotError("no column names after 'endheader'")
    names = body[0].split()
    try:
        rows = np.array([[float(v) for v in line.split()] for line in body[1:]], dtype=float)
    except ValueError as exc:
        raise MotError(f"a row is not numbers: {exc}") from None
    if rows.size == 0 or rows.ndim != 2 or rows.shape[1] != len(names):
        raise MotError(f"the table has no rows of {len(names)} numbers")
    return names, rows, degrees


def _within(vmin: float, vmax: float, bounds: tuple[float, float]) -> bool:
    return math.isfinite(vmin) and math.isfinite(vmax) and bounds[0] <= vmin \
        and vmax <= bounds[1]


def coordinate_ranges(names: list[str], rows: np.ndarray, degrees: bool
                      ) -> list[dict[str, Any]]:
    """Per gait2392 coordinate column: its min and max [deg] against gait2392's range and
    the anatomical one, where there is one."""
    out = []
    for j, name in enumerate(names):
        base = name.rsplit("_", 1)[0] if name.endswith(("_l", "_r")) else name
        if base not in GAIT2392_RANGES_DEG:
            continue
        values = rows[:, j] if degrees else np.degrees(rows[:, j])
        vmin, vmax = float(np.min(values)), float(np.max(values))
        model, body = GAIT2392_RANGES_DEG[base], ANATOMICAL_RANGES_DEG.get(base)
        out.append({"coordinate": name, "min_deg": vmin, "max_deg": vmax,
                    "range_deg": list(model), "inside": _within(vmin, vmax, model),
                    "anatomical_range_deg": None if body is None else list(body),
                    "inside_anatomical": None if body is None else _within(vmin, vmax, body)})
    return out


def cmd_mot_check(args: argparse.Namespace) -> int:
    report: dict[str, Any] = {}
    for path in args.files:
        try:
            names, rows, degrees = read_mot(Path(path).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, MotError) as exc:
            sys.stderr.write(f"exoconsole: {path}: {exc}\n")
            return 2
        report[str(path)] = coordinate_ranges(names, rows, degrees)
    inside = all(c["inside"] for cs in report.values() for c in cs)
    if args.json:
        json.dump({"files": report, "inside": inside}, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        for path, coords in report.items():
            sys.stdout.write(f"{path}\n")
            if not coords:
                sys.stdout.write("  no gait2392 coordinate columns\n")
            for c in coords:
                lo, hi = c["range_deg"]
                body = c["anatomical_range_deg"]
                verdict = "inside" if c["inside"] else "OUTSIDE"
                if body and c["inside"] and not c["inside_anatomical"]:
                    verdict = f"inside, past the anatomical {body[0]:g}° … {body[1]:g}°"
                sys.stdout.write(f"  {c['coordinate']:<16}{c['min_deg']:>8.1f}° … "
                                 f"{c['max_deg']:>6.1f}°   gait2392 {lo:g}° … {hi:g}°   "
                                 f"{verdict}\n")
    return 0 if inside else 1


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "mot-check", help="each coordinate of OpenSim .mot files against gait2392's range",
        description=(__doc__ or "").split("\n")[0])
    p.add_argument("files", nargs="+", metavar="FILE.mot", help="the .mot files to check")
    p.add_argument("--json", action="store_true", help="print the ranges as JSON")
    p.set_defaults(func=cmd_mot_check)
