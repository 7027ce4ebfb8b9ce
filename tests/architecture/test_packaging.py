"""A non-editable install of the project works away from the checkout.

The project is copied to a temporary folder (so the build leaves nothing in the checkout),
installed with pip into a ``--target`` folder without network or build isolation, and its
``exoconsole serve --demo`` is started from yet another folder with ``PYTHONPATH`` naming only
that target and this interpreter's site-packages (for the dependencies). The server must then
find its migrations and static console inside the installed package: nothing of the
checkout is on its path, and the installed package's fallback (the folder above it) holds
no ``migrations/`` or ``web/``.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import time
from pathlib import Path

import httpx

from tests.support.paths import REPO
from tests.support.server import free_port

#: What a build of the project reads (pyproject names README.md as the readme).
SOURCES = ("exocore", "server", "migrations", "web", "pyproject.toml", "setup.py", "README.md",
           "MANIFEST.in")


def _ignore(folder: str, names: list[str]) -> set[str]:
    skipped = {n for n in names if n == "__pycache__" or n.endswith(".pyc")}
    if Path(folder) == REPO / "web" / "node_modules":
        # The console's only runtime module; the rest (axe-core) is for the tests.
        skipped |= {n for n in names if n != "uplot"}
    return skipped


def _copy_project(dest: Path) -> None:
    dest.mkdir()
    for name in SOURCES:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=_ignore)
        else:
            shutil.copy2(src, dest / name)


def _environment(target: Path) -> dict[str, str]:
    paths = dict.fromkeys([str(target), sysconfig.get_paths()["purelib"],
                           sysconfig.get_paths()["platlib"]])
    env = {k: v for k, v in os.environ.items() if not k.startswith("EXO_")}
    env["PYTHONPATH"] = os.pathsep.join(paths)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def test_an_installed_wheel_serves_the_demo_console_from_any_folder(tmp_path: Path) -> None:
    source, target, elsewhere = tmp_path / "source", tmp_path / "target", tmp_path / "elsewhere"
    _copy_project(source)
    elsewhere.mkdir()
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--no-build-isolation", "--no-index", "--target", str(target), str(source)],
                   check=True, timeout=600, cwd=elsewhere)
    env = _environment(target)

    # The installed package is the one imported, and it carries its own assets.
    probe = ("import server, server.assets as a; print(server.__file__); "
             "print(a.migrations_dir()); print(a.web_dir())")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         env=env, cwd=elsewhere, check=True, timeout=120).stdout.split("\n")
    server_file, migrations, web = (Path(line).resolve() for line in out[:3])
    assert server_file.is_relative_to(target.resolve()), server_file
    assert migrations.is_relative_to(target.resolve()), migrations
    assert web.is_relative_to(target.resolve()), web
    # Both dialects' migrations (PostgreSQL's in postgresql/).
    assert sorted(p.relative_to(migrations) for p in migrations.rglob("*.sql")) == sorted(
        p.relative_to(REPO / "migrations") for p in (REPO / "migrations").rglob("*.sql"))
    assert any((migrations / "postgresql").glob("0001_*.sql"))
    assert (web / "index.html").is_file()
    assert not (web / "tests").exists()
    assert not (web / "node_modules" / "axe-core").exists()

    script = target / "bin" / "exoconsole"
    assert script.is_file()
    port = free_port()
    log_path = tmp_path / "serve.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen([str(script), "serve", "--demo", "--port", str(port)],
                                stdout=log, stderr=subprocess.STDOUT, env=env, cwd=elsewhere)
        try:
            url = f"http://127.0.0.1:{port}"
            deadline = time.monotonic() + 120.0
            while True:
                try:
                    health = httpx.get(f"{url}/api/v1/health", timeout=1.0)
                    if health.status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                assert proc.poll() is None, log_path.read_text()
                assert time.monotonic() < deadline, log_path.read_text()
                time.sleep(0.2)
            page = httpx.get(f"{url}/", timeout=10.0)
            assert page.status_code == 200
            assert page.content == (REPO / "web" / "index.html").read_bytes()
            # Every node module the page names is served (uPlot's style sheet here; its
            # module is named by charts.js, checked the same way).
            charts = (REPO / "web" / "charts.js").read_text(encoding="utf-8")
            refs = set(re.findall(r"node_modules/[A-Za-z0-9@._/-]+",
                                  page.text + charts))
            assert refs
            for ref in sorted(refs):
                r = httpx.get(f"{url}/{ref}", timeout=10.0)
                assert r.status_code == 200, ref
                assert r.content == (REPO / "web" / ref).read_bytes(), ref
        finally:
            proc.terminate()
            proc.wait(60)
    # The demo's database was created in the folder the server was started from.
    assert (elsewhere / "exoconsole-data").is_dir()


def test_a_wheel_built_from_the_source_distribution_carries_the_same_assets(
        tmp_path: Path) -> None:
    """MANIFEST.in: the sdist holds the migrations and the console (not its tests or the npm
    packages it does not serve), and a wheel built from it ships what the checkout's does."""
    source, dist, target = tmp_path / "source", tmp_path / "dist", tmp_path / "target"
    _copy_project(source)
    subprocess.run([sys.executable, "setup.py", "-q", "sdist", "--dist-dir", str(dist)],
                   check=True, timeout=600, cwd=source, capture_output=True)
    (archive,) = dist.glob("exoconsole-*.tar.gz")
    with tarfile.open(archive) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    assert {f"migrations/{p.relative_to(REPO / 'migrations')}"
            for p in (REPO / "migrations").rglob("*.sql")} <= names
    assert {"web/index.html", "web/app.js", "web/node_modules/uplot/dist/uPlot.esm.js",
            "web/node_modules/uplot/LICENSE", "setup.py"} <= names
    assert not [n for n in names if n.startswith(("web/tests/", "web/node_modules/axe"))]
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--no-build-isolation", "--no-index", "--target", str(target),
                    str(archive)], check=True, timeout=600, cwd=tmp_path)
    shipped = target / "server" / "assets"
    assert sorted(p.name for p in (shipped / "migrations").glob("*.sql")) == sorted(
        p.name for p in (REPO / "migrations").glob("*.sql"))
    assert (shipped / "web" / "index.html").read_bytes() == \
        (REPO / "web" / "index.html").read_bytes()
    assert (shipped / "web" / "node_modules" / "uplot" / "dist" / "uPlot.esm.js").is_file()
