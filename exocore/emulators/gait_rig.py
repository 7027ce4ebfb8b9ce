"""The emulated hip–knee gait exoskeleton, a bridge kind of its own (``RuntimeConfig.bridge =
"emulated_gait_rig"``): the gait bridge's real code (:mod:`exocore.bridges.gait_hip_knee`:
the shared CANopen bus, the CiA 402 drives' host side, the AMT20 driver, the spring's torque)
against emulated CiA 402 drives (:class:`~exocore.emulators.cia402_drive.Cia402DriveEmulator`,
one per joint, on one bus) and emulated AMT20 encoders
(:class:`~exocore.emulators.amt203.Amt203Emulator`, two per joint), all in the loop process.

The legs are the session's own model: each leg's hip and knee drives turn the motor side of
paper 001's series elastic joints, integrated from the drives' applied torques
(:class:`GaitLegPlant`, the two-link leg with its springs, ``exocore.models.sea``); the motor
encoders and the drives' 0x6064 read the motor angles θ, the link encoders the link angles q.
The leg starts at rest where the session starts it, the springs unloaded: on a gait rig the
leg hangs in its harness, the motors holding nothing until the session's torque comes on.

The bus. Four drives and a Python SLCAN adapter on a pseudo-terminal take longer a period
than the springs allow (the knee rig's one drive already takes 1.5–5.5 ms there), so the rig's
bus is an in-process wire (:mod:`exocore.emulators.can_wire`) that hands each frame the host
sends to the drives in the sender's thread: the host side is python-can's and canopen's as on
hardware, the frames are the same frames; the SLCAN transport itself is exercised by the knee
rig. Why its own kind: the hardware bridge must never run an emulated
joint because of a default, and a hardware module imports no emulator.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
from collections.abc import Callable

import can
import numpy as np

from exocore.bridges.base import ActuatorBridge, SpiTransport
from exocore.bridges.gait_hip_knee import (
    GAIT_JOINTS,
    EncoderConfig,
    GaitHipKneeHardwareConfig,
    gait_leg_bridges,
)
from exocore.bridges.simulated_kernel import stepper_for
from exocore.clock import Clock
from exocore.emulators.amt203 import Amt203Emulator
from exocore.emulators.can_wire import CanWire
from exocore.emulators.cia402_drive import Cia402DriveEmulator, LoadParams
from exocore.models.joint_effects import U_ACTUATOR, U_INPUT, U_JOINT
from exocore.models.sea import MOTOR_OFFSET

log = logging.getLogger(__name__)

#: [s] the rig's period at the shortest, by the legs it runs: its Python drives answer a
#: SYNC in a few milliseconds (four drives' TPDOs: p50 2.9 ms, p99 4.0 ms on a quiet
#: machine) in the loop's own process, where hardware's bus time is 1.4 ms; the reply
#: window is half the period
GAIT_RIG_PERIODS = {1: 0.004, 2: 0.006}
#: [s] the plant's integration step
PLANT_STEP = 5e-4
#: [s] one encoder read's time-out on the rig (hardware: 2 ms): a read may wait for the
#: interpreter behind the emulated drives' threads
RIG_ENCODER_TIMEOUT = 0.05
#: [s] the interpreter's thread switch interval while the rig runs (Python's default: 5 ms).
#: The emulated drives are threads of the loop's process; the loop's thread waits for the
#: interpreter at most this long behind them, instead of a whole default interval, which
#: is most of a period here.
RIG_SWITCH_INTERVAL = 5e-4

PlantDeriv = Callable[[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray], None]


class GaitLegPlant:
    """One leg of the rig: the session's series elastic two-link model ``deriv(t, x, u, p,
    dx)`` (state [q1, q2, q̇1, q̇2, θ1, θ2, θ̇1, θ̇2]; the motors' torques in u's actuator and
    joint slots, no disturbance: ``exocore.models.joint_effects``), stepped with RK4 once a
    SYNC over the SYNC's period, the torques held."""

    def __init__(self, deriv: PlantDeriv, params: np.ndarray, x0: np.ndarray) -> None:
        self._step = stepper_for(deriv)  # the simulator's compiled RK4 of this plant
        self._p = np.ascontiguousarray(params, dtype=np.float64)
        self.x = np.array(x0, dtype=np.float64)
        self._work = np.zeros((5, self.x.size))
        self._u = np.zeros(U_INPUT)
        # compiled here, before the session, not in a drive's thread at the first SYNC
        self._step(0.0, 0.0, self.x.copy(), self._u, self._u, self._u, self._p, self._work)
        self._lock = threading.Lock()
        self._synced = 0
        self._torque: list[Callable[[], float]] = [lambda: 0.0, lambda: 0.0]
        self.t = 0.0

    def attach(self, joint: int, torque: Callable[[], float]) -> None:
        """The drive turning joint ``joint``: ``torque()`` [N·m] is what it applies now."""
        self._torque[joint] = torque

    def advance(self, sync: int, dt: float) -> None:
        """Integrate over the ``sync``-th SYNC period ``dt`` [s] (once, whichever drive
        asks first: both drives see every SYNC), with the torques the drives apply."""
        with self._lock:
            if sync <= self._synced:
                return
            self._synced = sync
            u = self._u
            u[U_ACTUATOR], u[U_ACTUATOR + 1] = self._torque[0](), self._torque[1]()
            u[U_JOINT:U_JOINT + 2] = u[U_ACTUATOR:U_ACTUATOR + 2]
            steps = max(1, math.ceil(dt / PLANT_STEP - 1e-9))
            h = dt / steps
            for _ in range(steps):
                self._step(self.t, h, self.x, u, u, u, self._p, self._work)
                self.t += h

    def link(self, joint: int) -> float:
        return float(self.x[joint])

    def motor(self, joint: int) -> float:
        return float(self.x[MOTOR_OFFSET + joint])

    def motor_speed(self, joint: int) -> float:
        return float(self.x[MOTOR_OFFSET + 2 + joint])


class SeaDriveEmulator(Cia402DriveEmulator):
    """The emulated drive whose output is the motor side of ``plant``'s joint ``joint``."""

    def __init__(self, bus: can.BusABC, clock: Clock, node_id: int, plant: GaitLegPlant,
                 joint: int) -> None:
        super().__init__(bus, clock, node_id=node_id,
                         load=LoadParams(initial_position=plant.motor(joint)))
        self.plant = plant
        self.joint = joint
        self._syncs = 0
        # lock-free: the other drive's thread reads it while integrating (a float read)
        plant.attach(joint, lambda: self._output_torque(self._applied))

    def _integrate(self, dt: float) -> None:
        self._syncs += 1
        self.plant.advance(self._syncs, dt)
        self._theta = self.plant.motor(self.joint)
        self._omega = self.plant.motor_speed(self.joint)


class EmulatedGaitRig:
    """The rig's drives and encoders, started when the loop opens the first joint."""

    def __init__(self, clock: Clock, config: GaitHipKneeHardwareConfig,
                 legs: tuple[str, ...], plants: tuple[GaitLegPlant, ...]) -> None:
        self._clock = clock
        self.config = config
        self.legs = legs
        self.plants = dict(zip(legs, plants, strict=True))
        self.drives: dict[tuple[str, str], SeaDriveEmulator] = {}
        self.encoders: dict[tuple[int, int], Amt203Emulator] = {}
        self._poll_stop = threading.Event()
        self._poller: threading.Thread | None = None
        self._switch_interval: float | None = None  # [s] the interpreter's, while the rig runs
        for leg in legs:
            plant = self.plants[leg]
            for i, name in enumerate(GAIT_JOINTS):
                j = config.joint(leg, name)
                # the host's driver times the byte gaps; the emulator adds no byte time
                self.encoders[_where(j.motor_encoder)] = Amt203Emulator(
                    clock, _shaft(plant.motor, i, j.motor_encoder), model_byte_time=False,
                    keep_log=False)
                self.encoders[_where(j.link_encoder)] = Amt203Emulator(
                    clock, _shaft(plant.link, i, j.link_encoder), model_byte_time=False,
                    keep_log=False)

    def open_bus(self) -> can.BusABC:
        """Start the drives (booting) and return the host's end of the bus."""
        self.stop()
        wire = CanWire(self._clock)
        host = wire.host_bus()
        for leg in self.legs:
            for i, name in enumerate(GAIT_JOINTS):
                end = wire.device_bus()
                drive = SeaDriveEmulator(end, self._clock, self.config.joint(leg, name).node_id,
                                         self.plants[leg], i)
                end.bind(drive.notify)
                drive.start(poll_interval=None)
                self.drives[(leg, name)] = drive
        self._poll_stop.clear()
        self._poller = threading.Thread(target=self._poll, name="gait-rig-poll", daemon=True)
        self._poller.start()
        if self._switch_interval is None:
            self._switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(RIG_SWITCH_INTERVAL)
        return host

    def _poll(self) -> None:
        # one thread for every drive's clock-driven services (boot, heartbeats)
        while not self._poll_stop.wait(0.002):
            for drive in list(self.drives.values()):
                try:
                    drive.poll()
                except can.CanError as e:
                    log.warning("gait rig: drive %d: %s", drive.node_id, e)

    def stop(self) -> None:
        self._poll_stop.set()
        if self._poller is not None:
            self._poller.join(timeout=2.0)
            self._poller = None
        for drive in self.drives.values():
            drive.stop()
        self.drives = {}
        if self._switch_interval is not None:
            sys.setswitchinterval(self._switch_interval)
            self._switch_interval = None

    def spi(self, enc: EncoderConfig) -> SpiTransport:
        return self.encoders[_where(enc)]

    def encoder(self, leg: str, joint: str, side: str) -> Amt203Emulator:
        """The emulated AMT20 on ``leg``'s ``joint`` (``side``: "motor" or "link")."""
        j = self.config.joint(leg, joint)
        return self.encoders[_where(j.motor_encoder if side == "motor" else j.link_encoder)]


def _where(enc: EncoderConfig) -> tuple[int, int]:
    return (enc.spi_bus, enc.spi_device)


def _shaft(angle: Callable[[int], float], joint: int, enc: EncoderConfig
           ) -> Callable[[float], float]:
    """The encoder shaft's angle for a model angle: the inverse of the encoder's mounting
    (model = sign · shaft + offset)."""
    def shaft(t: float) -> float:
        del t  # the plant advances at the SYNCs
        return enc.sign * (angle(joint) - enc.offset)
    return shaft


class _RigBridge(ActuatorBridge):
    """A leg of the rig: the last leg to close stops the emulated drives."""

    def __init__(self, bridge: ActuatorBridge, rig: EmulatedGaitRig, open_legs: set[str],
                 leg: str) -> None:
        super().__init__(bridge.joints)
        self.rig, self._open_legs, self._leg = rig, open_legs, leg

    def open(self) -> None:
        self._open_legs.add(self._leg)
        try:
            super().open()
        except Exception:
            self.close()
            raise

    def close(self) -> None:
        try:
            super().close()
        finally:
            self._open_legs.discard(self._leg)
            if not self._open_legs:
                self.rig.stop()


def build_emulated_gait_rig(config: GaitHipKneeHardwareConfig, legs: tuple[str, ...],
                            plants: tuple[GaitLegPlant, ...], stiffness: tuple[float, float],
                            torque_limits: tuple[float, float], clock: Clock
                            ) -> tuple[ActuatorBridge, ...]:
    """One bridge per leg of ``legs`` on the emulated rig (nothing starts until the loop
    opens the first joint), at the configured rate or :data:`GAIT_RIG_PERIODS`', whichever
    is slower."""
    rig = EmulatedGaitRig(clock, config, legs, plants)
    period = max(config.loop_period(legs), GAIT_RIG_PERIODS[len(legs)])
    bridges = gait_leg_bridges(config, legs, stiffness, torque_limits, clock, rig.open_bus,
                               rig.spi, period=period, encoder_timeout=RIG_ENCODER_TIMEOUT)
    open_legs: set[str] = set()
    return tuple(_RigBridge(b, rig, open_legs, leg) for b, leg in zip(bridges, legs,
                                                                      strict=True))
