"""The 3D view of one session: a viser server on loopback showing each leg's URDF twice,
the measured pose solid and the desired pose as a translucent ghost over it.

Decision: one viser server per viewed session (a live session, or one replay), not
per-client scenes of one server. A viser server costs about one thread and an event loop;
with one per session every browser connected to it sees the same scene, which is what a
live session is. Per-client scenes would need the proxy to tell viser which session a
client belongs to, and viser's public API has no way to attach that to a connection (the
client ids are private state); mapping them would tie us to viser's internals. A replay is
its own view (its own server), so two browsers can replay two sessions — or the same one at
different moments — at once.

The ghost is drawn over the measured leg (same base) rather than beside it: the tracking
error is then the visible gap between the two, which is what a therapist looks for.

Viser listens on loopback only (the console proxies the WebSocket behind its login, see
:mod:`server.viewer.proxy`); it silently moves to the next free port when the one asked
for is taken, so the port it actually bound is checked and returned.
"""

from __future__ import annotations

import io
import ipaddress
import logging
import threading
from collections.abc import Mapping

import numpy as np
import viser
import yourdfpy
from viser.extras import ViserUrdf

from exocore.validation import ConfigError

log = logging.getLogger(__name__)

#: Lateral distance between the two legs' joint centres [m] (ROS convention: +y is left).
LEG_SPACING = 0.2
LEG_OFFSET_Y = {"left": LEG_SPACING / 2.0, "right": -LEG_SPACING / 2.0}
#: The desired pose's ghost: green at 35 % opacity (visible through, distinct from the
#: measured leg's blue/orange links).
GHOST_RGBA = (0.1, 0.75, 0.3, 0.35)


def check_loopback(host: str) -> None:
    """Refuse any non-loopback address: viser has no login of its own."""
    try:
        address = ipaddress.ip_address(host)
    except ValueError as err:
        raise ConfigError("viewer_host", f"viewer_host must be a loopback IP address "
                                         f"(127.0.0.0/8 or ::1), got {host!r}") from err
    if not address.is_loopback:
        raise ConfigError("viewer_host", f"viewer_host must be loopback (127.0.0.0/8 or ::1), "
                                         f"got {host!r}: viser has no authentication")


class LegView:
    """One leg in the scene: its measured pose and the desired pose's ghost."""

    def __init__(self, server: viser.ViserServer, leg: str, urdf: str) -> None:
        root = f"/{leg}"
        server.scene.add_frame(root, show_axes=False, position=(0.0, LEG_OFFSET_Y[leg], 0.0))
        self.measured = ViserUrdf(server, yourdfpy.URDF.load(io.StringIO(urdf)),
                                  root_node_name=f"{root}/measured")
        self.desired = ViserUrdf(server, yourdfpy.URDF.load(io.StringIO(urdf)),
                                 root_node_name=f"{root}/desired",
                                 mesh_color_override=GHOST_RGBA)
        self.joint_names = self.measured.get_actuated_joint_names()

    def show(self, q: np.ndarray, q_ref: np.ndarray) -> None:
        """Pose both models [rad, model coordinates, one per joint]."""
        self.measured.update_cfg(np.asarray(q, dtype=float))
        self.desired.update_cfg(np.asarray(q_ref, dtype=float))


class SessionScene:
    """A viser server on loopback with the session's legs (URDF text by leg)."""

    def __init__(self, urdfs: Mapping[str, str], host: str = "127.0.0.1", port: int = 0,
                 label: str = "exoconsole") -> None:
        check_loopback(host)
        if not urdfs:
            raise ConfigError("urdfs", "a scene needs at least one leg")
        unknown = sorted(set(urdfs) - set(LEG_OFFSET_Y))
        if unknown:
            raise ConfigError("urdfs", f"legs must be 'left' or 'right', got {unknown}")
        self.server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
        bound = self.server.get_port()
        if bound <= 0 or (port != 0 and bound != port):
            self.server.stop()
            raise OSError(f"viser bound port {bound} instead of the {port} asked for "
                          "(it moves to the next free port silently); choose a free port")
        self.port = bound
        self.host = host
        self._lock = threading.Lock()
        self.pose_updates = 0
        self.server.gui.configure_theme(show_logo=False,
                                         show_share_button=False, dark_mode=False)
        # The console draws its own controls around the view; viser's panel starts folded.
        self.server.gui.main_panel.minimize()
        self.server.scene.set_up_direction("+z")
        # No shadows (viser casts them by default): a second render pass per frame and
        # soft-shadow sampling per pixel, for nothing a therapist reads off the view; on a
        # machine without a GPU (WebGL in software) they were most of the browser's work.
        self.server.scene.configure_default_lights(enabled=True, cast_shadow=False)
        self.server.scene.add_grid("/floor", width=2.0, height=2.0, cell_size=0.1,
                                    position=(0.0, 0.0, 0.0))
        self.server.initial_camera.position = (0.6, -1.9, 1.0)
        self.server.initial_camera.look_at = (0.2, 0.0, 0.5)
        self.legs = {leg: LegView(self.server, leg, text) for leg, text in urdfs.items()}
        log.info("viewer on %s:%d with legs %s", host, bound, sorted(self.legs))

    def show(self, q: Mapping[str, np.ndarray], q_ref: Mapping[str, np.ndarray]) -> None:
        """Pose every leg at once (one atomic scene update) [rad, model coordinates]."""
        with self._lock, self.server.atomic():
            for leg, view in self.legs.items():
                view.show(q[leg], q_ref[leg])
            self.pose_updates += 1

    @property
    def clients(self) -> int:
        return len(self.server.get_clients())

    def close(self) -> None:
        self.server.stop()


__all__ = ["GHOST_RGBA", "LegView", "SessionScene", "check_loopback"]
