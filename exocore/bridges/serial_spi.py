"""An SPI link through a USB–serial SPI bridge: a :class:`~exocore.bridges.base.SpiTransport`
for a host without an SPI controller of its own (a laptop at a test bench).

The bridge is a small microcontroller on a USB serial port that holds the encoder's chip
select for each transfer the host writes and sends back the bytes it clocked in: one byte
out, one byte back, in order. Each :meth:`SerialSpiTransport.transfer` writes its bytes and
reads as many back within ``reply_timeout``. A reply that does not come in time is a
``timeout`` (the transport then flushes what may still arrive before its next transfer, so a
late byte is never taken for the next reply); a port that fails is ``link_lost``, as the
Dynamixel bus's (:mod:`exocore.bridges.serial_port`).

A USB serial port adds its latency to every byte (about 1 ms with FTDI's low-latency timer),
which is why :class:`~exocore.bridges.amt203.Amt203` gets a longer read timeout on it than on
spidev, and why the knee declares the bridge's time per encoder read (``KneeConfig.spi_port``).
The emulated encoders of a bench in another process sit behind one on a pseudo-terminal
(:class:`exocore.emulators.serial_spi.SerialSpiBridgeEmulator`).
"""

from __future__ import annotations

from exocore.bridges.base import BridgeError
from exocore.bridges.serial_port import PySerialTransport
from exocore.validation import check_range


class SerialSpiTransport:
    """One chip select behind a USB–serial SPI bridge on ``port`` (module docstring)."""

    def __init__(self, port: str, baud: int = 1_000_000, reply_timeout: float = 0.01) -> None:
        check_range("reply_timeout", reply_timeout, 1e-4, 1.0, "s")
        self._serial = PySerialTransport(port, baud)
        self._reply_timeout = reply_timeout
        self._dirty = False  # a reply came short: what is left of it must not be read later

    def transfer(self, data: bytes) -> bytes:
        if self._dirty:
            self._serial.reset_input()
            self._dirty = False
        self._serial.write(data)
        got = self._serial.read(len(data), self._reply_timeout)
        if len(got) != len(data):
            self._dirty = True
            raise BridgeError("timeout", f"{self._serial.port}: the SPI bridge answered "
                              f"{len(got)} of {len(data)} bytes within "
                              f"{self._reply_timeout * 1e3:g} ms")
        return got

    def close(self) -> None:
        self._serial.close()
