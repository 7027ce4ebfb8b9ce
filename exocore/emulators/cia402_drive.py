"""An emulated CiA 402 servo drive with a Harmonic Drive FHA-14C-100 on it, as a CANopen
node on a python-can bus.

The emulator is a canopen :class:`~canopen.LocalNode` (its SDO server, EMCY producer and NMT
slave) on its own :class:`~canopen.Network`, built on the bus passed in — a python-can
``virtual`` channel in the same process, or the far side of
:class:`exocore.emulators.slcan.SlcanAdapterEmulator`. The object dictionary is
:func:`exocore.bridges.cia402.objects.build_object_dictionary`. canopen's LocalNode serves
SDO only; the emulator adds the application a real drive runs:

* **NMT**: boot-up message at :meth:`start` and after a reset command (``boot_time`` later,
  on the clock, sending nothing meanwhile — no SDO answers either), then PRE-OPERATIONAL;
  PDOs only when OPERATIONAL. Reset communication puts the communication objects
  (0x1000–0x1FFF) back to their defaults, reset node everything.
* **Heartbeat producer** 0x1017 and **consumer** 0x1016:1 on the clock passed in
  (:meth:`poll`, called by the background thread of :meth:`start` or by a test). The consumer
  starts at the first heartbeat of the configured producer; when it times out: EMCY 0x8130,
  then the abort-connection option 0x6007 (0 nothing, 1 fault, 2 disable voltage, 3 quick
  stop — the default), then the error behaviour 0x1029:1 (0 PRE-OPERATIONAL — the default,
  1 no change, 2 STOPPED). A heartbeat received again clears the communication error
  (EMCY 0x0000) unless the drive went to FAULT, which only a fault reset clears.
* **CiA 402 state machine** on every controlword (SDO or RPDO): shutdown, switch on, enable
  operation (also 3 + 4 from READY TO SWITCH ON), disable voltage, quick stop, fault reset on
  the rising edge of bit 7. The quick stop option 0x605A decides only where a quick stop ends
  (0–4 SWITCH ON DISABLED, 5–8 QUICK STOP ACTIVE): in a torque mode every quick stop removes
  the torque at once (see docs/hardware.md for why). FAULT REACTION ACTIVE is passed through
  in no time (the fault reaction *is* torque off).
* **Modes** 0x6060: 4 profile torque (0x6071 reached on the torque slope 0x6087) and 10
  cyclic synchronous torque (0x6071 applied at each SYNC); any other value is refused with SDO
  abort 0x06090030. **Torque off**: no torque in any state but OPERATION ENABLED.
* **SYNC consumer**: at each SYNC the model is integrated over the SYNC period (0x1006 if set,
  else the time since the previous SYNC on the clock), the synchronous RPDO data latched since
  the previous SYNC is applied, and the synchronous TPDOs are sent with the state sampled now
  (default TPDO1 = 0x6041 + 0x6064 + 0x6077, TPDO2 = 0x606C). RPDOs with transmission type
  254/255 apply at once; TPDOs of those types are not sent (the drive is SYNC-driven).
* **EMCY** on faults (0x603F error code, 0x1001 error register), error reset on fault reset.

The joint (output side, rigid):  J θ̈ = τ_m − b θ̇ − m g l · sin(θ − θ_down),  J = 0.20 kg·m² (the
actuator, datasheet) + the load's inertia, τ_m = ‰/1000 × 0x6076 × N × η. It is integrated in
sub-steps of at most ``LoadParams.max_step`` with constant acceleration per sub-step, which is
exact for a constant torque with no gravity or damping (θ = τ t²/(2J)). 0x6064 counts motor
encoder increments (800 000 per output revolution), 0x606C increments per second, 0x6077 ‰.

Faults on demand: :meth:`inject_emcy` (a drive fault with that EMCY code: FAULT, torque off),
:attr:`silent` (the node sends nothing — no SDO replies, PDOs, heartbeats or EMCY — while it
still receives and acts, as with a broken transmit line) and :meth:`freeze_motor_encoder`
(0x6064 holds its value while the joint moves on).
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import can
import canopen
from canopen import LocalNode
from canopen.nmt import NmtSlave
from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoAbortedError

from exocore.bridges.cia402 import objects as o
from exocore.bridges.cia402.objects import FHA_14C_100_DRIVE, Fha14cDrive
from exocore.clock import Clock
from exocore.validation import check_range

log = logging.getLogger(__name__)

ABORT_VALUE_RANGE = 0x06090030  # value range of parameter exceeded
ABORT_CANNOT_MAP = 0x06040041  # object cannot be mapped to the PDO
ABORT_PDO_LENGTH = 0x06040042  # number and length of objects exceed the PDO length
ABORT_NOT_NOW = 0x08000022  # data cannot be stored because of the present device state

NMT_OPERATIONAL = "OPERATIONAL"
NMT_PRE_OPERATIONAL = "PRE-OPERATIONAL"
NMT_STOPPED = "STOPPED"
_NMT_RESET_NODE = 0x81
_NMT_RESET_COMMUNICATION = 0x82
_NMT_START = 0x01
_SYNC_COB_ID = 0x080
_HEARTBEAT_BASE = 0x700

# the statusword bits of each state (STATUSWORD_STATES gives the decode masks)
_STATE_BITS = {
    o.NOT_READY_TO_SWITCH_ON: 0x00, o.SWITCH_ON_DISABLED: 0x40, o.READY_TO_SWITCH_ON: 0x31,
    o.SWITCHED_ON: 0x33, o.OPERATION_ENABLED: 0x37, o.QUICK_STOP_ACTIVE: 0x17,
    o.FAULT_REACTION_ACTIVE: 0x0F, o.FAULT: 0x08,
}
# (state, command) -> next state; the CiA 402 transitions a controlword can cause
_TRANSITIONS = {
    (o.SWITCH_ON_DISABLED, "shutdown"): o.READY_TO_SWITCH_ON,  # 2
    (o.READY_TO_SWITCH_ON, "switch on"): o.SWITCHED_ON,  # 3
    (o.READY_TO_SWITCH_ON, "enable operation"): o.OPERATION_ENABLED,  # 3 + 4
    (o.READY_TO_SWITCH_ON, "disable voltage"): o.SWITCH_ON_DISABLED,  # 7
    (o.READY_TO_SWITCH_ON, "quick stop"): o.SWITCH_ON_DISABLED,  # 7
    (o.SWITCHED_ON, "enable operation"): o.OPERATION_ENABLED,  # 4
    (o.SWITCHED_ON, "shutdown"): o.READY_TO_SWITCH_ON,  # 6
    (o.SWITCHED_ON, "disable voltage"): o.SWITCH_ON_DISABLED,  # 10
    (o.SWITCHED_ON, "quick stop"): o.SWITCH_ON_DISABLED,  # 10
    (o.OPERATION_ENABLED, "switch on"): o.SWITCHED_ON,  # 5
    (o.OPERATION_ENABLED, "shutdown"): o.READY_TO_SWITCH_ON,  # 8
    (o.OPERATION_ENABLED, "disable voltage"): o.SWITCH_ON_DISABLED,  # 9
    (o.OPERATION_ENABLED, "quick stop"): o.QUICK_STOP_ACTIVE,  # 11 (then 12 per 0x605A)
    (o.QUICK_STOP_ACTIVE, "disable voltage"): o.SWITCH_ON_DISABLED,  # 12
    (o.QUICK_STOP_ACTIVE, "enable operation"): o.OPERATION_ENABLED,  # 16 (0x605A 5–8 only)
}

# values the drive accepts for its option objects (others: SDO abort 0x06090030)
_ALLOWED_VALUES: dict[int, frozenset[int] | range] = {
    o.MODES_OF_OPERATION: o.TORQUE_MODES, o.QUICK_STOP_OPTION: o.QUICK_STOP_OPTIONS,
    o.ABORT_CONNECTION_OPTION: range(0, 4), o.ERROR_BEHAVIOUR: range(0, 3),
}


@dataclass(frozen=True, slots=True)
class LoadParams:
    """What the actuator drives, at its output shaft."""

    inertia: float = 0.0  # [kg·m²] load inertia added to the actuator's own
    gravity_torque: float = 0.0  # [N·m] m·g·l of the load (0: no gravity, e.g. a bench test)
    down_angle: float = 0.0  # [rad] output angle at which the load hangs straight down
    damping: float = 0.0  # [N·m·s/rad] viscous friction at the output
    initial_position: float = 0.0  # [rad] output angle at power-up
    max_step: float = 1e-3  # [s] longest integration sub-step

    def __post_init__(self) -> None:
        check_range("inertia", self.inertia, 0.0, 100.0, "kg·m²")
        check_range("gravity_torque", self.gravity_torque, 0.0, 1000.0, "N·m")
        check_range("down_angle", self.down_angle, -math.pi, math.pi, "rad")
        check_range("damping", self.damping, 0.0, 1000.0, "N·m·s/rad")
        check_range("initial_position", self.initial_position, -100.0, 100.0, "rad")
        check_range("max_step", self.max_step, 1e-6, 0.1, "s")


class _SilenceableNetwork(canopen.Network):
    """A canopen Network whose node can go silent (every send dropped): on demand
    (``silent``) and while it boots (``booting``: a rebooting drive answers nothing)."""

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__(bus)
        self.silent = False
        self.booting = False
        # [s] the receive thread's wait, so how long stop() takes: a rig stops four drives
        # one after another while the watchdog still counts its periods (0.1 s)
        self.NOTIFIER_CYCLE = 0.01

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        if not (self.silent or self.booting):
            super().send_message(can_id, data, remote)


class _ClockedNmtSlave(NmtSlave):
    """canopen's NMT slave without its heartbeat thread: the emulator sends the heartbeat
    itself, on the clock it was given (so a ManualClock governs it too)."""

    def start_heartbeat(self, heartbeat_time_ms: int) -> None:
        self._heartbeat_time_ms = heartbeat_time_ms

    def stop_heartbeat(self) -> None:
        self._heartbeat_time_ms = 0


class _DriveNode(LocalNode):
    def __init__(self, node_id: int, odict: canopen.ObjectDictionary) -> None:
        super().__init__(node_id, odict)
        # LocalNode registers its NMT slave's 0x1017 handler; ours replaces that slave
        self._write_callbacks.remove(self.nmt.on_write)
        self.nmt = _ClockedNmtSlave(node_id, self)


class Cia402DriveEmulator:
    """One emulated CiA 402 drive (see the module docstring). ``bus`` becomes the
    emulator's: :meth:`stop` shuts it down."""

    def __init__(self, bus: can.BusABC, clock: Clock, node_id: int = 1,
                 drive: Fha14cDrive = FHA_14C_100_DRIVE, load: LoadParams | None = None,
                 boot_time: float = 0.05) -> None:
        check_range("node_id", node_id, 1, 127)
        check_range("boot_time", boot_time, 0.0, 10.0, "s")
        self.node_id = node_id
        self.drive = drive
        self.load = load or LoadParams()
        self._clock = clock
        self._boot_time = boot_time
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._network = _SilenceableNetwork(bus)
        self._node = _DriveNode(node_id, o.build_object_dictionary(node_id, drive))
        self._network.add_node(self._node)
        self._node.add_read_callback(self._on_read)
        self._node.add_write_callback(self._on_write)
        self._network.subscribe(0, self._on_nmt)
        self._network.subscribe(_SYNC_COB_ID, self._on_sync)
        for producer in range(1, 128):
            if producer != node_id:
                self._network.subscribe(_HEARTBEAT_BASE + producer, self._on_heartbeat)
        self._rpdo_cobs: dict[int, int] = {}  # COB-ID -> RPDO number (0-based)
        self._latched: list[tuple[int, int, bytes]] = []  # synchronous RPDO data to apply
        # drive state
        self._state = o.NOT_READY_TO_SWITCH_ON
        self._prev_cw = 0
        self._mode = o.MODE_NONE
        self._error_code = 0
        self._error_register = 0
        self._applied = 0.0  # [‰] torque being applied (0x6077)
        self._limited = False
        # joint state
        self._theta = self.load.initial_position  # [rad]
        self._omega = 0.0  # [rad/s]
        self._frozen_counts: int | None = None
        self._last_sync: float | None = None
        self.sync_count = 0
        # NMT timing on the clock
        self._boot_at: float | None = None
        self._next_heartbeat: float | None = None
        self._heartbeat_seen: float | None = None
        self._heartbeat_lost = False
        # the objects whose value is the drive's state, not a stored parameter
        self._live_values: dict[int, Callable[[], int]] = {
            o.STATUSWORD: self._statusword,
            o.MODES_OF_OPERATION_DISPLAY: lambda: self._mode,
            o.POSITION_ACTUAL: self._counts,
            o.VELOCITY_ACTUAL: lambda: round(
                self._omega * self.drive.counts_per_output_rev / (2.0 * math.pi)),
            o.TORQUE_ACTUAL: lambda: round(self._applied),
            o.ERROR_CODE: lambda: self._error_code,
            o.ERROR_REGISTER: lambda: self._error_register,
        }

    # ------------------------------------------------------------------ life cycle

    def start(self, poll_interval: float | None = 0.002) -> None:
        """Connect (canopen's receive thread on the bus), send the boot-up message and enter
        PRE-OPERATIONAL; with ``poll_interval`` [s] a thread calls :meth:`poll` that often
        (real time between polls; the deadlines themselves are on the clock)."""
        self._network.connect()
        with self._lock:
            self._boot()
        if poll_interval is not None:
            check_range("poll_interval", poll_interval, 1e-4, 1.0, "s")
            self._thread = threading.Thread(target=self._run, args=(poll_interval,),
                                            name=f"cia402-drive-{self.node_id}", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._network.disconnect()

    def __enter__(self) -> Cia402DriveEmulator:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def _run(self, interval: float) -> None:
        while not self._stop.wait(interval):
            try:
                self.poll()
            except can.CanError as e:  # the bus went away under us: keep the thread quiet
                log.warning("drive %d: %s", self.node_id, e)

    def poll(self) -> None:
        """Bring the clock-driven services up to ``clock.now()``: a pending boot, the
        heartbeat producer (0x1017) and the heartbeat consumer's timeout (0x1016)."""
        with self._lock:
            now = self._clock.now()
            if self._boot_at is not None and now >= self._boot_at:
                self._boot()
            self._check_heartbeat_consumer(now)
            self._produce_heartbeat(now)

    # ------------------------------------------------------------------ state for tests

    @property
    def notify(self) -> Callable[[int, bytearray, float], None]:
        """The drive's receive path (canopen's ``Network.notify``: COB-ID, data, timestamp),
        for a wire that hands it frames itself (:mod:`exocore.emulators.can_wire`)."""
        return self._network.notify

    @property
    def state(self) -> str:
        with self._lock:
            return self._state

    @property
    def nmt_state(self) -> str:
        with self._lock:
            return self._node.nmt.state

    @property
    def statusword(self) -> int:
        with self._lock:
            return self._statusword()

    @property
    def position(self) -> float:
        """[rad] the true output angle (the model's, whatever the encoder says)."""
        with self._lock:
            return self._theta

    @property
    def velocity(self) -> float:
        """[rad/s] output speed."""
        with self._lock:
            return self._omega

    @property
    def applied_torque(self) -> float:
        """[N·m] output torque being applied now (0 unless OPERATION ENABLED)."""
        with self._lock:
            return self._output_torque(self._applied)

    @property
    def heartbeat_lost(self) -> bool:
        with self._lock:
            return self._heartbeat_lost

    @property
    def error_code(self) -> int:
        with self._lock:
            return self._error_code

    @property
    def inertia(self) -> float:
        """[kg·m²] the actuator's output inertia + the load's."""
        return self.drive.output_inertia + self.load.inertia

    def set_position(self, theta: float, omega: float = 0.0) -> None:
        """Move the joint (test set-up)."""
        with self._lock:
            self._theta, self._omega = float(theta), float(omega)

    # ------------------------------------------------------------------ faults

    @property
    def silent(self) -> bool:
        return self._network.silent

    @silent.setter
    def silent(self, value: bool) -> None:
        self._network.silent = bool(value)

    def inject_emcy(self, code: int) -> None:
        """A drive fault with EMCY ``code`` (e.g. 0x2310 over-current): 0x603F, 0x1001 and an
        EMCY message, FAULT, torque off."""
        check_range("code", code, 0x1000, 0xFFFF)
        with self._lock:
            self._fault(code)

    def freeze_motor_encoder(self, frozen: bool = True) -> None:
        """Hold 0x6064 (the motor encoder) at its present value, or let it count again."""
        with self._lock:
            self._frozen_counts = self._counts() if frozen else None

    # ------------------------------------------------------------------ objects

    def _od(self, index: int, subindex: int) -> ODVariable | None:
        """The dictionary entry at index:subindex, or None."""
        entry = self._node.object_dictionary.get(index)
        if entry is None or isinstance(entry, ODVariable):
            return entry
        return entry.get(subindex)

    def _get(self, index: int, subindex: int = 0) -> Any:
        """An object's value as the drive holds it (its own reads never fail: they are
        objects of its own dictionary)."""
        var = self._od(index, subindex)
        assert var is not None, f"0x{index:04X}:{subindex:02X} is not in the dictionary"
        return var.decode_raw(self._node.get_data(index, subindex))

    def _counts(self) -> int:
        if self._frozen_counts is not None:
            return self._frozen_counts
        return self.drive.counts_for(self._theta)

    def _statusword(self) -> int:
        sw = _STATE_BITS[self._state] | o.SW_REMOTE
        if self._state == o.OPERATION_ENABLED and self._mode == o.MODE_CYCLIC_SYNC_TORQUE:
            sw |= o.SW_FOLLOWS_COMMAND
        if self._limited:
            sw |= o.SW_INTERNAL_LIMIT
        if self._heartbeat_lost and self._state != o.FAULT:
            sw |= o.SW_WARNING
        return sw

    def _on_read(self, index: int, subindex: int, od: ODVariable) -> int | None:
        read = self._live_values.get(index) if subindex == 0 else None
        if read is None:
            return None
        with self._lock:
            return read()

    def _on_write(self, index: int, subindex: int, od: ODVariable, data: bytes) -> None:
        with self._lock:
            value = od.decode_raw(data)
            allowed = _ALLOWED_VALUES.get(index)
            if allowed is not None and value not in allowed:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            if index == o.CONTROLWORD:
                self._on_controlword(int(value))
            elif index == o.MODES_OF_OPERATION:
                self._mode = int(value)
            elif index == o.CONSUMER_HEARTBEAT:
                self._heartbeat_seen, self._heartbeat_lost = None, False
            elif o.RPDO_COMM <= index < o.TPDO_MAPPING + o.PDO_COUNT:
                self._check_pdo_write(index, subindex, int(value))
                # store first, so the subscriptions follow the new COB-IDs at once
                self._node.data_store.setdefault(index, {})[subindex] = bytes(data)
                self._refresh_rpdo_subscriptions()

    def _check_pdo_write(self, index: int, subindex: int, value: int) -> None:
        if not (o.RPDO_MAPPING <= index < o.RPDO_MAPPING + o.PDO_COUNT
                or o.TPDO_MAPPING <= index < o.TPDO_MAPPING + o.PDO_COUNT):
            return
        comm = index - 0x200
        if not self._get(comm, 1) & o.PDO_INVALID:
            raise SdoAbortedError(ABORT_NOT_NOW)  # CiA 301: remap only an invalid PDO
        if subindex == 0:
            bits = sum(self._get(index, k) & 0xFF for k in range(1, value + 1))
            if value > 8 or bits > 64:
                raise SdoAbortedError(ABORT_PDO_LENGTH)
        elif value:
            target = self._od(value >> 16, (value >> 8) & 0xFF)
            if target is None or not target.pdo_mappable or len(target) != value & 0xFF:
                raise SdoAbortedError(ABORT_CANNOT_MAP)

    def _mapping(self, mapping_index: int) -> list[tuple[int, int, int]]:
        count = self._get(mapping_index, 0)
        out = []
        for k in range(1, count + 1):
            entry = self._get(mapping_index, k)
            out.append((entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF))
        return out

    # ------------------------------------------------------------------ NMT

    def _boot(self) -> None:
        self._boot_at = None
        self._network.booting = False
        if self._state == o.NOT_READY_TO_SWITCH_ON:
            self._state = o.SWITCH_ON_DISABLED  # transition 1, automatic
        self._node.nmt.send_command(_NMT_RESET_NODE)  # INITIALISING: sends the boot-up
        self._node.nmt.state = NMT_PRE_OPERATIONAL
        self._next_heartbeat = self._clock.now()
        self._heartbeat_seen, self._heartbeat_lost = None, False
        self._refresh_rpdo_subscriptions()

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) < 2 or data[1] not in (0, self.node_id):
            return
        with self._lock:
            command = data[0]
            if command in (_NMT_RESET_NODE, _NMT_RESET_COMMUNICATION):
                for index in list(self._node.data_store):
                    if command == _NMT_RESET_NODE or index < 0x2000:
                        del self._node.data_store[index]
                if command == _NMT_RESET_NODE:
                    self._reset_application()
                self._latched.clear()
                self._next_heartbeat = None
                self._boot_at = self._clock.now() + self._boot_time
                self._network.booting = True
            elif command == _NMT_START:
                self.sync_count = 0
                self._refresh_rpdo_subscriptions()
            if self._node.nmt.state != NMT_OPERATIONAL:
                self._latched.clear()

    def _reset_application(self) -> None:
        self._set_state(o.SWITCH_ON_DISABLED)
        self._prev_cw = 0
        self._mode = o.MODE_NONE
        self._error_code = self._error_register = 0

    def _refresh_rpdo_subscriptions(self) -> None:
        for cob in self._rpdo_cobs:
            self._network.unsubscribe(cob, self._on_rpdo)
        self._rpdo_cobs = {}
        for n in range(o.PDO_COUNT):
            cob = self._get(o.RPDO_COMM + n, 1)
            if not cob & o.PDO_INVALID:
                self._rpdo_cobs[cob & 0x7FF] = n
                self._network.subscribe(cob & 0x7FF, self._on_rpdo)

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            producer, _ = self._consumer_setting()
            if can_id - _HEARTBEAT_BASE != producer:
                return
            self._heartbeat_seen = self._clock.now()
            if self._heartbeat_lost:
                self._heartbeat_lost = False
                self._clear_communication_error()

    def _consumer_setting(self) -> tuple[int, float]:
        """(producer node-ID, timeout [s]) from 0x1016:1; timeout 0 = off."""
        value = self._get(o.CONSUMER_HEARTBEAT, 1)
        return (value >> 16) & 0x7F, (value & 0xFFFF) / 1000.0

    def _check_heartbeat_consumer(self, now: float) -> None:
        producer, timeout = self._consumer_setting()
        if (producer == 0 or timeout == 0.0 or self._heartbeat_seen is None
                or self._heartbeat_lost or now - self._heartbeat_seen <= timeout):
            return
        self._heartbeat_lost = True
        log.warning("drive %d: heartbeat of node %d lost (%.0f ms)", self.node_id, producer,
                    1000.0 * timeout)
        self._communication_error(o.EMCY_HEARTBEAT)

    def _produce_heartbeat(self, now: float) -> None:
        period = self._get(o.PRODUCER_HEARTBEAT) / 1000.0
        if period == 0.0 or self._next_heartbeat is None or now < self._next_heartbeat:
            return
        self._network.send_message(_HEARTBEAT_BASE + self.node_id, bytes([self._node.nmt._state]))
        # keep the phase unless the poller fell behind by more than a period
        self._next_heartbeat = max(self._next_heartbeat + period, now)

    def _communication_error(self, code: int) -> None:
        option = self._get(o.ABORT_CONNECTION_OPTION)
        if option == o.ABORT_FAULT:
            self._fault(code)
        else:
            self._error_code = code
            self._error_register |= o.ERR_GENERIC | o.ERR_COMMUNICATION
            self._node.emcy.send(code, self._error_register)
            if option == o.ABORT_DISABLE_VOLTAGE:
                self._set_state(o.SWITCH_ON_DISABLED)
            elif option == o.ABORT_QUICK_STOP:
                self._quick_stop()
        behaviour = self._get(o.ERROR_BEHAVIOUR, 1)
        if behaviour == o.ERROR_BEHAVIOUR_PRE_OPERATIONAL and \
                self._node.nmt.state == NMT_OPERATIONAL:
            self._node.nmt.state = NMT_PRE_OPERATIONAL
        elif behaviour == o.ERROR_BEHAVIOUR_STOPPED:
            self._node.nmt.state = NMT_STOPPED
        self._latched.clear()

    def _clear_communication_error(self) -> None:
        if self._state == o.FAULT:
            return  # a fault stays until the master resets it
        self._error_register &= ~o.ERR_COMMUNICATION
        if self._error_register == o.ERR_GENERIC:
            self._error_register = 0
        self._error_code = 0
        self._node.emcy.reset(self._error_register)

    # ------------------------------------------------------------------ state machine

    def _set_state(self, state: str) -> None:
        if state != self._state:
            log.info("drive %d: %s -> %s", self.node_id, self._state, state)
        self._state = state
        if state != o.OPERATION_ENABLED:
            self._applied = 0.0  # torque off, at once
            self._limited = False

    def _quick_stop(self) -> None:
        if self._state == o.OPERATION_ENABLED:
            stays = self._get(o.QUICK_STOP_OPTION) in o.QUICK_STOP_STAYS
            self._set_state(o.QUICK_STOP_ACTIVE if stays else o.SWITCH_ON_DISABLED)
        elif self._state in (o.READY_TO_SWITCH_ON, o.SWITCHED_ON):
            self._set_state(o.SWITCH_ON_DISABLED)

    def _fault(self, code: int) -> None:
        self._error_code = code
        self._error_register |= o.ERR_GENERIC | o.emcy_register_bit(code)
        self._set_state(o.FAULT)  # through FAULT REACTION ACTIVE: the reaction is torque off
        self._node.emcy.send(code, self._error_register)

    def _on_controlword(self, cw: int) -> None:
        rising = bool(cw & o.CW_FAULT_RESET) and not self._prev_cw & o.CW_FAULT_RESET
        self._prev_cw = cw
        if self._state == o.FAULT:
            if rising:
                self._error_code = self._error_register = 0
                self._heartbeat_lost = False
                self._set_state(o.SWITCH_ON_DISABLED)  # 15
                self._node.emcy.reset()
            return
        if cw & o.CW_FAULT_RESET:
            return  # a fault reset outside FAULT does nothing else
        command = o.controlword_command(cw)
        if command == "quick stop" and self._state == o.OPERATION_ENABLED:
            self._quick_stop()
            return
        nxt = _TRANSITIONS.get((self._state, command))
        if nxt is None:
            return
        if (self._state == o.QUICK_STOP_ACTIVE and nxt == o.OPERATION_ENABLED
                and self._get(o.QUICK_STOP_OPTION) not in o.QUICK_STOP_STAYS):
            return
        self._set_state(nxt)

    # ------------------------------------------------------------------ PDO and SYNC

    def _on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            n = self._rpdo_cobs.get(can_id)
            if n is None or self._node.nmt.state != NMT_OPERATIONAL:
                return
            entries = self._mapping(o.RPDO_MAPPING + n)
            if 8 * len(data) < sum(bits for _, _, bits in entries):
                log.warning("drive %d: RPDO%d too short (%d bytes)", self.node_id, n + 1,
                            len(data))
                return
            chunks, offset = [], 0
            for index, subindex, bits in entries:
                chunks.append((index, subindex, bytes(data[offset:offset + bits // 8])))
                offset += bits // 8
            if self._get(o.RPDO_COMM + n, 2) <= 240:
                self._latched.extend(chunks)  # applied at the next SYNC
            else:
                self._apply(chunks)

    def _apply(self, chunks: list[tuple[int, int, bytes]]) -> None:
        for index, subindex, raw in chunks:
            try:
                self._node.set_data(index, subindex, raw, check_writable=True)
            except SdoAbortedError as e:
                log.warning("drive %d: RPDO write 0x%04X:%02X refused (%s)", self.node_id,
                            index, subindex, e)

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            now = self._clock.now()
            cycle = self._get(o.CYCLE_PERIOD) * 1e-6
            if cycle > 0.0:
                dt = cycle
            else:
                dt = 0.0 if self._last_sync is None else max(0.0, now - self._last_sync)
            self._last_sync = now
            self._integrate(dt)
            self._check_heartbeat_consumer(now)
            if self._node.nmt.state != NMT_OPERATIONAL:
                return
            latched, self._latched = self._latched, []
            self._apply(latched)
            self._update_torque(dt)
            self.sync_count += 1
            for n in range(o.PDO_COUNT):
                self._transmit_tpdo(n)

    def _transmit_tpdo(self, n: int) -> None:
        cob = self._get(o.TPDO_COMM + n, 1)
        every = self._get(o.TPDO_COMM + n, 2)
        if cob & o.PDO_INVALID or every > 240 or self.sync_count % max(1, every):
            return
        payload = b"".join(self._node.get_data(index, subindex)
                           for index, subindex, _ in self._mapping(o.TPDO_MAPPING + n))
        self._network.send_message(cob & 0x7FF, payload)

    def _update_torque(self, dt: float) -> None:
        """The torque [‰] applied from this SYNC on: 0x6071 within ±0x6072, directly (CST)
        or on the torque slope (PT); nothing outside OPERATION ENABLED or a torque mode."""
        if self._state != o.OPERATION_ENABLED or self._mode not in o.TORQUE_MODES:
            self._applied, self._limited = 0.0, False
            return
        target = float(self._get(o.TARGET_TORQUE))
        if self._mode == o.MODE_PROFILE_TORQUE and self._prev_cw & o.CW_HALT:
            target = 0.0
        limit = float(min(self._get(o.MAX_TORQUE), self.drive.max_torque_permille))
        self._limited = abs(target) > limit
        target = max(-limit, min(limit, target))
        if self._mode == o.MODE_CYCLIC_SYNC_TORQUE:
            self._applied = target
        else:
            step = self._get(o.TORQUE_SLOPE) * dt
            self._applied += max(-step, min(step, target - self._applied))

    def _output_torque(self, permille: float) -> float:
        rated = self._get(o.MOTOR_RATED_TORQUE) * 1e-6  # mN·m -> N·m, per ‰
        return permille * rated * self.drive.gear_ratio * self.drive.efficiency

    def _integrate(self, dt: float) -> None:
        if dt <= 0.0:
            return
        load = self.load
        J = self.inertia
        tau = self._output_torque(self._applied)
        steps = max(1, math.ceil(dt / load.max_step - 1e-9))
        h = dt / steps
        for _ in range(steps):
            gravity = -load.gravity_torque * math.sin(self._theta - load.down_angle)
            accel = (tau + gravity - load.damping * self._omega) / J
            self._theta += self._omega * h + 0.5 * accel * h * h
            self._omega += accel * h

