"""The knee–ankle device's emulated bench, outside the loop's process: the hardware bridge
(``bridge = "knee_ankle"``, unchanged) drives emulated devices behind real transports, so a
signal or a SIGKILL of the loop, its watchdog or the console leaves them running, as it
leaves a real drive and servo running.

* the knee: an emulated CiA 402 drive with the FHA-14C-100
  (:class:`~exocore.emulators.cia402_drive.Cia402DriveEmulator`, the rig's seated shank as
  its load) behind an emulated SLCAN adapter on a pseudo-terminal
  (:class:`~exocore.emulators.slcan.SlcanAdapterEmulator`): ``knee.interface = "slcan"``;
* the knee's link encoder: an emulated AMT203 on the drive's output behind an emulated
  USB–serial SPI bridge on a pseudo-terminal
  (:class:`~exocore.emulators.serial_spi.SerialSpiBridgeEmulator`): ``knee.spi_port``;
* the ankle: an emulated MX-106 on a pseudo-terminal (Protocol 2.0, its bus watchdog off, so
  only the host and the drive's own watchdog can stop anything).

What the drill and the fault campaign watch is the devices' own state: the drive's CiA 402
state (out of OPERATION ENABLED is torque off) and the servo's Torque Enable.
"""

from __future__ import annotations

import math
from types import TracebackType

from exocore.bridges.cia402 import objects as o
from exocore.bridges.dynamixel import Mx106Config
from exocore.bridges.knee_ankle import KneeAnkleHardwareConfig, KneeConfig
from exocore.clock import Clock
from exocore.emulators.amt203 import Amt203Emulator
from exocore.emulators.mx106 import Mx106Emulator
from exocore.emulators.rig import EmulatedKneeDrive
from exocore.emulators.serial_spi import SerialSpiBridgeEmulator

#: [s] the drive's heartbeat watchdog on the bench: a loaded test machine's stall of the live
#: loop must not pass for a lost host (hardware: 0.1 s)
BENCH_HEARTBEAT_TIMEOUT = 0.2
#: the knee's safety factor on the bench: a Python adapter and drive behind a pty take
#: 1.5–5.5 ms a period where a real one takes 0.45 ms (docs/hardware.md)
BENCH_KNEE_SAFETY_FACTOR = 2.0


class KneeBench:
    """The bench's emulated devices (module docstring), started on entry."""

    def __init__(self, clock: Clock, node_id: int = 1) -> None:
        self._clock = clock
        self.knee = EmulatedKneeDrive(clock, node_id)
        self.encoder = Amt203Emulator(clock, self.knee.angle, keep_log=False)
        self.spi = SerialSpiBridgeEmulator(self.encoder)
        self.ankle = Mx106Emulator(2, clock)
        self.adapter_port = ""

    def __enter__(self) -> KneeBench:
        try:
            self.adapter_port = self.knee.start()
            self.spi.start()
            self.ankle.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def stop(self) -> None:
        self.knee.stop()
        self.spi.stop()
        self.ankle.stop()

    def hardware(self) -> KneeAnkleHardwareConfig:
        """The hardware bridge's configuration for this bench (ankle at 35°)."""
        ankle = Mx106Config(port=self.ankle.port, protocol=2, bus_watchdog=0.0,
                            zero_offset=self.ankle.params.initial_position
                            - math.radians(35.0), safety_factor=5.0, reply_timeout=0.05)
        knee = KneeConfig(interface="slcan", channel=self.adapter_port,
                          node_id=self.knee.node_id, spi_port=self.spi.port,
                          heartbeat_timeout=BENCH_HEARTBEAT_TIMEOUT,
                          safety_factor=BENCH_KNEE_SAFETY_FACTOR)
        return KneeAnkleHardwareConfig(knee=knee, ankle=ankle)

    @property
    def drive_enabled(self) -> bool:
        """The drive applies torque: OPERATION ENABLED."""
        drive = self.knee.drive
        return drive is not None and drive.state == o.OPERATION_ENABLED

    @property
    def drive_state(self) -> str:
        drive = self.knee.drive
        return "stopped" if drive is None else drive.state

    @property
    def servo_enabled(self) -> bool:
        return self.ankle.torque_enabled
