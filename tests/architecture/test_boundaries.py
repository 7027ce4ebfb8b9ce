"""Layering: exocore imports no web/database/viewer code, and its maths reads no clock,
environment or files."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.support.paths import REPO

EXOCORE = REPO / "exocore"

FORBIDDEN_IN_EXOCORE = {"fastapi", "uvicorn", "starlette", "viser", "sqlite3", "pydantic",
                        "pydantic_core", "server", "sqlalchemy", "httpx", "requests",
                        "websockets"}
# The one exception: exocore/config.py's pydantic hook imports pydantic-core lazily, inside
# the function pydantic itself calls (a class's __get_pydantic_core_schema__), so exocore
# runs without pydantic installed and only an API that uses pydantic touches it.
ALLOWED_LAZY = {("config.py", "pydantic_core"), ("config.py", "pydantic_core.core_schema")}
# The maths: no clock, environment or file access (time and configuration are passed in).
MATHS = ["models", "routines", "controllers", "simulator.py", "metrics.py", "disturbances.py",
         "anthropometry.py", "session", "validation.py", "kernel_options.py", "supervisor.py",
         "supervisor_kernel.py", "lifecycle.py", "runtime/states.py", "runtime/samples.py",
         "runtime/stop_sequence.py", "runtime/reference_timing.py", "runtime/flight_history.py",
         "runtime/period_kernel.py"]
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
    assert not bad, f"{path.relative_to(REPO)} imports {bad}"


@pytest.mark.parametrize("path", _py_files(MATHS), ids=lambda p: str(p.relative_to(EXOCORE)))
def test_maths_reads_no_clock_environment_or_files(path: Path) -> None:
    names = _imports(path)
    bad = {n for n in names if n in FORBIDDEN_IN_MATHS or n.split(".")[0] in FORBIDDEN_IN_MATHS}
    assert not bad, f"{path.relative_to(REPO)} imports {bad}"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    calls = {n.func.id for n in ast.walk(tree)
             if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert not calls & FORBIDDEN_CALLS, f"{path.relative_to(REPO)} calls {calls & FORBIDDEN_CALLS}"


def test_the_check_itself_catches_a_violation(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text("import time\nfrom fastapi import FastAPI\nprint(time.time())\n")
    assert {"time", "fastapi"} <= _imports(bad)


# --- layers: no module imports from a layer above its own, and there is no import cycle -------

#: exocore's layers, lowest first; a module belongs to the first entry whose prefix names it
#: (``pkg`` = the package and everything in it). A module may import its own layer and those
#: below, never one above. The fault, state and command names are exocore/lifecycle.py, in the
#: foundation, so the supervisor names its faults without reaching into runtime/ (the state
#: machine, runtime/states.py, is the runtime's). The sample record (runtime/samples.py)
#: imports nothing, so it is a base-layer name, although it still sits in runtime/.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("foundation", ("validation", "config", "kernel_options", "clock", "spawn", "lifecycle",
                    "runtime.samples")),
    ("body and signals", ("anthropometry", "models", "disturbances", "metrics")),
    ("controller interface", ("controllers.base", "controllers.spec")),
    ("control laws and routines", ("controllers", "routines", "tables")),
    ("catalogue", ("catalogue",)),
    ("simulator", ("simulator", "stage_replays")),
    ("session", ("session", "limits_preview")),
    ("lab", ("lab",)),
    ("devices (bridges)", ("bridges",)),
    ("emulators", ("emulators",)),
    ("supervisor", ("supervisor", "supervisor_kernel")),
    ("runtime", ("runtime",)),
    ("service", ("service",)),
)


def _module_name(path: Path) -> str:
    rel = path.relative_to(EXOCORE).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _layer(module: str) -> int:
    for rank, (_, prefixes) in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return rank
    raise AssertionError(f"exocore.{module} is in no layer: add it to LAYERS")


def _internal_imports(path: Path) -> set[str]:
    """The exocore modules ``path`` imports (``from exocore.x import y`` counts ``x``, and
    ``x.y`` when that is a module), lazy imports included."""
    out = set()
    for name in _imports(path):
        if name == "exocore" or not name.startswith("exocore."):
            continue
        out.add(name.removeprefix("exocore."))
    return {m for m in out if m}


def _graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in EXOCORE.rglob("*.py")}
    modules.pop("", None)
    return {m: {d for d in _internal_imports(p) if d in modules} for m, p in modules.items()}


def _violations(graph: dict[str, set[str]]) -> list[str]:
    return [f"exocore.{m} ({LAYERS[_layer(m)][0]}) imports exocore.{d} "
            f"({LAYERS[_layer(d)][0]})"
            for m, deps in sorted(graph.items()) for d in sorted(deps) if _layer(d) > _layer(m)]


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (module names, first repeated last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                return [*stack[stack.index(d):], d]
            if d not in state and (found := visit(d)) is not None:
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)) is not None:
            return found
    return None


def test_no_module_imports_from_a_layer_above_its_own() -> None:
    graph = _graph()
    assert graph, "no modules found"
    assert not _violations(graph), "\n".join(_violations(graph))


def test_there_is_no_import_cycle() -> None:
    cycle = _cycle(_graph())
    assert cycle is None, " → ".join(cycle or [])


def test_the_layer_checks_catch_an_upward_import_and_a_cycle() -> None:
    graph = {"validation": {"session"}, "session": {"validation"}, "models.sea": set()}
    assert _violations(graph) == ["exocore.validation (foundation) imports exocore.session "
                                  "(session)"]
    assert _cycle(graph) == ["session", "validation", "session"]


def test_the_supervisor_reaches_into_no_runtime_module() -> None:
    """Its fault names come from the foundation (exocore/lifecycle.py), not runtime/states.py."""
    deps = _graph()["supervisor"]
    assert "lifecycle" in deps
    assert not [d for d in deps if d == "runtime" or d.startswith("runtime.")], deps


def test_the_layers_are_listed_lowest_first() -> None:
    """The layer list the other checks apply (printed with ``pytest -s``), and each module
    of exocore in exactly the first layer that names it."""
    names = [name for name, _ in LAYERS]
    assert names[0] == "foundation" and names[-1] == "service"
    print("\nexocore's layers, lowest first:\n" + "\n".join(
        f"  {i}. {name}: {', '.join(prefixes)}" for i, (name, prefixes) in enumerate(LAYERS)))
    assert _layer("lifecycle") == 0 and _layer("runtime.states") == names.index("runtime")
    assert _layer("supervisor") < _layer("runtime.loop")


def test_a_hardware_bridge_imports_no_emulator() -> None:
    for path in sorted((EXOCORE / "bridges").rglob("*.py")):
        assert not any(m.startswith("emulators") for m in _internal_imports(path)), path.name


def test_the_hardware_bridge_kind_loads_no_emulator_and_the_rig_is_its_own_kind() -> None:
    """Building the knee–ankle hardware bridge (which fails here at its first device: no
    spidev link for the knee's AMT203) loads no emulator module, lazily or not; the
    emulated rig is chosen only by its own kind."""
    import subprocess
    import sys

    code = ("import sys\n"
            "from exocore.clock import ManualClock\n"
            "from exocore.runtime.session_runtime import RuntimeConfig, build_parts, make_bridge\n"
            "from exocore.bridges.base import BridgeError\n"
            "cfg = RuntimeConfig(bridge='knee_ankle')\n"
            "_, plan = build_parts(cfg)\n"
            "try:\n"
            "    make_bridge(cfg, plan, ManualClock())\n"
            "except BridgeError as err:\n"
            "    print(err.code, 'spidev' in str(err))\n"
            "print(sorted(m for m in sys.modules if m.startswith('exocore.emulators')))\n"
            "from exocore.bridges.knee_ankle import KneeAnkleHardwareConfig\n"
            "from exocore.bridges.dynamixel import Mx106Config\n"
            "from exocore.clock import MonotonicClock\n"
            "from exocore.emulators.mx106 import Mx106Emulator\n"
            "with Mx106Emulator(2, MonotonicClock()) as emu:\n"
            "    hw = KneeAnkleHardwareConfig(ankle=Mx106Config(port=emu.port, protocol=2))\n"
            "    rig = RuntimeConfig(bridge='emulated_rig', hardware=hw)\n"
            "    bridge = make_bridge(rig, build_parts(rig)[1], ManualClock())\n"
            "    print(type(bridge).__name__, 'exocore.emulators.rig' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120, cwd=REPO)
    assert out.stdout.split("\n")[:3] == ["not_open True", "[]", "ActuatorBridge True"], out


def test_pydantic_core_is_imported_only_inside_the_pydantic_hook() -> None:
    tree = ast.parse((EXOCORE / "config.py").read_text(encoding="utf-8"))
    top = {n.module for n in tree.body if isinstance(n, ast.ImportFrom)}
    assert not any(m and m.startswith("pydantic") for m in top)


def test_importing_the_server_changes_no_environment_variable() -> None:
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    code = ("import os; before = dict(os.environ); import server, server.cli.main, exocore.service;"
            " print(dict(os.environ) == before)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True, timeout=120)
    assert out.stdout.strip() == "True"


# --- the server's layers --------------------------------------------------------------------

SERVER = REPO / "server"
#: The server's layers, lowest first (``exoconsole`` itself, the CLI, is the top): the 3D
#: view (viser scenes, URDFs, its origin and proxy) knows no app; storage no HTTP; the app's
#: core (settings, sign-in, errors, request models) no service; the services (sessions,
#: recordings, exports, planning) no console or route; the console (the process's shared
#: state) and the per-request access checks no route; the routes (the 3D views' among them)
#: no app assembly.
SERVER_LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("assets", ("assets",)),
    ("3D view", ("viewer",)),
    ("storage", ("storage",)),
    ("app core", ("app.core",)),
    ("app services", ("app.services",)),
    ("app state", ("app.console", "app.access")),
    ("routes", ("app.routers",)),
    ("app", ("app",)),
    ("benchmarks", ("bench",)),
    ("command line", ("cli", "cli_reference")),
)


def _server_module(path: Path) -> str:
    rel = path.relative_to(SERVER).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _server_layer(module: str) -> int:
    for rank, (_, prefixes) in enumerate(SERVER_LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return rank
    raise AssertionError(f"server.{module} is in no layer: add it to SERVER_LAYERS")


def _server_graph() -> dict[str, set[str]]:
    """server module → the server modules it imports (``from server.x import y`` counts ``x``
    and ``x.y`` when that is a module, lazy imports included); the package itself left out."""
    modules = {_server_module(p): p for p in SERVER.rglob("*.py")}
    modules.pop("", None)
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
            elif isinstance(node, ast.Import):
                found = [a.name for a in node.names]
            else:
                continue
            deps.update(f.removeprefix("server.") for f in found
                        if f.startswith("server.") and f.removeprefix("server.") in modules)
        graph[name] = deps - {name}
    return graph


def _server_violations(graph: dict[str, set[str]]) -> list[str]:
    return [f"server.{m} ({SERVER_LAYERS[_server_layer(m)][0]}) imports server.{d} "
            f"({SERVER_LAYERS[_server_layer(d)][0]})"
            for m, deps in sorted(graph.items()) for d in sorted(deps)
            if _server_layer(d) > _server_layer(m)]


def test_no_server_module_imports_from_a_layer_above_its_own() -> None:
    graph = _server_graph()
    assert graph, "no modules found"
    bad = _server_violations(graph)
    print("\nthe server's layers, lowest first:\n" + "\n".join(
        f"  {i}. {name}: {', '.join(prefixes)}"
        for i, (name, prefixes) in enumerate(SERVER_LAYERS)))
    assert not bad, "\n".join(bad)


def test_the_server_has_no_import_cycle_between_its_packages() -> None:
    """Between packages (a package's own modules may import each other either way)."""
    graph = _server_graph()
    packages: dict[str, set[str]] = {}
    for m, deps in graph.items():
        own = ".".join(m.split(".")[:2]) if m.startswith("app.") else m.split(".")[0]
        for d in deps:
            other = ".".join(d.split(".")[:2]) if d.startswith("app.") else d.split(".")[0]
            if other != own:
                packages.setdefault(own, set()).add(other)
    cycle = _cycle(packages)
    assert cycle is None, " → ".join(cycle or [])


def test_the_server_layer_check_catches_an_upward_import() -> None:
    graph = {"app.core.console": {"app.services.live_sessions"},
             "app.services.live_sessions": {"storage.sessions"}, "storage.sessions": set()}
    assert _server_violations(graph) == [
        "server.app.core.console (app core) imports server.app.services.live_sessions "
        "(app services)"]


def test_the_gait_hardware_bridge_loads_no_emulator_and_its_rig_is_its_own_kind() -> None:
    """Building the gait exoskeleton's hardware bridges on this machine stops at the first
    spidev link (there is none here), having loaded no emulator module; the emulated gait
    rig is chosen only by its own kind."""
    import subprocess
    import sys

    code = ("import sys\n"
            "from exocore.clock import ManualClock\n"
            "from exocore.runtime.session_runtime import RuntimeConfig, build_leg_parts, "
            "make_bridges\n"
            "from exocore.bridges.base import BridgeError\n"
            "from exocore.session import SessionConfig\n"
            "s = SessionConfig(routine='gait', plant='sea', controller='antsmc', legs='both')\n"
            "cfg = RuntimeConfig(session=s, bridge='gait_hip_knee')\n"
            "_, plan = build_leg_parts(cfg)\n"
            "try:\n"
            "    make_bridges(cfg, plan, ManualClock())\n"
            "except BridgeError as err:\n"
            "    print(err.code, 'spidev' in str(err))\n"
            "print(sorted(m for m in sys.modules if m.startswith('exocore.emulators')))\n"
            "rig = RuntimeConfig(session=s, bridge='emulated_gait_rig')\n"
            "bridges = make_bridges(rig, build_leg_parts(rig)[1], ManualClock())\n"
            "print(len(bridges), 'exocore.emulators.gait_rig' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120, cwd=REPO)
    assert out.stdout.split("\n")[:3] == ["not_open True", "[]", "2 True"], out
