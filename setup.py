"""The wheel's extra build step (the project's metadata is in pyproject.toml).

The server reads two folders that live at the top of the repository, beside the packages:
``migrations/`` (the SQLite schema) and ``web/`` (the browser console). An installed package
cannot reach the checkout it was built from, so the built wheel carries copies of them inside
the ``server.assets`` package, where :mod:`server.assets` looks first. Of ``web/`` only what
the console serves is copied: its pages, modules and styles, not its tests or npm manifests,
and of ``node_modules`` only the files the console references (uPlot's built module and
style sheet) with their package's licence. An editable install copies nothing: the checkout's
own folders serve.
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Iterator
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
WEB = ROOT / "web"
#: Parts of web/ the console never serves.
WEB_SKIP_DIRS = {"node_modules", "tests"}
WEB_SKIP_FILES = {"package.json", "package-lock.json"}
#: A module import or link into web/node_modules from a page, module or style sheet.
NODE_MODULE_REF = re.compile(r"node_modules/([A-Za-z0-9@._/-]+)")


def web_files() -> Iterator[Path]:
    """The console's own files, relative to web/, then the node-module files they name."""
    own = sorted(p.relative_to(WEB) for p in WEB.rglob("*") if p.is_file()
                 and p.relative_to(WEB).parts[0] not in WEB_SKIP_DIRS
                 and p.name not in WEB_SKIP_FILES and not p.name.startswith("."))
    yield from own
    referenced: set[Path] = set()
    for rel in own:
        if rel.suffix in {".html", ".js", ".css"}:
            text = (WEB / rel).read_text(encoding="utf-8")
            referenced.update(Path("node_modules", ref) for ref in NODE_MODULE_REF.findall(text))
    for rel in sorted(referenced):
        if not (WEB / rel).is_file():
            raise FileNotFoundError(f"web/{rel} is referenced by the console but missing: run "
                                    "`cd web && npm ci` before building the wheel")
        yield rel
        package = WEB / "node_modules" / rel.parts[1]
        for licence in sorted(package.glob("LICEN[CS]E*")):
            yield licence.relative_to(WEB)


def asset_files() -> Iterator[tuple[Path, Path]]:
    """(source, destination relative to server/assets/) for every shipped file."""
    # Each dialect's migrations: SQLite's at the top, PostgreSQL's in postgresql/.
    for sql in sorted((ROOT / "migrations").rglob("*.sql")):
        yield sql, Path("migrations", sql.relative_to(ROOT / "migrations"))
    for rel in dict.fromkeys(web_files()):
        yield WEB / rel, Path("web", rel)


class BuildPyWithAssets(build_py):
    """build_py, then the migrations and the console into ``server/assets/``."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        target = Path(self.build_lib, "server", "assets")
        for source, rel in asset_files():
            (target / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, target / rel)


setup(cmdclass={"build_py": BuildPyWithAssets})
