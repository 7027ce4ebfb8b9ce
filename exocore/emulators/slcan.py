"""An emulated SLCAN (Lawicel) USB–CAN adapter on a pseudo-terminal.

The emulator owns the *master* side of ``os.openpty()``; the host opens the slave path
:attr:`SlcanAdapterEmulator.port` with python-can's ``slcan`` interface (pass
``sleep_after_open=0``: its default waits 2 s for a real adapter to boot). The "wire" is a
python-can ``virtual`` channel in the emulator's process, where the emulated drives
(:class:`exocore.emulators.cia402_drive.Cia402DriveEmulator`) sit on their own buses.

The Lawicel subset python-can's ``slcanBus`` uses, each command ended by ``\\r``:
``O`` open, ``L`` open listen-only, ``C`` close, ``Sn`` bit rate (n = 0–8), ``sxxyy`` bit-timing
registers, ``V`` / ``N`` version / serial number, ``Z``/``F`` timestamps / status flags
(acknowledged); ``tIIIL<data>`` / ``TIIIIIIIIL<data>`` / ``rIIIL`` / ``RIIIIIIIIL`` send a frame
while open (reply ``z\\r`` / ``Z\\r``). A command that is wrong in the present state (send
while closed, bit rate while open) or unknown gets ``\\a`` (BEL). Frames from the wire are
written as ``tIIIL<data>\\r`` (``T…`` extended, ``r``/``R`` remote) while open. The pty is
``tty.setraw`` like a USB serial port (no echo, no line editing).

:meth:`unplug` closes the master side, as pulling the adapter's USB cable does: the host's
next read or write fails (pyserial's error, which python-can raises as
``can.CanOperationError``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import threading
import tty
from types import TracebackType

import can

log = logging.getLogger(__name__)

_OK = b"\r"
_BELL = b"\a"
_BITRATES = {"0": 10_000, "1": 20_000, "2": 50_000, "3": 100_000, "4": 125_000,
             "5": 250_000, "6": 500_000, "7": 750_000, "8": 1_000_000}


class SlcanAdapterEmulator:
    """One emulated adapter bridging a pty to the virtual CAN channel ``channel``."""

    def __init__(self, channel: str, version: str = "V1013", serial_number: str = "NEXO1") -> None:
        self.channel = channel
        self._version = version
        self._serial = serial_number
        self._wire = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # a byte pipe like a UART
        self._port = os.ttyname(self._slave)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._open = False
        self._listen_only = False
        self.bitrate: int | None = None
        self.unplugged = False
        self.commands: list[str] = []  # every command line received (for tests)
        self.frames_to_wire = 0
        self.frames_from_wire = 0

    @property
    def port(self) -> str:
        """The pty slave path to open as the adapter's serial port."""
        return self._port

    @property
    def is_open(self) -> bool:
        return self._open

    # ------------------------------------------------------------------ life cycle

    def start(self) -> None:
        for target, name in ((self._serve_host, "slcan-host"), (self._serve_wire, "slcan-wire")):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)

    def stop(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads = []
        self._close_master()
        with contextlib.suppress(OSError):
            os.close(self._slave)
        self._wire.shutdown()

    def __enter__(self) -> SlcanAdapterEmulator:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def unplug(self) -> None:
        """Pull the cable: close the master side; the host's next read or write fails."""
        self.unplugged = True
        self._close_master()

    def _close_master(self) -> None:
        with self._lock:
            if self._master >= 0:
                with contextlib.suppress(OSError):
                    os.close(self._master)
                self._master = -1

    # ------------------------------------------------------------------ host side

    def _write(self, data: bytes) -> None:
        with self._lock:
            if self._master < 0:
                return
            view = memoryview(data)
            while view:
                try:
                    n = os.write(self._master, view)
                except OSError:
                    return
                view = view[n:]

    def _serve_host(self) -> None:
        buffer = bytearray()
        while not self._stop.is_set() and not self.unplugged:
            fd = self._master
            if fd < 0:
                return
            try:
                ready, _, _ = select.select([fd], [], [], 0.05)
                if not ready:
                    continue
                chunk = os.read(fd, 4096)
            except (OSError, ValueError):
                return  # unplugged
            if not chunk:
                continue
            buffer.extend(chunk)
            while b"\r" in buffer:
                line, _, rest = bytes(buffer).partition(b"\r")
                buffer = bytearray(rest)
                self._write(self._command(line.decode("ascii", errors="replace")))

    def _command(self, line: str) -> bytes:
        """The reply to one command line (without its ``\\r``)."""
        self.commands.append(line)
        if not line:
            return _OK  # an empty line (python-can's empty data-bitrate code) is harmless
        head = line[0]
        if head in "tTrR":
            return self._send_frame(line)
        if head in "OL":
            if self._open:
                return _BELL
            self._open, self._listen_only = True, head == "L"
            return _OK
        if head == "C":
            self._open = False
            return _OK
        if head == "S":
            if self._open or line[1:] not in _BITRATES:
                return _BELL
            self.bitrate = _BITRATES[line[1:]]
            return _OK
        if head == "s":
            return _BELL if self._open or len(line) != 5 else _OK
        if head == "V":
            return self._version.encode() + _OK
        if head == "N":
            return self._serial.encode() + _OK
        if head in "ZF":
            return (b"F00" + _OK) if head == "F" else _OK
        return _BELL

    def _send_frame(self, line: str) -> bytes:
        if not self._open or self._listen_only:
            return _BELL
        extended = line[0] in "TR"
        remote = line[0] in "rR"
        width = 8 if extended else 3
        try:
            can_id = int(line[1:1 + width], 16)
            dlc = int(line[1 + width])
            data = b"" if remote else bytes.fromhex(line[2 + width:2 + width + 2 * dlc])
        except (ValueError, IndexError):
            return _BELL
        if dlc > 8 or (not remote and len(data) != dlc):
            return _BELL
        msg = can.Message(arbitration_id=can_id, is_extended_id=extended,
                          is_remote_frame=remote, dlc=dlc, data=data)
        try:
            self._wire.send(msg)
        except can.CanError as e:
            log.warning("slcan adapter: frame not sent to the wire: %s", e)
            return _BELL
        self.frames_to_wire += 1
        return b"Z\r" if extended else b"z\r"

    # ------------------------------------------------------------------ wire side

    def _serve_wire(self) -> None:
        while not self._stop.is_set() and not self.unplugged:
            msg = self._wire.recv(timeout=0.05)
            if msg is None or not self._open or msg.is_error_frame:
                continue
            self.frames_from_wire += 1
            self._write(encode_frame(msg))


def encode_frame(msg: can.Message) -> bytes:
    """A received frame as an SLCAN adapter reports it (``t``/``T``/``r``/``R`` … ``\\r``)."""
    if msg.is_extended_id:
        head = f"{'R' if msg.is_remote_frame else 'T'}{msg.arbitration_id:08X}{msg.dlc:d}"
    else:
        head = f"{'r' if msg.is_remote_frame else 't'}{msg.arbitration_id:03X}{msg.dlc:d}"
    body = "" if msg.is_remote_frame else bytes(msg.data).hex().upper()
    return (head + body).encode("ascii") + _OK
