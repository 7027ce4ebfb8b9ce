"""The AMT203 driver through a USB–serial SPI bridge: the host's transport over a real
pseudo-terminal against the emulated bridge with an emulated AMT203 behind it."""

from __future__ import annotations

import math
import os

import pytest

from exocore.bridges.amt203 import Amt203
from exocore.bridges.base import BridgeError
from exocore.bridges.knee_ankle import SERIAL_SPI_READ_TIMEOUT, KneeConfig
from exocore.bridges.serial_spi import SerialSpiTransport
from exocore.clock import MonotonicClock
from exocore.emulators.amt203 import Amt203Emulator
from exocore.emulators.serial_spi import SerialSpiBridgeEmulator


def test_the_encoder_reads_through_the_serial_bridge() -> None:
    clock = MonotonicClock()
    shaft = [0.7]
    encoder = Amt203Emulator(clock, lambda t: shaft[0], keep_log=False)
    with SerialSpiBridgeEmulator(encoder) as bridge:
        spi = SerialSpiTransport(bridge.port, reply_timeout=SERIAL_SPI_READ_TIMEOUT)
        try:
            driver = Amt203(spi, clock, KneeConfig(spi_port=bridge.port).encoder_config)
            driver.check_link()
            for angle in (0.7, -1.2, 3.0):
                shaft[0] = angle
                assert driver.read_position() == pytest.approx(angle, abs=2 * math.pi / 4096)
            assert bridge.transfers >= 15  # every byte went through the pty
        finally:
            spi.close()


def test_a_bridge_that_does_not_answer_is_a_timeout_and_a_pulled_one_is_a_lost_link() -> None:
    master, slave = os.openpty()  # a port nobody answers on
    try:
        spi = SerialSpiTransport(os.ttyname(slave), reply_timeout=0.01)
        with pytest.raises(BridgeError) as err:
            spi.transfer(b"\x10")
        assert err.value.code == "timeout" and "0 of 1 bytes" in str(err.value)
        os.close(master)
        master = -1
        with pytest.raises(BridgeError) as err:
            spi.transfer(b"\x10")
        assert err.value.code == "link_lost"
        spi.close()
    finally:
        if master >= 0:
            os.close(master)
        os.close(slave)


def test_the_knee_behind_a_serial_bridge_declares_the_usb_latency_in_its_rate() -> None:
    spidev = KneeConfig()
    serial_bridge = KneeConfig(spi_port="/dev/ttyACM1")
    assert serial_bridge.encoder_config.transaction_time() > \
        10 * spidev.encoder_config.transaction_time()
    assert serial_bridge.rate_hz() < spidev.rate_hz() / 5
