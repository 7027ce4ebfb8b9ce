"""The 3D view's page: viser's own self-contained client page, served as it is but for a
style sheet and a script of ours at the top of its head.

Why the page is not served untouched:

* **viser's own panels.** Its control panel (title, connection state, server address,
  "Dev Settings", the scene tree) and its notifications are a developer's tools, and the
  console draws its own controls around the view. viser 1.1 has no setting that hides them:
  ``configure_theme`` hides only the logo and the share button, and ``main_panel.minimize()``
  folds the panel to a bar, but only once the socket is up (before that, and whenever it is
  down, the panel is open, saying "Inactive") and not in its narrow layout (a frame under
  36 em). Its "Software WebGL rendering detected" notification is raised by the client
  itself, never closes on its own, and has no setting. The style sheet hides them all, so
  the frame shows the scene only.
* **Reconnecting.** viser's client opens its socket once and, when that fails or drops,
  retries (every second) only while its document has focus. A frame inside the console
  never has it: the console page keeps the focus (its Esc key is E-STOP). So one failed
  first attempt — viser gives a handshake 5 s, which a loaded machine rendering WebGL in
  software can exceed — left the view blank for good, its panel open saying "Inactive".
  The script has the client retry whenever the frame is shown (the page visible), whatever
  holds the focus, and stop while the page is hidden.
* **Frames the view draws.** viser's client draws on every animation frame (60 a second),
  but the pose it draws changes about 25 times a second (the live view's update rate), so
  most of those frames draw the same picture again. Without a GPU every one is drawn on the
  CPU, the CPU the console page's E-STOP, charts and the control loop share: the script lets
  the client draw at most :data:`VIEW_MAX_FPS` frames a second (animation frame callbacks of
  the skipped frames wait for the next drawn one), which shows every pose.

Nothing of viser's is changed on disk: the page is read from viser's installed client
(:data:`VISER_CLIENT_INDEX`) and the additions are inserted into the copy served.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

import viser

VISER_CLIENT_INDEX = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"

#: Every panel of viser's (its control panel floating, docked or as the narrow layout's
#: bottom sheet, and any panel a scene adds: the console's scenes add none) is a Mantine
#: Paper; its notifications live in Mantine's notification roots. The canvas is neither.
FRAME_STYLE = """
#root .mantine-Paper-root, [data-floating-window], [data-dock-side],
.mantine-Notifications-root { display: none !important; }
"""

#: viser decides whether to retry from ``document.hasFocus()`` each time its socket closes
#: and on the window's focus and blur events (its only use of either): the frame answers
#: "shown", and tells it when that changes.
FRAME_SCRIPT = """
(() => {
  "use strict";
  const shown = () => document.visibilityState === "visible";
  Object.defineProperty(document, "hasFocus", { configurable: true, value: shown });
  document.addEventListener("visibilitychange", () => {
    window.dispatchEvent(new Event(shown() ? "focus" : "blur"));
  });
})();
"""

#: [1/s] the 3D view's frames at most: above the live view's pose updates (about 25/s).
VIEW_MAX_FPS = 30

#: ``requestAnimationFrame`` gated to frames at least 1/VIEW_MAX_FPS apart (less 2 ms of a
#: display's jitter): every callback of a drawn frame runs in it, the others wait for the
#: next drawn frame; ids stay valid for ``cancelAnimationFrame`` while they wait.
FRAME_RATE_SCRIPT = """
(() => {
  "use strict";
  const FRAME_MS = 1000 / VIEW_MAX_FPS;
  const raf = window.requestAnimationFrame.bind(window);
  const caf = window.cancelAnimationFrame.bind(window);
  let drawn = -Infinity;
  const draws = (t) => {
    if (t === drawn) return true;
    if (t - drawn >= FRAME_MS - 2) { drawn = t; return true; }
    return false;
  };
  let next = 0;
  const waiting = new Map();
  window.requestAnimationFrame = (callback) => {
    const id = ++next;
    const frame = (t) => {
      if (draws(t)) { waiting.delete(id); callback(t); } else waiting.set(id, raf(frame));
    };
    waiting.set(id, raf(frame));
    return id;
  };
  window.cancelAnimationFrame = (id) => {
    const native = waiting.get(id);
    if (native !== undefined) { caf(native); waiting.delete(id); }
  };
})();
""".replace("VIEW_MAX_FPS", str(VIEW_MAX_FPS))

_HEAD = re.compile(rb"<head[^>]*>", re.IGNORECASE)


def frame_additions() -> bytes:
    return (f'<style id="exo-view-style">{FRAME_STYLE}</style>'
            f'<script id="exo-view-script">{FRAME_SCRIPT}{FRAME_RATE_SCRIPT}</script>').encode()


@functools.cache
def viewer_page_html() -> bytes:
    """viser's client page with :func:`frame_additions` first in its head (before viser's
    own loader script, so the script runs before the client does)."""
    page = VISER_CLIENT_INDEX.read_bytes()
    head = _HEAD.search(page)
    if head is None:
        raise RuntimeError(f"{VISER_CLIENT_INDEX} has no <head>: this viser release's client "
                           "page cannot carry the view's additions")
    return page[:head.end()] + frame_additions() + page[head.end():]


__all__ = ["FRAME_RATE_SCRIPT", "FRAME_SCRIPT", "FRAME_STYLE", "VIEW_MAX_FPS", "VISER_CLIENT_INDEX",
           "viewer_page_html"]
