"""Reading a user's torque tables from CSV files: the interaction-torque reference (force
table) and the external disturbance d(t) (disturbance table) — one reader for both.

Format (UTF-8, a byte-order mark is tolerated), one sample a row, comma-separated:

    # optional comment lines start with '#'; blank lines are skipped
    t_s,F1_Nm,F2_Nm          <- optional header, exactly these names (any case);
    0.000,0.0,0.0               t_s,d1_Nm,d2_Nm for a disturbance table
    0.010,0.12,-0.05
    ...

``t_s`` is the time [s] (finite, ≥ 0, strictly increasing), ``F1_Nm`` and ``F2_Nm`` the
interaction torque per joint, human on exoskeleton, in model coordinates [N·m] (finite,
|F| ≤ :data:`MAX_TORQUE`); ``d1_Nm``, ``d2_Nm`` the disturbance torque per joint. At least two
data rows. A malformed row is refused with a :class:`TableError` naming the file, the line
(1-based, as an editor shows it) and the column; so is a file that is not UTF-8 text, is
empty, is a directory or cannot be read.

The interpolation and the rate are :class:`exocore.routines.force_reference.TabulatedProfile`'s
(linear or PCHIP; rate by central finite differences).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Literal

import numpy as np

from exocore.routines.force_reference import TabulatedProfile
from exocore.validation import ConfigError

COLUMNS = ("t_s", "F1_Nm", "F2_Nm")
DISTURBANCE_COLUMNS = ("t_s", "d1_Nm", "d2_Nm")
MAX_TORQUE = 500.0  # [N·m] a sanity bound: anything larger is a unit or column mistake
MAX_BYTES = 50_000_000  # a force table is small; refuse to read anything huge


class TableError(ConfigError):
    """A malformed force table; ``path``, ``line`` and ``column`` say where."""

    def __init__(self, path: str, line: int | None, column: str | None, message: str,
                 field: str = "force_table") -> None:
        where = path if line is None else f"{path}, line {line}"
        if column is not None:
            where += f", column {column}"
        super().__init__(field, f"{field}: {where}: {message}")
        self.path = path
        self.line = line
        self.column = column


def parse_force_table(text: str, source: str = "<text>") -> tuple[np.ndarray, np.ndarray]:
    """(times (M,) [s], torques (M, 2) [N·m]) from CSV text; ``source`` names it in errors."""
    times, torques, _ = _parse(text, source)
    return times, torques


def _parse(text: str, source: str, columns: tuple[str, str, str] = COLUMNS,
           field: str = "force_table") -> tuple[np.ndarray, np.ndarray, list[int]]:
    """The table and the line number of each data row."""

    def refuse(line: int | None, column: str | None, message: str) -> TableError:
        return TableError(source, line, column, message, field)

    lines: list[int] = []
    times: list[float] = []
    torques: list[tuple[float, float]] = []
    header_allowed = True
    reader = csv.reader(io.StringIO(text.lstrip("\ufeff")))
    for row in reader:
        line = reader.line_num
        cells = [c.strip() for c in row]
        if not cells or all(c == "" for c in cells) or cells[0].startswith("#"):
            continue
        if header_allowed and not _is_number(cells[0]):
            header_allowed = False
            if [c.lower() for c in cells] != [c.lower() for c in columns]:
                raise refuse(line, None,
                                 f"the header must be {','.join(columns)}; got "
                                 f"{','.join(cells)!r}")
            continue
        header_allowed = False
        if len(cells) != len(columns):
            raise refuse(line, None,
                             f"expected {len(columns)} comma-separated values "
                             f"({','.join(columns)}), got {len(cells)}")
        values: list[float] = []
        for name, cell in zip(columns, cells, strict=True):
            try:
                v = float(cell)
            except ValueError:
                raise refuse(line, name, f"{cell!r} is not a number") from None
            if not math.isfinite(v):
                raise refuse(line, name, f"{cell!r} is not a finite number")
            values.append(v)
        t, f1, f2 = values
        if t < 0.0:
            raise refuse(line, columns[0], f"time {t:g} s is negative")
        if times and t <= times[-1]:
            raise refuse(line, columns[0],
                             f"time {t:g} s does not increase (previous row: {times[-1]:g} s)")
        for name, v in ((columns[1], f1), (columns[2], f2)):
            if abs(v) > MAX_TORQUE:
                raise refuse(line, name,
                                 f"{v:g} N·m is beyond ±{MAX_TORQUE:g} N·m (a unit or "
                                 "column mistake?)")
        times.append(t)
        torques.append((f1, f2))
        lines.append(line)
    if len(times) < 2:
        raise refuse(None, None,
                         f"a table needs at least two data rows, found {len(times)}")
    return np.array(times), np.array(torques), lines


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _read_text(path: str | Path, field: str) -> str:
    """The UTF-8 text of a table file, refused naming the file (and the line of a bad byte)."""
    p = Path(path)
    name = str(p)
    if p.is_dir():
        raise TableError(name, None, None, "is a directory, not a CSV file", field)
    try:
        size = p.stat().st_size
        if size > MAX_BYTES:
            raise TableError(name, None, None, f"the file has {size} bytes; a table is "
                                               f"expected below {MAX_BYTES}", field)
        raw = p.read_bytes()
    except OSError as exc:
        raise TableError(name, None, None, f"cannot read the file ({exc.strerror})",
                         field) from exc
    if b"\x00" in raw:
        line = raw[:raw.index(b"\x00")].count(b"\n") + 1
        raise TableError(name, line, None, "the file is binary, not CSV text", field)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise TableError(name, line, None, "the file is not UTF-8 text", field) from exc


def load_disturbance_table(path: str | Path) -> tuple[tuple[float, float, float], ...]:
    """Rows (t [s], d1 [N·m], d2 [N·m]) of a disturbance CSV (format: module docstring)."""
    field = "disturbance_table"
    times, torques, _ = _parse(_read_text(path, field), str(path), DISTURBANCE_COLUMNS, field)
    return tuple((float(t), float(d[0]), float(d[1]))
                 for t, d in zip(times, torques, strict=True))


def load_force_table(path: str | Path, interpolation: Literal["linear", "pchip"] = "pchip",
                     periodic: bool = False) -> TabulatedProfile:
    """The :class:`TabulatedProfile` of the CSV file at ``path`` (format: module docstring)."""
    name = str(path)
    times, torques, lines = _parse(_read_text(path, "force_table"), name)
    if periodic:
        for j, column in enumerate(COLUMNS[1:]):
            if abs(torques[-1, j] - torques[0, j]) > 1e-9:
                raise TableError(name, lines[-1], column,
                                 f"a periodic table must end with the value it starts with "
                                 f"({torques[0, j]:g} N·m on line {lines[0]}), got "
                                 f"{torques[-1, j]:g} N·m")
    try:
        return TabulatedProfile(times, torques, interpolation=interpolation, periodic=periodic)
    except TableError:
        raise
    except ConfigError as exc:
        raise TableError(name, None, None, str(exc)) from exc
