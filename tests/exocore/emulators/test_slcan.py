"""The emulated SLCAN adapter against python-can's own slcan interface on the pty: the open
sequence, frames both ways (standard, extended, remote), refusals, and unplugging."""

from __future__ import annotations

import contextlib
import threading
import uuid
from collections.abc import Callable, Iterator

import can
import pytest

from exocore.emulators.slcan import SlcanAdapterEmulator, encode_frame


@pytest.fixture
def adapter() -> Iterator[SlcanAdapterEmulator]:
    with SlcanAdapterEmulator(f"wire-{uuid.uuid4()}") as emulated:
        yield emulated


def _host(adapter: SlcanAdapterEmulator) -> can.BusABC:
    return can.Bus(interface="slcan", channel=adapter.port, bitrate=1_000_000,
                   sleep_after_open=0)


def _eventually(condition: Callable[[], bool], timeout: float = 1.0) -> bool:
    """Wait (real time) until the adapter's thread has done it."""
    waiter = threading.Event()
    for _ in range(int(timeout / 0.005)):
        if condition():
            return True
        waiter.wait(0.005)
    return condition()


def _recv(bus: can.BusABC, timeout: float = 1.0) -> can.Message:
    msg = bus.recv(timeout)
    assert msg is not None, "no frame arrived"
    return msg


def test_python_can_opens_the_adapter_at_1_mbit_and_closes_it(adapter: SlcanAdapterEmulator
                                                               ) -> None:
    host = _host(adapter)
    try:
        assert _eventually(lambda: adapter.commands[-2:] == ["O", "O"])
        assert adapter.bitrate == 1_000_000
        assert adapter.is_open
        assert adapter.commands[:3] == ["C", "S8", ""]
    finally:
        host.shutdown()
    assert _eventually(lambda: not adapter.is_open)
    assert adapter.commands[-1] == "C"


@pytest.mark.parametrize("msg", [
    can.Message(arbitration_id=0x601, is_extended_id=False, data=bytes([0x40, 0x41, 0x60, 0])),
    can.Message(arbitration_id=0x1ABCDE01, is_extended_id=True, data=b"\x01\x02"),
    can.Message(arbitration_id=0x181, is_extended_id=False, is_remote_frame=True, dlc=8),
    can.Message(arbitration_id=0x080, is_extended_id=False, data=b""),
], ids=["standard", "extended", "remote", "empty"])
def test_frames_cross_the_adapter_both_ways(adapter: SlcanAdapterEmulator,
                                            msg: can.Message) -> None:
    host = _host(adapter)
    wire = can.Bus(interface="virtual", channel=adapter.channel)
    try:
        host.send(msg)
        out = _recv(wire)
        wire.send(msg)
        back = _recv(host)
        for got in (out, back):
            assert got.arbitration_id == msg.arbitration_id
            assert got.is_extended_id == msg.is_extended_id
            assert got.is_remote_frame == msg.is_remote_frame
            assert got.dlc == msg.dlc
            if not msg.is_remote_frame:
                assert bytes(got.data) == bytes(msg.data)
    finally:
        host.shutdown()
        wire.shutdown()


def test_commands_wrong_in_the_present_state_get_a_bell(adapter: SlcanAdapterEmulator) -> None:
    assert adapter._command("t1232AABB") == b"\a"  # closed: nothing goes on the wire
    assert adapter._command("S6") == b"\r"
    assert adapter._command("S9") == b"\a"  # no such code in this adapter
    assert adapter._command("O") == b"\r"
    assert adapter._command("S8") == b"\a"  # bit rate only while closed
    assert adapter._command("t12") == b"\a"  # truncated frame
    assert adapter._command("t1232AABB") == b"z\r"
    assert adapter._command("V").startswith(b"V")
    assert adapter._command("?") == b"\a"


def test_encode_frame_is_what_python_can_sends() -> None:
    msg = can.Message(arbitration_id=0x17F, is_extended_id=False, data=b"\x05")
    assert encode_frame(msg) == b"t17F105\r"


def test_unplugging_the_adapter_makes_the_hosts_bus_raise(adapter: SlcanAdapterEmulator
                                                          ) -> None:
    host = _host(adapter)
    wire = can.Bus(interface="virtual", channel=adapter.channel)
    msg = can.Message(arbitration_id=0x77F, is_extended_id=False, data=b"\x05")
    try:
        host.send(msg)
        assert _recv(wire).arbitration_id == 0x77F
        adapter.unplug()
        with pytest.raises(can.CanOperationError):
            for _ in range(5):
                host.recv(0.05)
                host.send(msg)
    finally:
        wire.shutdown()
        with contextlib.suppress(can.CanError):  # closing an unplugged adapter fails too
            host.shutdown()
