"""An in-process CAN wire for emulated devices that live in the host's own process.

python-can's ``virtual`` interface gives every bus on a channel its own receive queue, so an
emulated device answers from a thread of its own: on the gait rig, four drives' threads (and
canopen's receive thread in each) woke for every frame of a period and queued behind the
interpreter's lock, and a SYNC's eight TPDOs took 2.6 ms (p50) to reach the host, where a
real bus takes 1.4 ms. On this wire a frame the host sends is handed to every device's
canopen network at once, in the sender's thread (``network.notify``, what canopen's own
receive thread would call), and what the devices send is queued for the host's next
``recv``. So a drive's reply to a SYNC is computed inside the host's ``send`` and waits in
the queue when the host collects: no thread switch on the period's path.

What the host's code sees is unchanged: a ``can.BusABC`` whose frames come and go in order,
timestamped on the wire's clock. The devices' clock-driven work (boot, heartbeats) still runs
from their own poll thread and queues for the host the same way. A device's frames also reach
the other devices, as on a real bus.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Any

import can

from exocore.clock import Clock

Deliver = Callable[[int, bytearray, float], None]  # canopen's Network.notify


class CanWire:
    """One wire: a host bus (:meth:`host_bus`) and any number of device buses
    (:meth:`device_bus`), each bound to its device's ``notify``."""

    def __init__(self, clock: Clock) -> None:
        self._clock = clock
        self._to_host: deque[can.Message] = deque()
        self._ready = threading.Condition()
        self._devices: list[_DeviceBus] = []
        self._lock = threading.Lock()

    def host_bus(self) -> can.BusABC:
        return _HostBus(self)

    def device_bus(self) -> _DeviceBus:
        bus = _DeviceBus(self)
        with self._lock:
            self._devices.append(bus)
        return bus

    def _stamp(self, msg: can.Message) -> can.Message:
        return can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                           is_extended_id=msg.is_extended_id,
                           is_remote_frame=msg.is_remote_frame, timestamp=self._clock.now())

    def _to_devices(self, msg: can.Message, sender: _DeviceBus | None) -> None:
        with self._lock:
            devices = [d for d in self._devices if d is not sender]
        for d in devices:
            d.deliver(msg)

    def _host_sent(self, msg: can.Message) -> None:
        self._to_devices(self._stamp(msg), None)

    def _device_sent(self, msg: can.Message, sender: _DeviceBus) -> None:
        frame = self._stamp(msg)
        with self._ready:
            self._to_host.append(frame)
            self._ready.notify_all()
        self._to_devices(frame, sender)

    def _host_recv(self, timeout: float | None) -> can.Message | None:
        with self._ready:
            if not self._to_host:
                self._ready.wait(timeout)
            return self._to_host.popleft() if self._to_host else None

    def _detach(self, bus: _DeviceBus) -> None:
        with self._lock:
            if bus in self._devices:
                self._devices.remove(bus)


class _HostBus(can.BusABC):
    def __init__(self, wire: CanWire, **kwargs: Any) -> None:
        self._wire = wire
        self._closed = False
        super().__init__(channel="can-wire", **kwargs)
        self.channel_info = "in-process CAN wire (host)"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._closed:
            raise can.CanOperationError("the host's end of the wire is shut")
        self._wire._host_sent(msg)

    def shutdown(self) -> None:
        self._closed = True
        super().shutdown()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self._wire._host_recv(timeout), False


class _DeviceBus(can.BusABC):
    """A device's end: frames from the wire go straight to its ``notify`` (:meth:`bind`);
    its own receive (canopen's thread) only waits, and ends at shutdown."""

    def __init__(self, wire: CanWire, **kwargs: Any) -> None:
        self._wire = wire
        self._deliver: Deliver | None = None
        self._closed = threading.Event()
        super().__init__(channel="can-wire", **kwargs)
        self.channel_info = "in-process CAN wire (device)"

    def bind(self, deliver: Deliver) -> None:
        self._deliver = deliver

    def deliver(self, msg: can.Message) -> None:
        if self._deliver is not None and not self._closed.is_set() \
                and not msg.is_remote_frame:
            self._deliver(msg.arbitration_id, bytearray(msg.data), msg.timestamp)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._closed.is_set():
            raise can.CanOperationError("the device's end of the wire is shut")
        self._wire._device_sent(msg, self)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._closed.wait(timeout)
        return None, False

    def shutdown(self) -> None:
        self._closed.set()
        self._wire._detach(self)
        super().shutdown()
