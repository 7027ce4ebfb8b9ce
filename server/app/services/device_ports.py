"""Which ports each hardware bridge opens by default, whether they are there, and the
bridge's state: what the new-session screen shows beside each device.

The ports are the bridges' default configuration (a session's ``hardware`` /
``gait_hardware`` may name others): the knee–ankle device's CAN interface (``can0``: a Linux
network interface) and its MX-106 serial port, and the gait exoskeleton's CAN interface and
its eight encoders' spidev nodes. A port is *present* when the operating system has it (the
network interface under ``/sys/class/net``, the device node under ``/dev``). A bridge's state:

* ``in use``: a running session drives it (a device drives one session at a time);
* ``ready``: every port it opens is present;
* ``not connected``: one is missing (named in its ``ports``);
* an emulated rig is ``ready`` without ports of its own, but the knee–ankle rig still drives
  the MX-106 on ``hardware.ankle.port``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from exocore.bridges.dynamixel import Mx106Config
from exocore.bridges.gait_hip_knee import GAIT_JOINTS, GAIT_LEGS, GaitHipKneeHardwareConfig
from exocore.bridges.knee_ankle import KneeConfig


def _can(role: str, interface: str, channel: str, root: Path) -> dict[str, Any]:
    present = ((root / "sys/class/net" / channel).exists() if interface == "socketcan"
               else os.path.exists(channel))
    return {"role": role, "kind": f"CAN ({interface})", "port": channel, "present": present}


def _node(role: str, kind: str, path: str, root: Path) -> dict[str, Any]:
    return {"role": role, "kind": kind, "port": path,
            "present": (root / path.lstrip("/")).exists()}


def bridge_ports(bridge: str, root: Path = Path("/")) -> list[dict[str, Any]]:
    """The ports ``bridge`` opens with its default configuration (``root``: the file
    system's, for tests)."""
    knee, ankle, gait = KneeConfig(), Mx106Config(), GaitHipKneeHardwareConfig()
    servo = _node("ankle", "MX-106 serial", ankle.port, root)
    if bridge == "knee_ankle":
        link = (_node("knee link encoder", "USB–serial SPI", knee.spi_port, root)
                if knee.spi_port else
                _node("knee link encoder", "AMT203 spidev",
                      f"/dev/spidev{knee.spi_bus}.{knee.spi_device}", root))
        return [_can("knee drive", knee.interface, knee.channel, root), link, servo]
    if bridge == "emulated_rig":
        return [servo]
    if bridge == "gait_hip_knee":
        out = [_can("drives", gait.interface, gait.channel, root)]
        for leg in GAIT_LEGS:
            for joint in GAIT_JOINTS:
                j = gait.joint(leg, joint)
                for side, enc in (("motor", j.motor_encoder), ("link", j.link_encoder)):
                    out.append(_node(f"{leg} {joint} {side} encoder", "AMT20 spidev",
                                     f"/dev/spidev{enc.spi_bus}.{enc.spi_device}", root))
        return out
    return []


def bridge_state(bridge: str, ports: list[dict[str, Any]], in_use: set[str]) -> str:
    """``bridge``'s state (module docstring); ``in_use``: the running sessions' bridges.
    The simulator runs any number of sessions: always ready."""
    if bridge == "simulator":
        return "ready"
    if bridge in in_use:
        return "in use"
    return "ready" if all(p["present"] for p in ports) else "not connected"
