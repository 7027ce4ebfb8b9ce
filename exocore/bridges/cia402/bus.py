"""Several CiA 402 drives on one CAN bus, stepped together: one SYNC a period for all of them.

The hip–knee gait exoskeleton of paper 001 has four drives (both legs' hips and knees) on one
bus. Each leg is a bridge of its own in the runtime (one :class:`~exocore.runtime.loop.ControlLoop`
a leg), so the bus is shared: :class:`Cia402Bus` owns the network and the drives, and each
joint (:class:`~exocore.bridges.cia402.sea_joint.Cia402SeaJoint`) asks it for its drive's
reading of the present period.

One period is sent, then collected. :meth:`Cia402Bus.sync` sends RPDO1 of every drive (its
controlword and the torque of the joint's last command), the host heartbeat every
``heartbeat_every`` periods and one SYNC, and returns at once; :meth:`Cia402Bus.reading` then
collects, to ``reply_window`` on the clock, only what the asking joint's drive still owes
(the other drives' frames that come first are taken on the way; late ones of an earlier SYNC
are counted and consumed first, per drive, as :class:`~exocore.bridges.cia402.drive.Cia402Drive`
does alone). So a joint reads its two encoders while the drives' TPDOs are on the wire: the
first joint's TPDOs arrive while it reads, the later joints' have arrived by then, and a
period costs the bus time or the encoder reads, whichever is longer, not their sum. A period
starts when a joint syncs a second time, so the joints of both legs, read in any order once a
period, share one SYNC. Bus time per period with four drives: four RPDO1 (4 bytes), SYNC (0),
eight TPDOs (8 and 4 bytes) and the heartbeat (1) — :func:`bus_period_time`.

Opening: the first joint to open opens the network, configures every drive by SDO (with
read-back, canopen's notifier running), then stops the notifier, sets each node OPERATIONAL
and runs one period; the last joint to close sends one more period (so the disables reach the
drives) and closes the network.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import can
import canopen

from exocore.bridges.base import BridgeError
from exocore.bridges.cia402.drive import (
    Cia402Drive,
    Cia402DriveConfig,
    Cia402Reading,
    collect,
    send_host_heartbeat,
    send_sync,
)
from exocore.clock import Clock
from exocore.validation import ConfigError, check_range

log = logging.getLogger(__name__)

_FRAME_OVERHEAD_BITS = 47  # standard 11-bit frame: SOF … EOF + 3-bit interframe space
_STUFFING = 1.2  # at most ~20 % stuff bits
#: data bytes of one drive's frames in a period: RPDO1, TPDO1, TPDO2
DRIVE_FRAMES = (4, 8, 4)


def bus_period_time(bitrate: int, drives: int) -> float:
    """[s] bus time of one period with ``drives`` drives: their RPDO1, TPDO1 and TPDO2, one
    SYNC and one host heartbeat (counted every period: the worst one)."""
    check_range("bitrate", bitrate, 10_000, 1_000_000, "bit/s")
    check_range("drives", drives, 1, 127)
    frames = (0, 1) + DRIVE_FRAMES * drives
    bits = sum(_STUFFING * (_FRAME_OVERHEAD_BITS + 8 * n) for n in frames)
    return bits / bitrate


class Cia402Bus:
    """The drives of ``configs`` on the bus ``open_bus()`` returns (module docstring)."""

    def __init__(self, open_bus: Callable[[], can.BusABC], clock: Clock,
                 configs: Sequence[Cia402DriveConfig]) -> None:
        if not configs:
            raise ConfigError("drives", "a CAN bus needs at least one drive")
        ids = [c.node_id for c in configs]
        if len(set(ids)) != len(ids):
            raise ConfigError("node_id", f"node-IDs {ids} are not distinct")
        first = configs[0]
        for c in configs[1:]:
            for name in ("period", "host_id", "heartbeat_every", "reply_window"):
                if getattr(c, name) != getattr(first, name):
                    raise ConfigError(name, f"drives on one bus share {name}: "
                                      f"{getattr(c, name)} against {getattr(first, name)}")
        self._open_bus = open_bus
        self._clock = clock
        self.configs = tuple(configs)
        self._network: canopen.Network | None = None
        self._drives: dict[int, Cia402Drive] = {}
        self._torque = {c.node_id: 0.0 for c in configs}
        self._readings: dict[int, Cia402Reading] = {}
        self._taken: set[int] = set()  # node-IDs that have synced in the present period
        self._sent_at = 0.0  # [s] clock time the present period's first frame went
        self._io = 0.0  # [s] the present period's time spent sending and collecting
        self._collected = True  # every drive's reading of the present period is in
        self._users: set[int] = set()  # node-IDs of the joints open on the bus
        self._periods = 0
        self.io_times: list[float] = []  # [s] every period's send + wait

    @property
    def period(self) -> float:
        """[s] the SYNC period (every drive's 0x1006)."""
        return self.configs[0].period

    def drive(self, node_id: int) -> Cia402Drive:
        drive = self._drives.get(node_id)
        if drive is None:
            raise BridgeError("not_open", f"drive {node_id} is not open")
        return drive

    @property
    def is_open(self) -> bool:
        return self._network is not None

    def open(self, node_id: int) -> None:
        """The joint on drive ``node_id`` opens: the first one opens and starts the bus."""
        if node_id not in self._torque:
            raise ConfigError("node_id", f"drive {node_id} is not on this bus")
        if self._network is None:
            self._start()
        self._users.add(node_id)

    def _start(self) -> None:
        network = canopen.Network(self._open_bus())
        self._network = network
        try:
            network.connect()
            drives = [Cia402Drive(network, self._clock, c) for c in self.configs]
            for d in drives:
                d.configure()
            for d in drives:
                d.start()
            self._drives = {d.config.node_id: d for d in drives}
            self.cycle()
        except BridgeError:
            self._shut()
            raise
        except (can.CanError, OSError, ValueError) as exc:
            self._shut()
            raise BridgeError("link_lost", f"CAN adapter: {exc}") from exc

    def close(self, node_id: int) -> None:
        """The joint on drive ``node_id`` closes (its drive disabled): the last one sends
        one more period, so every disable reaches its drive, and closes the bus."""
        self._users.discard(node_id)
        if self._users or self._network is None:
            return
        for d in self._drives.values():
            d.disable()
        try:
            self.cycle()
        except BridgeError as exc:
            log.warning("CAN bus: last period at close: %s", exc)
        self._shut()

    def _shut(self) -> None:
        if self._network is not None:
            try:
                self._network.disconnect()
            except Exception as exc:  # closing a dead adapter; nothing more to do with it
                log.debug("CAN bus shutdown: %s", exc)
        self._network = None
        self._drives = {}
        self._readings = {}
        self._taken = set()

    def command(self, node_id: int, torque: float) -> None:
        """[N·m] at drive ``node_id``'s output, sent with the next period's SYNC."""
        self._torque[node_id] = float(torque)

    def since_sync(self) -> float:
        """[s] on the clock, since the present period's SYNC went (the drives' sample)."""
        return self._clock.now() - self._sent_at

    def sync(self, node_id: int) -> None:
        """Drive ``node_id``'s joint starts its period: if it has synced in the present one
        already, the present period ends (what is still owed is collected) and the next one
        is sent (module docstring)."""
        if node_id in self._taken or not self._readings:
            self._send()
        self._taken.add(node_id)

    def reading(self, node_id: int) -> Cia402Reading:
        """Drive ``node_id``'s reading of the present period: what its drive still owes is
        collected first, to the reply window."""
        if not self._readings:
            self._send()
        if not self._collected:
            self._collect(self.drive(node_id))
        return self._readings[node_id]

    def cycle(self) -> None:
        """One whole period for every drive on the bus: sent, then collected."""
        self._send()
        self._collect(None)

    def _send(self) -> None:
        network = self._network
        if network is None:
            raise BridgeError("not_open", "the CAN bus is not open")
        if not self._collected:
            self._collect(None)  # the period ending: its late frames are counted as late
        cfg = self.configs[0]
        drives = tuple(self._drives.values())
        t0 = self._clock.now()
        try:
            for d in drives:
                d.send_command(self._torque[d.config.node_id])
            if self._periods % cfg.heartbeat_every == 0:
                send_host_heartbeat(network, cfg.host_id)
            self._periods += 1
            send_sync(network)
        except can.CanError as e:
            raise BridgeError("link_lost", f"CAN adapter: {e}") from e
        self._sent_at = t0
        self._io = self._clock.now() - t0
        self._collected = False
        self._taken = set()
        self._readings = {d.config.node_id: d.reading(self._io) for d in drives}

    def _collect(self, drive: Cia402Drive | None) -> None:
        """What ``drive`` (None: every drive) still owes of the present period, to the reply
        window; the readings updated."""
        network = self._network
        if network is None:
            raise BridgeError("not_open", "the CAN bus is not open")
        drives = tuple(self._drives.values())
        wanted = drives if drive is None else (drive,)
        t0 = self._clock.now()
        try:
            collect(network, self._clock, wanted, self._sent_at + self.configs[0].reply_window)
        except can.CanError as e:
            raise BridgeError("link_lost", f"CAN adapter: {e}") from e
        self._io += self._clock.now() - t0
        self._readings = {d.config.node_id: d.reading(self._io) for d in drives}
        if not any(d.owes for d in drives) or drive is None:
            self._collected = True
            self.io_times.append(self._io)
