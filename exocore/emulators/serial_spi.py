"""An emulated USB–serial SPI bridge (:mod:`exocore.bridges.serial_spi`) on a
pseudo-terminal, with an emulated SPI device behind it.

The emulator owns the master side of ``os.openpty()``; the host opens the slave path
(:attr:`SerialSpiBridgeEmulator.port`) as a serial port. Every byte the host writes is one
transfer of the device's (``device.transfer``, chip select held for that byte, as the AMT203
needs), and the byte clocked in goes back. :meth:`unplug` closes the master: the host's next
read or write fails as an unplugged adapter does.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import threading
import tty
from types import TracebackType

from exocore.bridges.base import SpiTransport

log = logging.getLogger(__name__)


class SerialSpiBridgeEmulator:
    """``device`` behind an emulated USB–serial SPI bridge (module docstring)."""

    def __init__(self, device: SpiTransport) -> None:
        self.device = device
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # a byte pipe, as a USB CDC port
        self._port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        self.transfers = 0

    @property
    def port(self) -> str:
        return self._port

    def start(self) -> SerialSpiBridgeEmulator:
        if self._closed:
            raise RuntimeError("emulator was stopped; make a new one")
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="serial-spi-emu",
                                            daemon=True)
            self._thread.start()
        return self

    def unplug(self) -> None:
        """The adapter pulled: the master side closes, the host's port fails."""
        self._close_fds()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._close_fds()

    def _close_fds(self) -> None:
        if not self._closed:
            self._closed = True
            for fd in (self._master, self._slave):
                with contextlib.suppress(OSError):
                    os.close(fd)

    def __enter__(self) -> SerialSpiBridgeEmulator:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.05)
                if not ready:
                    continue
                data = os.read(self._master, 256)
            except (OSError, ValueError):  # closed under us: unplugged or stopping
                return
            if not data:
                return
            reply = b"".join(self.device.transfer(bytes([b])) for b in data)
            self.transfers += len(data)
            try:
                os.write(self._master, reply)
            except OSError:
                return
