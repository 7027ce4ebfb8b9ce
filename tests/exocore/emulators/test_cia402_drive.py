"""The emulated CiA 402 drive (FHA-14C-100): checked independently by canopen's own CiA 402
master (``BaseNode402``) on the in-process virtual bus and over python-can's real slcan
interface on the emulated adapter's pty; the state-machine transition table, refusals, the
heartbeat consumer, faults and the joint's physics on a steppable clock."""

from __future__ import annotations

import math
import threading
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import can
import canopen
import pytest
from canopen.profiles.p402 import BaseNode402
from canopen.sdo import SdoAbortedError

from exocore.bridges.cia402 import objects as o
from exocore.bridges.cia402.objects import (
    FHA_14C_100_DRIVE,
    Fha14cDrive,
    build_object_dictionary,
    decode_statusword,
    heartbeat_consumer_value,
)
from exocore.clock import ManualClock, MonotonicClock
from exocore.emulators.cia402_drive import Cia402DriveEmulator, LoadParams
from exocore.emulators.slcan import SlcanAdapterEmulator
from exocore.validation import ConfigError

NODE = 5
HOST = 0x7F


def _eventually(condition: Callable[[], bool], timeout: float = 2.0) -> bool:
    waiter = threading.Event()
    for _ in range(int(timeout / 0.005)):
        if condition():
            return True
        waiter.wait(0.005)
    return condition()


@contextmanager
def _virtual_host() -> Iterator[tuple[canopen.Network, str]]:
    channel = f"can-{uuid.uuid4()}"
    network = canopen.Network(can.Bus(interface="virtual", channel=channel))
    network.NOTIFIER_CYCLE = 0.05  # its receive thread stops within this
    network.connect()
    try:
        yield network, channel
    finally:
        network.disconnect()


@contextmanager
def _slcan_host() -> Iterator[tuple[canopen.Network, str]]:
    channel = f"wire-{uuid.uuid4()}"
    with SlcanAdapterEmulator(channel) as adapter:
        bus = can.Bus(interface="slcan", channel=adapter.port, bitrate=1_000_000,
                      sleep_after_open=0)
        network = canopen.Network(bus)
        network.NOTIFIER_CYCLE = 0.05
        network.connect()
        # the adapter forwards the wire's frames only once python-can's "O" has reached it
        assert _eventually(lambda: adapter.is_open)
        try:
            yield network, channel
        finally:
            network.disconnect()


def _emulator(channel: str, clock: ManualClock | MonotonicClock,
              load: LoadParams | None = None) -> Cia402DriveEmulator:
    bus = can.Bus(interface="virtual", channel=channel)
    return Cia402DriveEmulator(bus, clock, node_id=NODE, load=load)


# --- (a) the independent check: canopen's BaseNode402 master drives the emulator -----------


@pytest.mark.parametrize("transport", ["virtual", "slcan"])
def test_canopens_cia402_master_drives_the_emulated_drive(transport: str) -> None:
    host = _virtual_host() if transport == "virtual" else _slcan_host()
    with host as (network, channel):
        emulator = _emulator(channel, MonotonicClock())
        node = BaseNode402(NODE, build_object_dictionary(NODE))
        # its waits (0.2 s for a TPDO, 0.4 s a transition) are tight for a machine whose
        # cores other processes share; the protocol is the same with longer ones
        node.TIMEOUT_CHECK_TPDO = 1.0
        node.TIMEOUT_SWITCH_STATE_SINGLE = 2.0
        node.TIMEOUT_SWITCH_STATE_FINAL = 4.0
        node.sdo.RESPONSE_TIMEOUT = 2.0
        network.add_node(node)
        emulator.start(poll_interval=0.005)
        heartbeat = None
        try:
            # the power-on boot-up first, so that the wait below cannot take it for the
            # answer to the reset
            assert _eventually(lambda: node.nmt.state == "PRE-OPERATIONAL")
            # 1. reset communication, wait for the boot-up
            node.nmt.state = "RESET COMMUNICATION"
            node.nmt.wait_for_bootup(2.0)
            # 2. PDO configuration from the drive (SDO) and the state-machine set-up
            node.setup_402_state_machine()
            assert 0x6041 in node.tpdo_values and 0x6040 in node.rpdo_pointers
            # 3. mode: the setter swallows errors, so read it back
            node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
            assert node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"
            with pytest.raises(TypeError):  # canopen reads 0x6502 and refuses it itself
                node.op_mode = "PROFILED POSITION"
            with pytest.raises(SdoAbortedError):  # and the drive refuses it too
                node.sdo[o.MODES_OF_OPERATION].raw = 1
            assert node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"
            # heartbeat watchdog: host heartbeat every 20 ms, the drive allows 500 ms; on
            # loss the drive faults (0x6007 = 1) so that reset_from_fault has work to do
            node.sdo[o.CONSUMER_HEARTBEAT][1].raw = heartbeat_consumer_value(HOST, 500)
            node.sdo[o.ABORT_CONNECTION_OPTION].raw = o.ABORT_FAULT
            heartbeat = network.send_periodic(0x700 + HOST, bytes([0x05]), 0.02)
            # 4. SYNC and the (synchronous) RPDO, both every 10 ms
            node.rpdo[1][o.CONTROLWORD].raw = 0
            node.rpdo[1][o.TARGET_TORQUE].raw = 0
            network.sync.start(0.01)
            node.rpdo[1].start(0.01)
            # 5. operational, then enable
            node.nmt.state = "OPERATIONAL"
            node.state = "OPERATION ENABLED"
            assert node.state == "OPERATION ENABLED"
            # 6. a positive target torque turns the joint the positive way
            start = node.tpdo[1][o.POSITION_ACTUAL].raw
            node.rpdo[1][o.TARGET_TORQUE].raw = 400
            assert _eventually(lambda: node.tpdo[1][o.POSITION_ACTUAL].raw > start + 1000)
            assert node.tpdo[1][o.TORQUE_ACTUAL].raw == 400
            assert node.tpdo[2][o.VELOCITY_ACTUAL].raw > 0
            # 7. quick stop: torque off at once (0x605A = 0 ends in SWITCH ON DISABLED)
            node.controlword = o.CMD_QUICK_STOP
            assert _eventually(lambda: node.state == "SWITCH ON DISABLED")
            assert node.tpdo[1][o.TORQUE_ACTUAL].raw == 0
            assert emulator.applied_torque == 0.0
            node.state = "OPERATION ENABLED"
            assert _eventually(lambda: node.tpdo[1][o.TORQUE_ACTUAL].raw == 400)
            # 8. the host's heartbeat stops: EMCY 0x8130, torque off, FAULT
            heartbeat.stop()
            assert _eventually(lambda: any(e.code == o.EMCY_HEARTBEAT for e in node.emcy.log),
                               timeout=3.0)
            assert node.emcy.active[-1].register & o.ERR_COMMUNICATION
            assert decode_statusword(node.sdo[o.STATUSWORD].raw) == "FAULT"
            assert node.sdo[o.TORQUE_ACTUAL].raw == 0
            assert node.sdo[o.ERROR_CODE].raw == o.EMCY_HEARTBEAT
            assert emulator.nmt_state == "PRE-OPERATIONAL"  # 0x1029: no PDOs until restarted
            # 9. heartbeat back, restart, reset the fault: enabled and torque again
            heartbeat = network.send_periodic(0x700 + HOST, bytes([0x05]), 0.02)
            node.nmt.state = "OPERATIONAL"
            assert _eventually(lambda: node.state == "FAULT")
            node.reset_from_fault()
            assert node.state == "OPERATION ENABLED"
            assert _eventually(lambda: node.tpdo[1][o.TORQUE_ACTUAL].raw == 400)
            assert node.sdo[o.ERROR_CODE].raw == 0
            assert node.emcy.active == []  # the fault reset sent EMCY 0x0000
        finally:
            if heartbeat is not None:
                heartbeat.stop()
            network.sync.stop()
            node.rpdo[1].stop()
            emulator.stop()


# --- a steppable rig: ManualClock, canopen's SDO client as the test's hands ------------------


class Rig:
    """The emulator on a ManualClock, and a host RemoteNode on the same virtual channel."""

    def __init__(self, network: canopen.Network, emulator: Cia402DriveEmulator,
                 clock: ManualClock) -> None:
        self.network = network
        self.emulator = emulator
        self.clock = clock
        self.node = network.add_node(NODE, build_object_dictionary(NODE))
        self.node.sdo.RESPONSE_TIMEOUT = 2.0  # the machine's cores are shared: be patient
        self.tpdo1: list[bytes] = []
        network.subscribe(0x180 + NODE, lambda _id, data, _ts: self.tpdo1.append(bytes(data)))

    def sdo(self, index: int, subindex: int | None = None) -> int:
        var = self.node.sdo[index] if subindex is None else self.node.sdo[index][subindex]
        return int(var.raw)

    def write(self, index: int, value: int, subindex: int | None = None) -> None:
        var = self.node.sdo[index] if subindex is None else self.node.sdo[index][subindex]
        var.raw = value

    def state(self) -> str:
        return decode_statusword(self.sdo(o.STATUSWORD))

    def command(self, *controlwords: int) -> str:
        for cw in controlwords:
            self.write(o.CONTROLWORD, cw)
        return self.state()

    def sync(self, n: int = 1, period: float = 0.001) -> None:
        for _ in range(n):
            self.clock.advance(period)
            self.network.sync.transmit()
        self.sdo(o.STATUSWORD)  # a round trip: every SYNC before it has been handled

    def heartbeat(self) -> None:
        self.network.send_message(0x700 + HOST, bytes([0x05]))
        self.sdo(o.STATUSWORD)

    def operational(self) -> None:
        self.node.nmt.state = "OPERATIONAL"
        self.sdo(o.STATUSWORD)


@pytest.fixture
def rig() -> Iterator[Rig]:
    clock = ManualClock()
    with _virtual_host() as (network, channel):
        emulator = _emulator(channel, clock)
        emulator.start(poll_interval=None)
        try:
            yield Rig(network, emulator, clock)
        finally:
            emulator.stop()


_TO = {  # controlwords from SWITCH ON DISABLED to each state
    "SWITCH ON DISABLED": (),
    "READY TO SWITCH ON": (o.CMD_SHUTDOWN,),
    "SWITCHED ON": (o.CMD_SHUTDOWN, o.CMD_SWITCH_ON),
    "OPERATION ENABLED": (o.CMD_SHUTDOWN, o.CMD_SWITCH_ON, o.CMD_ENABLE_OPERATION),
}


# --- (b) the state machine ---------------------------------------------------------------


@pytest.mark.parametrize(("start", "cw", "expected"), [
    ("SWITCH ON DISABLED", o.CMD_SHUTDOWN, "READY TO SWITCH ON"),  # 2
    ("SWITCH ON DISABLED", o.CMD_SWITCH_ON, "SWITCH ON DISABLED"),  # not a transition
    ("SWITCH ON DISABLED", o.CMD_ENABLE_OPERATION, "SWITCH ON DISABLED"),
    ("READY TO SWITCH ON", o.CMD_SWITCH_ON, "SWITCHED ON"),  # 3
    ("READY TO SWITCH ON", o.CMD_ENABLE_OPERATION, "OPERATION ENABLED"),  # 3 + 4
    ("READY TO SWITCH ON", o.CMD_DISABLE_VOLTAGE, "SWITCH ON DISABLED"),  # 7
    ("READY TO SWITCH ON", o.CMD_QUICK_STOP, "SWITCH ON DISABLED"),  # 7
    ("SWITCHED ON", o.CMD_ENABLE_OPERATION, "OPERATION ENABLED"),  # 4
    ("SWITCHED ON", o.CMD_SHUTDOWN, "READY TO SWITCH ON"),  # 6
    ("SWITCHED ON", o.CMD_DISABLE_VOLTAGE, "SWITCH ON DISABLED"),  # 10
    ("SWITCHED ON", o.CMD_QUICK_STOP, "SWITCH ON DISABLED"),  # 10
    ("OPERATION ENABLED", o.CMD_SWITCH_ON, "SWITCHED ON"),  # 5
    ("OPERATION ENABLED", o.CMD_SHUTDOWN, "READY TO SWITCH ON"),  # 8
    ("OPERATION ENABLED", o.CMD_DISABLE_VOLTAGE, "SWITCH ON DISABLED"),  # 9
    ("OPERATION ENABLED", o.CMD_QUICK_STOP, "SWITCH ON DISABLED"),  # 11 + 12 (0x605A = 0)
    ("OPERATION ENABLED", o.CMD_FAULT_RESET, "OPERATION ENABLED"),  # no fault: nothing
])
def test_controlword_transitions(rig: Rig, start: str, cw: int, expected: str) -> None:
    assert rig.command(*_TO[start]) == start
    assert rig.command(cw) == expected


def test_quick_stop_options_5_to_8_stay_in_quick_stop_active_with_torque_off(rig: Rig) -> None:
    rig.write(o.QUICK_STOP_OPTION, 6)
    rig.write(o.MODES_OF_OPERATION, o.MODE_CYCLIC_SYNC_TORQUE)
    rig.write(o.TARGET_TORQUE, 300)
    rig.operational()
    rig.command(*_TO["OPERATION ENABLED"])
    rig.sync()
    assert rig.sdo(o.TORQUE_ACTUAL) == 300
    assert rig.command(o.CMD_QUICK_STOP) == "QUICK STOP ACTIVE"
    assert rig.sdo(o.TORQUE_ACTUAL) == 0
    rig.sync()
    assert rig.sdo(o.TORQUE_ACTUAL) == 0
    assert rig.command(o.CMD_ENABLE_OPERATION) == "OPERATION ENABLED"  # 16
    assert rig.command(o.CMD_QUICK_STOP, o.CMD_DISABLE_VOLTAGE) == "SWITCH ON DISABLED"  # 12


def test_a_fault_turns_the_torque_off_and_needs_a_reset_edge(rig: Rig) -> None:
    rig.write(o.MODES_OF_OPERATION, o.MODE_CYCLIC_SYNC_TORQUE)
    rig.write(o.TARGET_TORQUE, 300)
    rig.operational()
    rig.command(*_TO["OPERATION ENABLED"])
    rig.sync()
    rig.emulator.inject_emcy(o.EMCY_OUTPUT_OVERCURRENT)
    assert _eventually(lambda: any(e.code == 0x2310 for e in rig.node.emcy.log))
    assert rig.node.emcy.log[-1].register == o.ERR_GENERIC | o.ERR_CURRENT
    assert rig.state() == "FAULT"
    assert rig.sdo(o.TORQUE_ACTUAL) == 0 and rig.emulator.applied_torque == 0.0
    assert rig.sdo(o.ERROR_CODE) == 0x2310 and rig.sdo(o.ERROR_REGISTER) == 0x03
    assert rig.command(o.CMD_ENABLE_OPERATION) == "FAULT"  # only a fault reset leaves FAULT
    rig.write(o.CONTROLWORD, o.CMD_FAULT_RESET)  # rising edge (previous word had bit 7 clear)
    assert rig.state() == "SWITCH ON DISABLED"
    assert rig.sdo(o.ERROR_CODE) == 0
    assert _eventually(lambda: rig.node.emcy.log[-1].code == 0)


@pytest.mark.parametrize("mode", [0, 1, 3, 6, 8, 9, -1])
def test_modes_other_than_profile_and_cyclic_torque_are_refused(rig: Rig, mode: int) -> None:
    rig.write(o.MODES_OF_OPERATION, o.MODE_CYCLIC_SYNC_TORQUE)
    with pytest.raises(SdoAbortedError) as refused:
        rig.write(o.MODES_OF_OPERATION, mode)
    assert refused.value.code == 0x06090030
    assert rig.sdo(o.MODES_OF_OPERATION_DISPLAY) == o.MODE_CYCLIC_SYNC_TORQUE


def test_supported_modes_and_scaling_objects_read_back(rig: Rig) -> None:
    assert rig.sdo(o.SUPPORTED_DRIVE_MODES) == 0x0208
    assert rig.sdo(o.MOTOR_RATED_TORQUE) == 128  # 0.15 N·m/A × 0.85 A
    assert rig.sdo(o.MOTOR_RATED_CURRENT) == 850
    assert rig.sdo(o.GEAR_RATIO, 1) == 100 and rig.sdo(o.GEAR_RATIO, 2) == 1
    assert rig.sdo(o.POSITION_ENCODER_RESOLUTION, 1) == 8000
    with pytest.raises(SdoAbortedError):
        rig.write(o.QUICK_STOP_OPTION, 9)
    with pytest.raises(SdoAbortedError):
        rig.write(o.STATUSWORD, 0)  # read-only


@pytest.mark.parametrize("state", ["SWITCH ON DISABLED", "READY TO SWITCH ON", "SWITCHED ON"])
def test_no_torque_in_any_state_but_operation_enabled(rig: Rig, state: str) -> None:
    rig.write(o.MODES_OF_OPERATION, o.MODE_CYCLIC_SYNC_TORQUE)
    rig.write(o.TARGET_TORQUE, 500)
    rig.operational()
    rig.command(*_TO[state])
    rig.sync(5)
    assert rig.sdo(o.TORQUE_ACTUAL) == 0
    assert rig.emulator.position == 0.0 and rig.emulator.velocity == 0.0


def test_remapping_follows_canopens_pdo_save(rig: Rig) -> None:
    rig.node.tpdo.read()
    tpdo = rig.node.tpdo[1]
    tpdo.clear()
    tpdo.add_variable(o.STATUSWORD)
    tpdo.add_variable(o.MODES_OF_OPERATION_DISPLAY)
    tpdo.trans_type = 2  # every second SYNC
    tpdo.enabled = True
    rig.node.tpdo.save()
    rig.write(o.MODES_OF_OPERATION, o.MODE_PROFILE_TORQUE)
    rig.operational()
    rig.tpdo1.clear()
    rig.sync(4)
    assert rig.tpdo1 == [bytes([0x40, 0x02, 0x04])] * 2  # statusword 0x0240, mode 4
    with pytest.raises(SdoAbortedError):  # a valid PDO cannot be remapped
        rig.write(o.TPDO_MAPPING, 0, 0)


# --- heartbeat consumer on the clock -----------------------------------------------------


def test_losing_the_host_heartbeat_quick_stops_by_default(rig: Rig) -> None:
    rig.write(o.CONSUMER_HEARTBEAT, heartbeat_consumer_value(HOST, 100), 1)
    rig.write(o.MODES_OF_OPERATION, o.MODE_CYCLIC_SYNC_TORQUE)
    rig.write(o.TARGET_TORQUE, 300)
    rig.operational()
    rig.command(*_TO["OPERATION ENABLED"])
    rig.sync()
    rig.heartbeat()
    rig.clock.advance(0.099)
    rig.emulator.poll()
    assert not rig.emulator.heartbeat_lost and rig.emulator.applied_torque > 0.0
    rig.clock.advance(0.002)
    rig.emulator.poll()
    assert rig.emulator.heartbeat_lost
    assert _eventually(lambda: any(e.code == o.EMCY_HEARTBEAT for e in rig.node.emcy.log))
    assert rig.state() == "SWITCH ON DISABLED"  # 0x6007 = 3 quick stop, 0x605A = 0
    assert rig.sdo(o.TORQUE_ACTUAL) == 0 and rig.emulator.applied_torque == 0.0
    assert rig.emulator.nmt_state == "PRE-OPERATIONAL"  # 0x1029:1 = 0
    rig.heartbeat()  # back: the communication error clears
    assert not rig.emulator.heartbeat_lost
    assert _eventually(lambda: rig.node.emcy.log[-1].code == 0)
    assert rig.sdo(o.ERROR_CODE) == 0


def test_heartbeat_consumer_waits_for_the_first_heartbeat(rig: Rig) -> None:
    rig.write(o.CONSUMER_HEARTBEAT, heartbeat_consumer_value(HOST, 100), 1)
    rig.clock.advance(10.0)
    rig.emulator.poll()
    assert not rig.emulator.heartbeat_lost


def test_heartbeat_producer_runs_on_the_clock(rig: Rig) -> None:
    beats: list[int] = []
    rig.network.subscribe(0x700 + NODE,
                          lambda _id, data, _ts: data[0] and beats.append(data[0]))
    rig.write(o.PRODUCER_HEARTBEAT, 50)
    for _ in range(20):
        rig.clock.advance(0.01)
        rig.emulator.poll()
    rig.sdo(o.STATUSWORD)
    # every 50 ms of clock time from the first poll (0.01 s): 4 or 5 in 0.2 s, depending on
    # how the clock's float sums round; state PRE-OPERATIONAL (127)
    assert _eventually(lambda: len(beats) >= 4)
    assert len(beats) in (4, 5) and set(beats) == {127}
    heard = len(beats)
    rig.emulator.silent = True
    rig.node.sdo.RESPONSE_TIMEOUT = 0.3  # canopen's own: no answer is coming
    rig.clock.advance(1.0)
    rig.emulator.poll()
    with pytest.raises(canopen.SdoCommunicationError):
        rig.sdo(o.STATUSWORD)  # a silent drive answers nothing
    assert len(beats) == heard


# --- (c) physics ---------------------------------------------------------------------------


@pytest.mark.parametrize(("permille", "n"), [(400, 200), (-1500, 50), (2824, 100)])
def test_position_after_n_syncs_is_tau_t2_over_2j(rig: Rig, permille: int, n: int) -> None:
    period = 0.001
    rig.write(o.CYCLE_PERIOD, 1000)  # µs
    rig.write(o.MODES_OF_OPERATION, o.MODE_CYCLIC_SYNC_TORQUE)
    rig.write(o.TARGET_TORQUE, permille)
    rig.operational()
    rig.command(*_TO["OPERATION ENABLED"])
    rig.sync(1, period)  # the target applies from this SYNC on
    assert rig.sdo(o.POSITION_ACTUAL) == 0
    rig.sync(n, period)
    tau = FHA_14C_100_DRIVE.torque_for(permille)
    J = 0.20
    t = n * period
    expected = tau * t * t / (2.0 * J)
    assert rig.emulator.position == pytest.approx(expected, rel=1e-9)
    assert rig.emulator.velocity == pytest.approx(tau * t / J, rel=1e-9)
    counts = rig.sdo(o.POSITION_ACTUAL)
    assert abs(counts - expected * 800_000 / (2.0 * math.pi)) <= 1.0
    assert rig.sdo(o.TORQUE_ACTUAL) == permille


def test_gravity_and_load_inertia_are_parameters() -> None:
    clock = ManualClock()
    load = LoadParams(inertia=0.3, gravity_torque=5.0, down_angle=0.0, initial_position=0.5)
    with _virtual_host() as (network, channel):
        emulator = _emulator(channel, clock, load)
        emulator.start(poll_interval=None)
        try:
            rig = Rig(network, emulator, clock)
            assert emulator.inertia == pytest.approx(0.5)
            rig.operational()
            rig.sync(1)
            rig.sync(10)  # torque off: the load falls towards its down angle
            t = 0.010
            fall = 5.0 * math.sin(0.5) / 0.5 * t * t / 2.0
            assert emulator.position == pytest.approx(0.5 - fall, rel=1e-4)
        finally:
            emulator.stop()


def test_a_frozen_motor_encoder_holds_0x6064_while_the_joint_moves(rig: Rig) -> None:
    rig.write(o.MODES_OF_OPERATION, o.MODE_CYCLIC_SYNC_TORQUE)
    rig.write(o.TARGET_TORQUE, 1000)
    rig.operational()
    rig.command(*_TO["OPERATION ENABLED"])
    rig.sync(20)
    held = rig.sdo(o.POSITION_ACTUAL)
    rig.emulator.freeze_motor_encoder()
    rig.sync(20)
    assert rig.sdo(o.POSITION_ACTUAL) == held
    assert FHA_14C_100_DRIVE.counts_for(rig.emulator.position) > held + 100


def test_profile_torque_ramps_on_the_torque_slope(rig: Rig) -> None:
    rig.write(o.CYCLE_PERIOD, 1000)
    rig.write(o.TORQUE_SLOPE, 100_000)  # ‰/s: 100 ‰ per 1 ms SYNC
    rig.write(o.MODES_OF_OPERATION, o.MODE_PROFILE_TORQUE)
    rig.write(o.TARGET_TORQUE, 350)
    rig.operational()
    rig.command(*_TO["OPERATION ENABLED"])
    seen = []
    for _ in range(5):
        rig.sync()
        seen.append(rig.sdo(o.TORQUE_ACTUAL))
    assert seen == [100, 200, 300, 350, 350]


def test_drive_params_refuse_bad_values_naming_the_field() -> None:
    with pytest.raises(ConfigError) as bad:
        Fha14cDrive(max_current=0.5)
    assert bad.value.field == "max_current"
    with pytest.raises(ConfigError) as bad:
        LoadParams(inertia=-1.0)
    assert bad.value.field == "inertia"
    with pytest.raises(ConfigError):
        build_object_dictionary(0)
    drive = FHA_14C_100_DRIVE
    assert drive.counts_per_output_rev == 800_000
    assert drive.torque_for(drive.permille_for(20.0)) == pytest.approx(20.0, abs=0.01)
