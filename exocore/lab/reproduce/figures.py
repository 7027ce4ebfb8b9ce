"""The reproduction's PNG figures: matplotlib's object API on the Agg canvas (no pyplot, no
global state), each line envelope-decimated to at most 2000 points."""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Line:
    x: np.ndarray
    y: np.ndarray
    label: str
    style: str = "-"
    color: str | None = None
    width: float = 1.0


@dataclass(frozen=True, slots=True)
class Panel:
    title: str
    ylabel: str
    lines: tuple[Line, ...]
    xlabel: str = "t [s]"
    logy: bool = False
    hlines: tuple[tuple[float, str], ...] = ()  # (value, label), dashed grey
    xlim: tuple[float, float] | None = None


def envelope_decimate(x: np.ndarray, y: np.ndarray, buckets: int = 1000
                      ) -> tuple[np.ndarray, np.ndarray]:
    """At most 2·``buckets`` points that draw like the full line: each bucket of
    consecutive samples keeps its minimum and maximum, in time order.

    A panel is ~600 px wide, so 1000 buckets lose nothing visible — chattering and peaks
    keep their envelope — while a 54 000-sample run draws 2000 points instead of 54 000.
    """
    n = int(y.size)
    if n <= 2 * buckets:
        return x, y
    size = -(-n // buckets)  # samples per bucket, rounded up
    m = -(-n // size)  # buckets actually needed
    padded = np.concatenate([y, np.full(m * size - n, y[-1])]).reshape(m, size)
    base = np.arange(m) * size
    idx_lo = np.minimum(base + np.argmin(padded, axis=1), n - 1)
    idx_hi = np.minimum(base + np.argmax(padded, axis=1), n - 1)
    order = np.stack([np.minimum(idx_lo, idx_hi), np.maximum(idx_lo, idx_hi)],
                     axis=1).reshape(-1)
    return x[order], y[order]


class FigureWriter:
    """Writes PNG figures under ``root/figures`` and remembers them."""

    def __init__(self, root: Path, dpi: int) -> None:
        self.root = root
        self.dpi = dpi
        self.written: list[Path] = []
        (root / "figures").mkdir(parents=True, exist_ok=True)

    def save(self, name: str, title: str, caption: str, panels: Sequence[Panel],
             ncols: int = 1) -> dict[str, str]:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        nrows = math.ceil(len(panels) / ncols)
        fig = Figure(figsize=(6.4 * ncols, 2.6 * nrows + 0.6), dpi=self.dpi,
                     layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(nrows, ncols, squeeze=False)
        for k, panel in enumerate(panels):
            ax = axes[k // ncols][k % ncols]
            for ln in panel.lines:
                y = np.maximum(ln.y, 1e-12) if panel.logy else ln.y
                xs, y = envelope_decimate(np.asarray(ln.x), np.asarray(y))
                ax.plot(xs, y, ln.style, color=ln.color, lw=ln.width,
                        label=ln.label or None)  # None: left out of the legend
            if panel.logy:
                ax.set_yscale("log")
            # A reference line far outside the data (an actuator limit of 20 N·m over a
            # 2 N·m signal) would squash it: such a line is named in the title instead.
            lo, hi = ax.get_ylim()
            span = hi - lo
            off_scale = []
            for value, label in panel.hlines:
                if panel.logy or lo - 0.5 * span <= value <= hi + 0.5 * span:
                    ax.axhline(value, color="0.45", ls="--", lw=0.8, label=label or None)
                else:
                    off_scale.append(f"{value:g}")
            if panel.xlim is not None:
                ax.set_xlim(*panel.xlim)
            heading = panel.title
            if off_scale:
                heading += f" (dashed lines off scale: {', '.join(off_scale)})"
            ax.set_title(heading, fontsize=9)
            ax.set_xlabel(panel.xlabel, fontsize=8)
            ax.set_ylabel(panel.ylabel, fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(True, lw=0.3, alpha=0.6)
            _, labels = ax.get_legend_handles_labels()
            if any(labels):
                ax.legend(fontsize=7, loc="best")
        for k in range(len(panels), nrows * ncols):
            axes[k // ncols][k % ncols].set_visible(False)
        fig.suptitle(title, fontsize=10)
        rel = f"figures/{name}.png"
        fig.savefig(self.root / rel, format="png")
        self.written.append(self.root / rel)
        log.info("figure %s", rel)
        return {"path": rel, "caption": caption}


def figure_links(figures: Sequence[dict[str, str]]) -> str:
    return "\n\n".join(f"![{f['caption']}]({f['path']})  \n*{f['caption']}* — "
                       f"[{f['path']}]({f['path']})" for f in figures)

