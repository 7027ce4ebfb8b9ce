"""What the catalogue needs to offer a controller: its :class:`ControllerSpec`.

Its own module, below both the controllers and the catalogue: a controller module builds its
spec (``spec()``) without importing the catalogue, and the catalogue imports the controllers
— so there is no import cycle between them.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, fields, is_dataclass
from typing import Any

from exocore.controllers.base import (
    CompiledController,
    gain_schema,
    gains_from_dict,
    gains_to_dict,
)
from exocore.models.two_link import TwoLinkParams
from exocore.validation import ConfigError

#: A controller's name: what configurations and the command line use.
CONTROLLER_NAME = re.compile(r"^[a-z][a-z0-9_]{0,31}$")


@dataclass(frozen=True, slots=True)
class ControllerSpec:
    """Everything the catalogue needs to offer a controller."""

    name: str  # lower-case identifier, used in configurations and on the command line
    gains_class: type  # frozen dataclass of ranged gains (``gain(...)`` fields)
    make: Callable[[Any, TwoLinkParams], CompiledController]
    summary: str  # one line: the law and its source
    # Default gains; ``paper`` selects the gains of the paper's own experiment where those
    # differ (e.g. THOSMC without model compensation). None: ``gains_class()``.
    defaults: Callable[[bool], Any] | None = None
    origin: str = "builtin"  # "builtin" or "plugin:<distribution>"

    def __post_init__(self) -> None:
        if not CONTROLLER_NAME.match(self.name):
            raise ConfigError("name", f"controller name {self.name!r} must be 1–32 lower-case "
                                      "letters, digits or '_', starting with a letter")
        if not (is_dataclass(self.gains_class) and isinstance(self.gains_class, type)):
            raise ConfigError("gains_class", f"{self.name}: gains_class must be a dataclass")

    def default_gains(self, paper: bool = False) -> Any:
        return self.gains_class() if self.defaults is None else self.defaults(paper)

    def gains(self, overrides: dict[str, Any], paper: bool = False) -> Any:
        """Defaults with ``overrides`` applied; raises naming the gain and its range."""
        base = self.default_gains(paper)
        data = {f.name: getattr(base, f.name) for f in fields(base)}
        data.update(overrides)
        return gains_from_dict(self.gains_class, data)

    def build(self, overrides: dict[str, Any], nominal: TwoLinkParams,
              paper: bool = False) -> CompiledController:
        return self.make(self.gains(overrides, paper), nominal)

    def schema(self) -> list[dict[str, Any]]:
        rows = gain_schema(self.gains_class)
        defaults = gains_to_dict(self.default_gains())
        for row in rows:
            row["default"] = defaults[row["name"]]
        return rows
