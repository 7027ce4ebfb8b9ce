"""The emulated knee–ankle rig, a bridge kind of its own (``RuntimeConfig.bridge =
"emulated_rig"``): the knee–ankle bridge's real knee code
(:class:`~exocore.bridges.cia402.joint.Cia402Joint`: python-can's SLCAN interface, canopen,
the CiA 402 drive's host side, the AMT203 driver) against an emulated CiA 402 drive with the
FHA-14C-100 on it (:class:`~exocore.emulators.cia402_drive.Cia402DriveEmulator`) behind an
emulated SLCAN adapter on a pseudo-terminal
(:class:`~exocore.emulators.slcan.SlcanAdapterEmulator`), and an emulated AMT203 reading the
drive's output angle; the MX-106 ankle on ``hardware.ankle.port`` — a real servo, or
:class:`exocore.emulators.mx106.Mx106Emulator` on a pseudo-terminal.

The rig's loop runs at 100 Hz at most (:data:`RIG_PERIOD`): the emulated adapter and drive
are Python threads behind a pty. They run in threads of their own in the loop process, started
when the loop opens the knee and stopped when it closes it (the bridge is built in the loop process;
the AMT203 is an in-process SPI model, so the drive's joint angle must be at hand). The knee's
``interface`` and ``channel`` are the emulated adapter's; the rest of ``hardware.knee`` (bit
rate, node-IDs, heartbeat watchdog, signs, safety factor) is used as on hardware.

Why its own kind: the hardware bridge (``bridge = "knee_ankle"``) must never run an emulated
joint because of a default, and a hardware module must not import emulator code; the rig is
assembled here, above both.
"""

from __future__ import annotations

import logging
import math
import uuid
from dataclasses import replace

import can

from exocore.bridges.amt203 import Amt203
from exocore.bridges.base import ActuatorBridge
from exocore.bridges.cia402.joint import Cia402Joint, Cia402JointConfig, open_can_bus
from exocore.bridges.knee_ankle import KneeAnkleHardwareConfig, knee_ankle_bridge
from exocore.clock import Clock
from exocore.emulators.amt203 import Amt203Emulator
from exocore.emulators.cia402_drive import Cia402DriveEmulator, LoadParams
from exocore.emulators.slcan import SlcanAdapterEmulator

log = logging.getLogger(__name__)

#: [s] the rig's knee period at the shortest: a Python SLCAN adapter and drive on a pty take
#: about 2 ms a period (p50; a real adapter and drive: the bus's 0.45 ms plus USB latency),
#: so the rig runs the loop at 100 Hz at most, whatever the configured rates allow
RIG_PERIOD = 0.01
#: [periods] TPDOs late in a row before a timeout (hardware: 3): a loaded test machine
#: stalls the emulators' threads for tens of milliseconds now and then
RIG_MAX_MISSED = 10

#: the emulated knee's link: a light shank, seated (model knee angle −90° hangs: the ACL
#: routine's start), with about the gravity torque of a small patient's shank and foot
RIG_LOAD = LoadParams(inertia=0.05, damping=2.0, gravity_torque=3.5, down_angle=-math.pi / 2,
                      initial_position=-math.pi / 2)


class EmulatedKneeDrive:
    """The emulated drive behind an emulated SLCAN adapter, on a virtual wire of its own."""

    def __init__(self, clock: Clock, node_id: int, load: LoadParams = RIG_LOAD) -> None:
        self._clock = clock
        self.node_id = node_id
        self.load = load
        self.adapter: SlcanAdapterEmulator | None = None
        self.drive: Cia402DriveEmulator | None = None

    def start(self) -> str:
        """Start adapter and drive; the adapter's pty path (the knee's SLCAN channel)."""
        self.stop()
        wire = f"rig-can-{uuid.uuid4()}"
        self.adapter = SlcanAdapterEmulator(wire)
        self.adapter.start()
        self.drive = Cia402DriveEmulator(can.Bus(interface="virtual", channel=wire),
                                         self._clock, node_id=self.node_id, load=self.load)
        self.drive.start()
        return self.adapter.port

    def stop(self) -> None:
        if self.drive is not None:
            self.drive.stop()
            self.drive = None
        if self.adapter is not None:
            self.adapter.stop()
            self.adapter = None

    def angle(self, t: float) -> float:
        """[rad] the drive's output angle: the emulated link encoder's shaft (``t`` unused:
        the drive integrates at its SYNCs)."""
        del t
        return self.drive.position if self.drive is not None else self.load.initial_position


class EmulatedCia402Knee(Cia402Joint):
    """The knee joint whose open starts its emulated drive and adapter, and whose close
    stops them."""

    def __init__(self, emulated: EmulatedKneeDrive, config: KneeAnkleHardwareConfig,
                 clock: Clock) -> None:
        k = config.knee
        self.emulated = emulated
        self.link_encoder = Amt203Emulator(clock, emulated.angle, spi_hz=k.encoder_config.spi_hz,
                                           keep_log=False)

        def open_bus() -> can.BusABC:
            return open_can_bus("slcan", emulated.start(), k.bitrate)

        # the emulators' threads share the loop process's GIL: an encoder read may wait out
        # a thread switch (5 ms), so the rig allows it longer than the 2 ms of real SPI
        encoder = Amt203(self.link_encoder, clock, replace(k.encoder_config, timeout=0.05))
        super().__init__("knee", open_bus, encoder,
                         clock, k.drive_config(max(config.loop_period(), RIG_PERIOD)),
                         Cia402JointConfig(motor_sign=k.motor_sign,
                                           safety_factor=k.safety_factor,
                                           max_missed=RIG_MAX_MISSED,
                                           redundancy_tolerance=k.redundancy_tolerance),
                         assume_homed=k.assume_homed, failsafe=None)

    def open(self) -> None:
        try:
            super().open()
        except Exception:
            self.emulated.stop()
            raise

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.emulated.stop()


def emulated_cia402_knee(config: KneeAnkleHardwareConfig, clock: Clock) -> EmulatedCia402Knee:
    """The rig's knee (opens nothing until the loop opens it)."""
    return EmulatedCia402Knee(EmulatedKneeDrive(clock, config.knee.node_id), config, clock)


def build_emulated_rig(config: KneeAnkleHardwareConfig, clock: Clock) -> ActuatorBridge:
    """The emulated CiA 402 knee (homed as ``config.knee.assume_homed`` says) with the MX-106
    ankle of ``config.ankle``, as one bridge. Opens nothing of the knee's yet (the loop opens
    the bridge)."""
    return knee_ankle_bridge(emulated_cia402_knee(config, clock), config, clock)
