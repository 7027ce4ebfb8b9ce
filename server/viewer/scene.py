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

Loopback is not private: any program of any user on the machine can open that port, and
viser has no authentication. Each scene therefore has a secret that only the console's proxy
knows and sends in its handshake (``X-Exo-View-Secret``); a connection without it is closed
(1008) before viser sends it anything. Viser offers no public hook on the handshake, so the
check rides its connection callback and reads the connection's request from the websocket
server viser keeps; where a viser release no longer has them the scene refuses to start
(fails closed) rather than serve an open port.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import math
import secrets
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np
import viser
import viser.transforms as tf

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


@dataclass(frozen=True, slots=True)
class _Joint:
    name: str
    kind: str  # "revolute" or "fixed"
    parent: str
    child: str
    xyz: tuple[float, float, float]  # [m] the joint's origin in its parent link's frame
    rpy: tuple[float, float, float]  # [rad] URDF's fixed-axis roll, pitch, yaw
    axis: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class _Visual:
    link: str
    shape: str  # "cylinder" or "box"
    size: tuple[float, ...]  # [m] cylinder (radius, length); box (x, y, z)
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    rgba: tuple[float, float, float, float]


def _numbers(el: ET.Element | None, attribute: str, default: tuple[float, ...]
             ) -> tuple[float, ...]:
    """The numbers of ``el``'s ``attribute`` (URDF's defaults when either is missing)."""
    text = None if el is None else el.get(attribute)
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        values = ()
    if len(values) != len(default):
        raise ConfigError("urdf", f"{attribute}: expected {len(default)} numbers, got {text!r}")
    return values


def _vec3(el: ET.Element | None, attribute: str,
          default: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[float, float, float]:
    x, y, z = _numbers(el, attribute, default)
    return (x, y, z)


def _link_of(joint: ET.Element, tag: str) -> str:
    el = joint.find(tag)
    if el is None or "link" not in el.attrib:
        raise ConfigError("urdf", f"joint {joint.get('name')!r} has no {tag} link")
    return el.attrib["link"]


def _parse_urdf(urdf: str) -> tuple[list[_Joint], list[_Visual]]:
    """The joints and the link visuals of one of our URDFs (server/viewer/urdf.py writes
    them: a chain of fixed and revolute joints, cylinder and box visuals)."""
    try:
        robot = ET.fromstring(urdf)
    except ET.ParseError as err:
        raise ConfigError("urdf", f"not a URDF (XML): {err}") from err
    joints = [_Joint(name=el.get("name", ""), kind=el.get("type", ""),
                     parent=_link_of(el, "parent"), child=_link_of(el, "child"),
                     xyz=_vec3(el.find("origin"), "xyz"), rpy=_vec3(el.find("origin"), "rpy"),
                     axis=_vec3(el.find("axis"), "xyz", (1.0, 0.0, 0.0)))
              for el in robot.iter("joint")]
    visuals = []
    for link in robot.iter("link"):
        for el in link.iter("visual"):
            geometry = el.find("geometry")
            shape = geometry[0] if geometry is not None and len(geometry) else None
            if shape is None or shape.tag not in ("cylinder", "box"):
                raise ConfigError("urdf", f"link {link.get('name')!r}: only cylinder and "
                                          "box visuals are drawn")
            size = (_numbers(shape, "radius", (0.0,)) + _numbers(shape, "length", (0.0,))
                    if shape.tag == "cylinder" else _vec3(shape, "size"))
            r, g, b, a = _numbers(el.find("material/color"), "rgba", (0.7, 0.7, 0.7, 1.0))
            visuals.append(_Visual(link=link.get("name", ""), shape=shape.tag, size=size,
                                   xyz=_vec3(el.find("origin"), "xyz"),
                                   rpy=_vec3(el.find("origin"), "rpy"), rgba=(r, g, b, a)))
    return joints, visuals


class _Model:
    """One drawing of a leg's URDF: a frame per joint origin, under it a frame that turns
    about the joint's axis (the only thing a pose update changes), the links' shapes."""

    def __init__(self, server: viser.ViserServer, root: str, joints: list[_Joint],
                 visuals: list[_Visual], color: tuple[float, float, float, float] | None
                 ) -> None:
        server.scene.add_frame(root, show_axes=False)
        frame_of = {"world": root}
        self.axes: list[tuple[float, float, float]] = []
        self.turning: list[viser.FrameHandle] = []
        #: Each link's frames from the model's root down, whose poses compose to its pose.
        self.chains: dict[str, tuple[viser.FrameHandle, ...]] = {"world": ()}
        #: Each link visual's shape, in the URDF's order.
        self.shapes: list[Any] = []
        pending = list(joints)
        while pending:  # parents before children, whatever the file's order
            joint = next((j for j in pending if j.parent in frame_of), None)
            if joint is None:
                raise ConfigError("urdf", f"joints {[j.name for j in pending]} do not hang "
                                          "from the world link")
            pending.remove(joint)
            at = f"{frame_of[joint.parent]}/{joint.name}"
            chain = self.chains[joint.parent] + (server.scene.add_frame(
                at, show_axes=False, position=joint.xyz,
                wxyz=tf.SO3.from_rpy_radians(*joint.rpy).wxyz),)
            if joint.kind == "revolute":
                norm = math.hypot(*joint.axis)
                if not math.isfinite(norm) or norm < 1e-9:
                    raise ConfigError("urdf", f"joint {joint.name!r}: its axis "
                                              f"{joint.axis} has no direction")
                at = f"{at}/q"
                self.turning.append(server.scene.add_frame(at, show_axes=False))
                # unit axis: the pose's quaternion (cos q/2, sin q/2 · axis) assumes it
                ax, ay, az = (c / norm for c in joint.axis)
                self.axes.append((ax, ay, az))
                chain += (self.turning[-1],)
            elif joint.kind != "fixed":
                raise ConfigError("urdf", f"joint {joint.name!r}: only revolute and fixed "
                                          "joints are drawn")
            frame_of[joint.child] = at
            self.chains[joint.child] = chain
        for n, v in enumerate(visuals):
            rgba = color or v.rgba
            rgb = (round(255 * rgba[0]), round(255 * rgba[1]), round(255 * rgba[2]))
            opacity = rgba[3] if rgba[3] < 1.0 else None
            name = f"{frame_of[v.link]}/visual_{n}"
            wxyz = tf.SO3.from_rpy_radians(*v.rpy).wxyz
            if v.shape == "cylinder":
                self.shapes.append(server.scene.add_cylinder(
                    name, radius=v.size[0], height=v.size[1], color=rgb, opacity=opacity,
                    cast_shadow=False, receive_shadow=False, wxyz=wxyz, position=v.xyz))
            else:
                self.shapes.append(server.scene.add_box(
                    name, dimensions=(v.size[0], v.size[1], v.size[2]), color=rgb,
                    opacity=opacity, cast_shadow=False, receive_shadow=False, wxyz=wxyz,
                    position=v.xyz))

    def pose(self, q: np.ndarray) -> None:
        """[rad] one angle per revolute joint, in the URDF's order."""
        for handle, (ax, ay, az), angle in zip(self.turning, self.axes, q, strict=True):
            c, s = math.cos(0.5 * angle), math.sin(0.5 * angle)
            handle.wxyz = (c, ax * s, ay * s, az * s)

    def angles(self) -> np.ndarray:
        """[rad] the angle each revolute joint is drawn at, read back from its frame's
        orientation (what viser sends its clients), in the URDF's order."""
        out = []
        for handle, (ax, ay, az) in zip(self.turning, self.axes, strict=True):
            w, x, y, z = (float(c) for c in handle.wxyz)
            out.append(2.0 * math.atan2(x * ax + y * ay + z * az, w))
        return np.array(out)


class LegView:
    """One leg in the scene: its measured pose and the desired pose's ghost.

    Decision: drawn from the URDF with viser's own shapes (a cylinder or box per link
    visual, a frame per joint), not with viser's URDF loader (``ViserUrdf``). The loader's
    meshes come through glTF, whose default material is fully metallic, so they need an
    environment map to be seen, and image-based lighting is costly in software WebGL (a
    clinic PC without a GPU, the test machine): the view alone drew 31.1 animation frames a
    second with it, 49.3 now (medians, old and new alternating in one run). And a pose
    update there is the URDF's whole forward kinematics plus every frame's pose: 3.37 ms of
    Python for two legs, measured and ghost, on the server's thread; here it is one
    quaternion per joint, 0.49 ms (medians of 400, alternating in one run).
    tests/server/viewer/test_viewer_scene.py checks the drawn frames against the URDF's forward
    kinematics (yourdfpy).
    """

    def __init__(self, server: viser.ViserServer, leg: str, urdf: str) -> None:
        root = f"/{leg}"
        server.scene.add_frame(root, show_axes=False, position=(0.0, LEG_OFFSET_Y[leg], 0.0))
        joints, visuals = _parse_urdf(urdf)
        self.measured = _Model(server, f"{root}/measured", joints, visuals, None)
        self.desired = _Model(server, f"{root}/desired", joints, visuals, GHOST_RGBA)
        self.joint_names = tuple(j.name for j in joints if j.kind == "revolute")

    def show(self, q: np.ndarray, q_ref: np.ndarray) -> None:
        """Pose both models [rad, model coordinates, one per joint]."""
        self.measured.pose(np.asarray(q, dtype=float))
        self.desired.pose(np.asarray(q_ref, dtype=float))

    def drawn(self) -> tuple[np.ndarray, np.ndarray]:
        """[rad] the measured model's and the ghost's joint angles as drawn."""
        return self.measured.angles(), self.desired.angles()


#: The handshake header that carries a scene's secret from the console's proxy.
SECRET_HEADER = "X-Exo-View-Secret"
#: WebSocket close code for a connection without the secret (policy violation).
_CLOSE_POLICY = 1008


def _guard_handshakes(server: viser.ViserServer, secret: str) -> None:
    """Close every connection whose handshake lacks ``secret`` before viser sends it a
    message (the connection callbacks run before viser's senders start)."""
    websock = getattr(server, "_websock_server", None)
    live = getattr(websock, "_live_connections", None)
    register = getattr(websock, "on_client_connect", None)
    if not isinstance(live, dict) or register is None:
        raise RuntimeError("this viser release offers no way to check the view's secret; "
                           "refusing to serve the 3D view on an open port")
    expected = secret.encode()

    async def check(conn: Any) -> None:
        connection = live.get(conn.client_id)
        request = getattr(connection, "request", None)
        sent = request.headers.get(SECRET_HEADER, "") if request is not None else ""
        if connection is not None and not hmac.compare_digest(sent.encode(), expected):
            log.warning("viewer on port %d: refused a connection without the view's secret",
                        server.get_port())
            await connection.close(_CLOSE_POLICY, "not allowed")

    register(check)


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
        #: Sent by the console's proxy in every handshake (SECRET_HEADER); never logged.
        self.secret = secrets.token_urlsafe(32)
        try:
            _guard_handshakes(self.server, self.secret)
        except Exception:
            self.server.stop()
            raise
        self._lock = threading.Lock()
        self.pose_updates = 0
        #: [s] by leg, the session time of the sample the leg is drawn at (None: not told).
        self.shown_t: dict[str, float | None] = {leg: None for leg in urdfs}
        self.server.gui.configure_theme(show_logo=False,
                                         show_share_button=False, dark_mode=False)
        # The console draws its own controls around the view: viser's panels are hidden by
        # the view's page (server/viewer/page.py); folded too, in case a page without it
        # (viser's own, straight from this server) is opened.
        self.server.gui.main_panel.minimize()
        self.server.scene.set_up_direction("+z")
        # No shadows (viser casts them by default): a second render pass per frame and
        # soft-shadow sampling per pixel, for nothing a therapist reads off the view; on a
        # machine without a GPU (WebGL in software) they were most of the browser's work.
        self.server.scene.configure_default_lights(enabled=True, cast_shadow=False)
        # No environment map (image-based lighting): the links' plain materials are lit by
        # the default lights alone, at half the cost per frame in software WebGL (LegView).
        self.server.scene.configure_environment_map(hdri=None)
        # What the environment map gave, cheaply: an even fill from the sky and the floor, and
        # a key light from the camera's side (the default lights shine from above and below,
        # at grazing angles on an upright leg).
        self.server.scene.add_light_hemisphere("/lights/fill", sky_color=(255, 255, 255),
                                               ground_color=(110, 110, 120), intensity=1.2)
        self.server.scene.add_light_directional("/lights/key", intensity=1.5,
                                                position=(1.0, -2.0, 1.5))
        self.server.scene.add_grid("/floor", width=2.0, height=2.0, cell_size=0.1,
                                    position=(0.0, 0.0, 0.0))
        self.server.initial_camera.position = (0.6, -1.9, 1.0)
        self.server.initial_camera.look_at = (0.2, 0.0, 0.5)
        try:
            self.legs = {leg: LegView(self.server, leg, text) for leg, text in urdfs.items()}
        except Exception:
            self.server.stop()  # a URDF the view cannot draw leaves no server behind
            raise
        log.info("viewer on %s:%d with legs %s", host, bound, sorted(self.legs))

    def show(self, q: Mapping[str, np.ndarray], q_ref: Mapping[str, np.ndarray],
             t: Mapping[str, float] | None = None) -> None:
        """Pose every leg at once (one atomic scene update) [rad, model coordinates];
        ``t``: by leg, the session time [s] of the sample posed."""
        with self._lock, self.server.atomic():
            for leg, view in self.legs.items():
                view.show(q[leg], q_ref[leg])
                self.shown_t[leg] = None if t is None else float(t[leg])
            self.pose_updates += 1

    def drawn(self) -> dict[str, dict[str, Any]]:
        """What each leg is drawn at: its joints' names, the measured pose (``q``) and the
        ghost's (``q_ref``) [rad, model coordinates] read back from the scene, and the
        session time of the sample they came from (``t`` [s], None when not told)."""
        with self._lock:
            out = {}
            for leg, view in self.legs.items():
                q, q_ref = view.drawn()
                out[leg] = {"joints": list(view.joint_names), "t": self.shown_t[leg],
                            "q": q.tolist(), "q_ref": q_ref.tolist()}
            return out

    @property
    def clients(self) -> int:
        return len(self.server.get_clients())

    def close(self) -> None:
        self.server.stop()


__all__ = ["GHOST_RGBA", "SECRET_HEADER", "LegView", "SessionScene", "check_loopback"]
