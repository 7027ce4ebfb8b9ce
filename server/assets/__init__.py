"""Where the server finds the files it ships beside its code: the SQL migrations and the
browser console's static files.

In the checkout they are the repository's top-level ``migrations/`` and ``web/`` folders. A
built wheel (``pip install .``) carries copies of them inside this package (``setup.py``
copies them at build time, and only the files the console serves: not ``web/tests`` or the
node modules other than uPlot's two built files), because an installed package cannot reach a
checkout it was built from. The copy inside the package wins when it is there.
"""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent
_CHECKOUT = _HERE.parents[1]


def _shipped(name: str) -> Path:
    inside = _HERE / name
    return inside if inside.is_dir() else _CHECKOUT / name


def migrations_dir() -> Path:
    """The folder of numbered ``NNNN_name.sql`` migrations."""
    return _shipped("migrations")


def web_dir() -> Path:
    """The static console (``index.html`` and its ES modules)."""
    return _shipped("web")


__all__ = ["migrations_dir", "web_dir"]
