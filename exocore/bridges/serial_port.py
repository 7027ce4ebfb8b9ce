"""A :class:`~exocore.bridges.base.SerialTransport` on pyserial (RS-485 / TTL Dynamixel buses).

The port is opened raw, 8N1, non-blocking by default; :meth:`PySerialTransport.read` sets the
pyserial *total* read timeout (pyserial returns as soon as ``n`` bytes are in, or with what it
has when the timeout passes), so a reply is read with one call and no busy loop. The timeout is
only reconfigured when it changes, because every change costs a ``tcsetattr``.

On Linux the USB–serial adapters used for Dynamixel (U2D2, USB2Dynamixel: FTDI chips) hold
received bytes for their *latency timer* (16 ms by default) before passing them on, which would
cap a request–reply bus at a few tens of Hz; the port is switched to low-latency mode when the
driver supports it (``ASYNC_LOW_LATENCY``, i.e. a 1 ms timer). A pseudo-terminal (the emulator)
does not, and that is not an error.

Every error of the port is turned into ``BridgeError('link_lost')``: to the control loop an
unplugged adapter and a dead port are the same event. Not only pyserial's: an unplugged USB
adapter (or a pseudo-terminal whose other side closed) makes ``reset_input_buffer`` raise
``termios.error`` from ``tcflush``, which is neither an ``OSError`` nor a
``SerialException``; so each method catches every ``Exception``.
"""

from __future__ import annotations

import logging

import serial

from exocore.bridges.base import BridgeError, exception_text

log = logging.getLogger(__name__)


class PySerialTransport:
    """A serial port as a byte stream with per-read timeouts."""

    def __init__(self, port: str, baud: int, *, low_latency: bool = True,
                 write_timeout: float = 0.5) -> None:
        self.port = port
        self.baud = int(baud)
        try:
            self._ser = serial.Serial(
                port=port, baudrate=self.baud, bytesize=serial.EIGHTBITS,
                parity=serial.PARITY_NONE, stopbits=serial.STOPBITS_ONE,
                timeout=0.0, write_timeout=write_timeout,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise BridgeError("link_lost", f"cannot open serial port {port}: {exc}") from exc
        self._timeout = 0.0  # [s] the pyserial read timeout currently configured
        if low_latency:
            try:
                self._ser.set_low_latency_mode(True)
            except (AttributeError, ValueError, OSError) as exc:
                # ptys and non-FTDI drivers have no latency timer; nothing to switch
                log.debug("%s: no low-latency mode (%s)", port, exc)

    @property
    def is_open(self) -> bool:
        return bool(self._ser.is_open)

    def write(self, data: bytes) -> None:
        try:
            written = self._ser.write(data)
        except Exception as exc:  # termios.error, SerialException, OSError, …
            raise BridgeError("link_lost",
                              f"{self.port}: write failed: {exception_text(exc)}") from exc
        if written is not None and written != len(data):
            raise BridgeError("link_lost",
                              f"{self.port}: wrote {written} of {len(data)} bytes")

    def read(self, n: int, timeout: float) -> bytes:
        """Up to ``n`` bytes; returns early with fewer when ``timeout`` [s] passes."""
        t = max(0.0, float(timeout))
        try:
            if t != self._timeout:
                self._ser.timeout = t
                self._timeout = t
            return bytes(self._ser.read(n))
        except Exception as exc:  # termios.error, SerialException, OSError, …
            raise BridgeError("link_lost",
                              f"{self.port}: read failed: {exception_text(exc)}") from exc

    def reset_input(self) -> None:
        try:
            self._ser.reset_input_buffer()
        except Exception as exc:  # termios.error from tcflush on an unplugged adapter
            raise BridgeError("link_lost",
                              f"{self.port}: flush failed: {exception_text(exc)}") from exc

    def close(self) -> None:
        try:
            self._ser.close()
        except Exception as exc:  # closing a dead port: nothing to do
            log.debug("%s: close failed: %s", self.port, exc)
