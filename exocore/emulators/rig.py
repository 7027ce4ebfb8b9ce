"""The emulated knee–ankle rig, a bridge kind of its own (``RuntimeConfig.bridge =
"emulated_rig"``): the knee–ankle bridge's real protocol code with the knee emulated in the
loop process (an emulated AMT203 encoder, motor amplifier and 1-DOF link, see
:func:`exocore.emulators.amt203.emulated_knee`) and the MX-106 ankle on
``hardware.ankle.port`` — a real servo, or :class:`exocore.emulators.mx106.Mx106Emulator` on a
pseudo-terminal.

Why its own kind: the hardware bridge (``bridge = "knee_ankle"``) must never run an emulated
joint because of a default, and a hardware module must not import emulator code; the rig is
assembled here, above both, from the bridge's :func:`~exocore.bridges.knee_ankle.
knee_ankle_bridge` and the emulated knee.
"""

from __future__ import annotations

from exocore.bridges.base import ActuatorBridge
from exocore.bridges.knee_ankle import KneeAnkleHardwareConfig, knee_ankle_bridge
from exocore.clock import Clock
from exocore.emulators.amt203 import emulated_knee


def build_emulated_rig(config: KneeAnkleHardwareConfig, clock: Clock) -> ActuatorBridge:
    """The emulated knee (homed as ``config.knee.assume_homed`` says) with the MX-106 ankle
    of ``config.ankle``, as one bridge. Opens nothing yet (the loop opens the bridge)."""
    return knee_ankle_bridge(emulated_knee(clock, config.knee.assume_homed), config, clock)
