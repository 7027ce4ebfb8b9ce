"""Layering: exocore imports no web/database/viewer code, and its maths reads no clock,
environment or files."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXOCORE = ROOT / "exocore"

FORBIDDEN_IN_EXOCORE = {"fastapi", "uvicorn", "starlette", "viser", "sqlite3", "pydantic",
                        "pydantic_core", "server", "sqlalchemy", "httpx", "requests",
                        "websockets"}
# The one exception: exocore/config.py's pydantic hook imports pydantic-core lazily, inside
# the function pydantic itself calls (a class's __get_pydantic_core_schema__), so exocore
# runs without pydantic installed and only an API that uses pydantic touches it.
ALLOWED_LAZY = {("config.py", "pydantic_core"), ("config.py", "pydantic_core.core_schema")}
# The maths: no clock, environment or file access (time and configuration are passed in).
MATHS = ["models", "routines", "controllers", "simulator.py", "metrics.py", "disturbances.py",
         "anthropometry.py", "session.py", "validation.py", "compiled.py", "supervisor.py",
         "runtime/states.py", "runtime/samples.py"]
FORBIDDEN_IN_MATHS = {"time", "datetime", "os", "pathlib", "io", "socket", "subprocess",
                      "random", "threading", "logging.handlers"}
FORBIDDEN_CALLS = {"open", "print", "input"}


def _py_files(paths: list[str]) -> list[Path]:
    out: list[Path] = []
    for p in paths:
        path = EXOCORE / p
        out.extend(sorted(path.rglob("*.py")) if path.is_dir() else [path])
    return out


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("path", sorted(EXOCORE.rglob("*.py")), ids=lambda p: p.name)
def test_exocore_imports_no_web_database_or_viewer_code(path: Path) -> None:
    bad = {n for n in _imports(path) if n.split(".")[0] in FORBIDDEN_IN_EXOCORE
           and (path.name, n) not in ALLOWED_LAZY}
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


@pytest.mark.parametrize("path", _py_files(MATHS), ids=lambda p: str(p.relative_to(EXOCORE)))
def test_maths_reads_no_clock_environment_or_files(path: Path) -> None:
    names = _imports(path)
    bad = {n for n in names if n in FORBIDDEN_IN_MATHS or n.split(".")[0] in FORBIDDEN_IN_MATHS}
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    calls = {n.func.id for n in ast.walk(tree)
             if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert not calls & FORBIDDEN_CALLS, f"{path.relative_to(ROOT)} calls {calls & FORBIDDEN_CALLS}"


def test_the_check_itself_catches_a_violation(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text("import time\nfrom fastapi import FastAPI\nprint(time.time())\n")
    assert {"time", "fastapi"} <= _imports(bad)
