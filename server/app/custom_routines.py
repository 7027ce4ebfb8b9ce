"""A custom routine from an uploaded CSV or OpenSim ``.mot``: parsed here, judged by the core.

The upload is text (the request body). What is read:

* **CSV** — a header line, then one row per sample, comma-separated. A time column named
  ``t``, ``time`` (``[s]`` or ``_s`` optional: seconds), and one column per joint of the
  device, named by the joint with its unit: ``knee [deg]``, ``knee_deg``, ``knee [rad]`` or
  ``knee_rad`` (clinical angles, as the console shows them; ``hip``/``knee`` on the
  hip–knee device, ``knee``/``ankle`` on the knee–ankle one). Other columns are ignored.
  Blank lines and lines starting with ``#`` are skipped.
* **OpenSim .mot** (gait2392 names and signs, as :mod:`server.app.exports` writes them) —
  the header up to ``endheader`` (it must say ``inDegrees=yes`` or ``no``), the column
  labels, then tab- or space-separated rows: ``time`` and ``hip_flexion_<s>``,
  ``knee_angle_<s>`` (minus our knee flexion), ``ankle_angle_<s>`` (our ankle angle − 90°),
  ``<s>`` the side asked for (``r`` or ``l``).

The rows become the core's ``SessionConfig.routine_table`` (t [s], clinical angles [rad]),
checked by :func:`exocore.routines.table.check_table` (sample rate, uniform steps,
smoothness) and, with the patient's profile, by the core's own session planning (the table
must fit the patient's effective ROM, unscaled). A refusal names the file's line and column
(``loc = ["body", "line", 12, "knee [deg]"]``) and the allowed range; a refused upload
stores nothing.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Literal

from exocore.session import ROUTINE_DEVICES
from exocore.validation import ConfigError
from server.app.exports import OPENSIM_COORDINATES

#: Device name (as ``GET /devices`` lists them) → the core routine whose device it is.
DEVICE_ROUTINES = {device.name: routine for routine, device in ROUTINE_DEVICES.items()}
#: [bytes] the largest upload read (20 000 rows of three numbers fit in well under this).
MAX_UPLOAD_BYTES = 2_000_000
_TIME_NAMES = ("t", "time", "t_s", "time_s", "t [s]", "time [s]")
_CSV_UNIT = re.compile(r"^(?P<name>[a-z_]+?)(?:\s*\[(?P<b>deg|rad)\]|_(?P<u>deg|rad))$")


class UploadError(ValueError):
    """A refused upload: where (``line`` 1-based, ``column`` or None) and why."""

    def __init__(self, message: str, line: int | None = None, column: str | None = None):
        super().__init__(message)
        self.line = line
        self.column = column

    def loc(self) -> list[str | int]:
        out: list[str | int] = ["body"]
        if self.line is not None:
            out += ["line", self.line]
        if self.column is not None:
            out.append(self.column)
        return out


@dataclass(frozen=True, slots=True)
class ParsedRoutine:
    """The upload as the core's table, and where each row came from."""

    rows: list[list[float]]  # (t [s], q1 [rad], q2 [rad]) clinical
    lines: list[int]  # the file line (1-based) of each row
    columns: list[str]  # the file's names of the (time, q1, q2) columns

    def locate(self, err: ConfigError) -> UploadError:
        """The core's refusal of ``routine_table[i][j]`` at the file's line and column."""
        m = re.match(r"routine_table(?:\[(\d+)\])?(?:\[(\d+)\])?", err.field)
        if not m:
            return UploadError(str(err))
        row = int(m.group(1)) if m.group(1) else None
        col = int(m.group(2)) if m.group(2) else None
        line = self.lines[row] if row is not None and row < len(self.lines) else None
        column = self.columns[col] if col is not None and col < len(self.columns) else None
        where = f"line {line}" + (f", column {column!r}" if column else "") if line else ""
        message = str(err)
        # The core counts rows from 0; the file's reader counts lines.
        message = re.sub(r"^routine_table\[\d+\](\[\d+\])?", where, message) if where \
            else message
        return UploadError(message, line, column)


def _number(text: str, line: int, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise UploadError(f"line {line}, column {column!r}: {text.strip()!r} is not a number",
                          line, column) from None
    if not math.isfinite(value):
        raise UploadError(f"line {line}, column {column!r}: {value} is not a finite number",
                          line, column)
    return value


def _text(body: bytes) -> list[str]:
    if len(body) > MAX_UPLOAD_BYTES:
        raise UploadError(f"the upload is {len(body)} bytes; at most {MAX_UPLOAD_BYTES}")
    try:
        text = body.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise UploadError(f"the upload is not UTF-8 text (byte {exc.start})") from None
    if "\x00" in text:
        raise UploadError("the upload is not text (it holds NUL bytes)")
    return text.splitlines()


def parse_csv(body: bytes, joints: tuple[str, str]) -> ParsedRoutine:
    lines = _text(body)
    data = [(i + 1, ln) for i, ln in enumerate(lines)
            if ln.strip() and not ln.lstrip().startswith("#")]
    if not data:
        raise UploadError("the CSV is empty: it needs a header line and rows")
    head_line, head = data[0]
    names = [c.strip() for c in head.split(",")]
    lowered = [n.lower() for n in names]
    time_col = next((i for i, n in enumerate(lowered) if n in _TIME_NAMES), None)
    if time_col is None:
        raise UploadError(f"line {head_line}: no time column (one of "
                          f"{', '.join(repr(n) for n in _TIME_NAMES)}); found "
                          f"{', '.join(repr(n) for n in names)}", head_line)
    picks: list[tuple[int, float]] = []
    for joint in joints:
        found = []
        for i, n in enumerate(lowered):
            m = _CSV_UNIT.match(n)
            if m and m.group("name") == joint:
                found.append((i, 1.0 if (m.group("b") or m.group("u")) == "rad"
                              else math.pi / 180.0))
        if len(found) != 1:
            raise UploadError(f"line {head_line}: {'no' if not found else 'more than one'} "
                              f"column for the {joint} (name it '{joint} [deg]', "
                              f"'{joint}_deg', '{joint} [rad]' or '{joint}_rad'); found "
                              f"{', '.join(repr(n) for n in names)}", head_line)
        picks.append(found[0])
    cols = [time_col, picks[0][0], picks[1][0]]
    scale = [1.0, picks[0][1], picks[1][1]]
    rows, where = [], []
    for line, text in data[1:]:
        cells = text.split(",")
        if len(cells) != len(names):
            raise UploadError(f"line {line}: {len(cells)} values, the header has "
                              f"{len(names)}", line)
        rows.append([_number(cells[c], line, names[c]) * k
                     for c, k in zip(cols, scale, strict=True)])
        where.append(line)
    return ParsedRoutine(rows, where, [names[c] for c in cols])


def parse_mot(body: bytes, joints: tuple[str, str], side: Literal["r", "l"]) -> ParsedRoutine:
    lines = _text(body)
    end = next((i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader"), None)
    if end is None:
        raise UploadError("not an OpenSim .mot: no 'endheader' line")
    degrees: bool | None = None
    for number, ln in enumerate(lines[:end], start=1):
        key, _, setting = ln.partition("=")
        if key.strip().lower() == "indegrees":
            if setting.strip().lower() not in ("yes", "no"):
                raise UploadError(f"line {number}: inDegrees must be yes or no, got "
                                  f"{setting.strip()!r}", number)
            degrees = setting.strip().lower() == "yes"
    if degrees is None:
        raise UploadError(f"line {end + 1}: the header must say inDegrees=yes or "
                          "inDegrees=no before endheader", end + 1)
    data = [(i + 1, ln) for i, ln in enumerate(lines) if i > end and ln.strip()]
    if not data:
        raise UploadError(f"line {end + 2}: no column labels after endheader", end + 2)
    head_line, head = data[0]
    names = head.split()
    wanted = ["time"] + [f"{OPENSIM_COORDINATES[j][0]}_{side}" for j in joints]
    cols = []
    for name in wanted:
        if name not in names:
            raise UploadError(f"line {head_line}: no column {name!r} (gait2392 names; side "
                              f"{side!r}); found {', '.join(repr(n) for n in names)}",
                              head_line)
        cols.append(names.index(name))
    unit = math.pi / 180.0 if degrees else 1.0
    convert = [(1.0, 0.0)] + [(OPENSIM_COORDINATES[j][1], math.radians(
        OPENSIM_COORDINATES[j][2])) for j in joints]
    rows, where = [], []
    for line, text in data[1:]:
        cells = text.split()
        if len(cells) != len(names):
            raise UploadError(f"line {line}: {len(cells)} values, the labels have "
                              f"{len(names)}", line)
        row: list[float] = []
        for k, c in enumerate(cols):
            value = _number(cells[c], line, names[c])
            if k == 0:
                row.append(value)
            else:  # gait2392 → our clinical angle: (value − offset) / sign
                sign, offset = convert[k]
                row.append((value * unit - offset) / sign)
        rows.append(row)
        where.append(line)
    return ParsedRoutine(rows, where, [names[c] for c in cols])


def parse_upload(body: bytes, source_format: Literal["csv", "mot"], device: str,
                 side: Literal["r", "l"]) -> ParsedRoutine:
    joints = ROUTINE_DEVICES[DEVICE_ROUTINES[device]].joint_names
    return (parse_csv(body, joints) if source_format == "csv"
            else parse_mot(body, joints, side))


def describe(row: dict[str, Any], with_table: bool = False) -> dict[str, Any]:
    """A stored custom routine for the API (angles in clinical degrees)."""
    joints = list(ROUTINE_DEVICES[row["routine"]].joint_names)
    out = {k: row[k] for k in ("id", "patient_id", "name", "device", "source_format",
                               "source_columns", "rate_hz", "n_samples", "duration_s",
                               "created_at")}
    out["joints"] = joints
    if with_table:
        table = row["angle_table"]
        out["t"] = [r[0] for r in table]
        out["angles_deg"] = {j: [math.degrees(r[k + 1]) for r in table]
                             for k, j in enumerate(joints)}
    return out
