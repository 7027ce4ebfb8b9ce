"""CiA 402 (IEC 61800-7-201) drive profile over CANopen (CiA 301): the standard objects a
torque-controlled drive needs, the controlword commands, the statusword decode table, the
operation-mode codes, EMCY texts, and the FHA-14C-100's per-mille and count scaling.

Everything here is the same on every CiA 402 drive except :class:`Fha14cDrive`, which holds
the actuator's datasheet figures. :func:`build_object_dictionary` builds a standard-only object
dictionary in code (the emulated drive serves it; a host uses it to address a real drive,
whose vendor objects it never needs).

Sources
-------
* Controlword 0x6040 / statusword 0x6041 bits and the state table: Beckhoff AX8000 object
  descriptions 6040h/6041h; the (mask, value) pairs are canopen's ``State402.SW_MASK``.
* 0x6071/0x6072/0x6077 are per mille (‰) of 0x6076 *motor rated torque* (mN·m); 0x6075 motor
  rated current (mA): Nanotec 6071h/6072h, Elmo DSP 402 implementation guide, Synapticon 6076.
* 0x6091 gear ratio :1 motor revolutions / :2 shaft revolutions; 0x608F position encoder
  resolution :1 increments / :2 motor revolutions (Nanotec 6091h, Kollmorgen S300).
* 0x1016 consumer heartbeat: bits 23–16 producer node-ID, 15–0 time in ms, 0 disables; starts
  at the first heartbeat received (Elmo DS 301 guide, Nanotec 1016h). 0x1017 producer time ms.
* EMCY: 8 bytes = error code (u16 LE), error register 0x1001, 5 vendor bytes; codes from
  CiA 301 as CANopenNode's ``CO_Emergency.h`` lists them.

FHA-14C-100 figures (Harmonic Drive *FHA-C mini series AC servo actuator manual*, §1-4,
FHA-14C, reduction 100, 100/200 VAC, output-shaft values): maximum torque 28 N·m, allowable
continuous torque 6.8 N·m, torque constant 15 N·m/A at the output (0.15 N·m/A at the motor),
maximum current 2.4 A, allowable continuous current 0.85 A, maximum speed 58 r/min
(incremental-encoder table), inertia (GD²/4, output) 0.20 kg·m², US200 encoder 2000 p/rev on the
motor (8000 quadrature counts, 800 000 per output revolution). The efficiency η = 0.78 is the
project's earlier decision (28 N·m / (15 N·m/A × 2.4 A), see ``exocore.bridges.harmonic_drive``).

Scaling decisions: CiA 402 torques are motor-side, so 0x6076 = K_t,motor × I_continuous =
0.15 × 0.85 A = 0.1275 → **128 mN·m** (UNSIGNED32, whole mN·m), 0x6075 = 850 mA, and the output
torque of ``p`` ‰ is τ = p/1000 × 0.128 N·m × N × η. 0x6064 position actual counts motor-encoder
increments (vendor-dependent; this drive: 800 000 per output revolution, 0x6091 = 100/1) and
0x606C velocity actual is in increments per second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import canopen.objectdictionary as od
from canopen.objectdictionary import ObjectDictionary, ODArray, ODRecord, ODVariable

from exocore.validation import ConfigError, check_range

# --- CiA 301 communication objects ---------------------------------------------------------
DEVICE_TYPE: Final = 0x1000
ERROR_REGISTER: Final = 0x1001
CYCLE_PERIOD: Final = 0x1006  # [µs] communication cycle period (SYNC interval)
CONSUMER_HEARTBEAT: Final = 0x1016
PRODUCER_HEARTBEAT: Final = 0x1017
IDENTITY: Final = 0x1018
ERROR_BEHAVIOUR: Final = 0x1029
RPDO_COMM: Final = 0x1400  # + n, n = 0..3
RPDO_MAPPING: Final = 0x1600
TPDO_COMM: Final = 0x1800
TPDO_MAPPING: Final = 0x1A00
PDO_COUNT: Final = 4  # RPDO1–4 and TPDO1–4 (the predefined connection set)
PDO_INVALID: Final = 0x8000_0000  # COB-ID bit 31: the PDO does not exist / is not valid

# --- CiA 402 drive objects -------------------------------------------------------------------
ABORT_CONNECTION_OPTION: Final = 0x6007
ERROR_CODE: Final = 0x603F
CONTROLWORD: Final = 0x6040
STATUSWORD: Final = 0x6041
QUICK_STOP_OPTION: Final = 0x605A
MODES_OF_OPERATION: Final = 0x6060
MODES_OF_OPERATION_DISPLAY: Final = 0x6061
POSITION_ACTUAL: Final = 0x6064
VELOCITY_ACTUAL: Final = 0x606C
TARGET_TORQUE: Final = 0x6071
MAX_TORQUE: Final = 0x6072
MOTOR_RATED_CURRENT: Final = 0x6075
MOTOR_RATED_TORQUE: Final = 0x6076
TORQUE_ACTUAL: Final = 0x6077
TORQUE_SLOPE: Final = 0x6087
POSITION_ENCODER_RESOLUTION: Final = 0x608F
GEAR_RATIO: Final = 0x6091
SUPPORTED_DRIVE_MODES: Final = 0x6502

# --- controlword 0x6040 ----------------------------------------------------------------------
CW_SWITCH_ON: Final = 0x0001
CW_ENABLE_VOLTAGE: Final = 0x0002
CW_QUICK_STOP: Final = 0x0004  # active low: 0 = quick stop requested
CW_ENABLE_OPERATION: Final = 0x0008
CW_FAULT_RESET: Final = 0x0080  # acts on its rising edge
CW_HALT: Final = 0x0100
# device-control commands (the values a master writes)
CMD_SHUTDOWN: Final = 0x0006  # transitions 2, 6, 8
CMD_SWITCH_ON: Final = 0x0007  # 3, 5
CMD_ENABLE_OPERATION: Final = 0x000F  # 4, 16 (and 3 + 4 from READY TO SWITCH ON)
CMD_DISABLE_VOLTAGE: Final = 0x0000  # 7, 9, 10, 12
CMD_QUICK_STOP: Final = 0x0002  # 11 (7, 10 from the lower states)
CMD_FAULT_RESET: Final = 0x0080  # 15, after a word with bit 7 clear


def controlword_command(cw: int) -> str:
    """The device-control command a controlword encodes (CiA 402 command table; bit 7 is
    handled separately as an edge): one of ``disable voltage``, ``quick stop``, ``shutdown``,
    ``switch on``, ``enable operation``."""
    if not cw & CW_ENABLE_VOLTAGE:
        return "disable voltage"
    if not cw & CW_QUICK_STOP:
        return "quick stop"
    if not cw & CW_SWITCH_ON:
        return "shutdown"
    return "enable operation" if cw & CW_ENABLE_OPERATION else "switch on"


# --- statusword 0x6041 -----------------------------------------------------------------------
SW_READY_TO_SWITCH_ON: Final = 0x0001
SW_SWITCHED_ON: Final = 0x0002
SW_OPERATION_ENABLED: Final = 0x0004
SW_FAULT: Final = 0x0008
SW_VOLTAGE_ENABLED: Final = 0x0010
SW_QUICK_STOP: Final = 0x0020  # 1 = quick stop NOT active
SW_SWITCH_ON_DISABLED: Final = 0x0040
SW_WARNING: Final = 0x0080
SW_REMOTE: Final = 0x0200
SW_TARGET_REACHED: Final = 0x0400
SW_INTERNAL_LIMIT: Final = 0x0800
SW_FOLLOWS_COMMAND: Final = 0x1000  # cyclic modes: the drive follows the command value

NOT_READY_TO_SWITCH_ON: Final = "NOT READY TO SWITCH ON"
SWITCH_ON_DISABLED: Final = "SWITCH ON DISABLED"
READY_TO_SWITCH_ON: Final = "READY TO SWITCH ON"
SWITCHED_ON: Final = "SWITCHED ON"
OPERATION_ENABLED: Final = "OPERATION ENABLED"
QUICK_STOP_ACTIVE: Final = "QUICK STOP ACTIVE"
FAULT_REACTION_ACTIVE: Final = "FAULT REACTION ACTIVE"
FAULT: Final = "FAULT"

#: state -> (mask, value) of the statusword; the same pairs as canopen's ``State402.SW_MASK``
STATUSWORD_STATES: Final[dict[str, tuple[int, int]]] = {
    NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    SWITCH_ON_DISABLED: (0x4F, 0x40),
    READY_TO_SWITCH_ON: (0x6F, 0x21),
    SWITCHED_ON: (0x6F, 0x23),
    OPERATION_ENABLED: (0x6F, 0x27),
    QUICK_STOP_ACTIVE: (0x6F, 0x07),
    FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    FAULT: (0x4F, 0x08),
}


def decode_statusword(sw: int) -> str:
    """The state a statusword shows, or ``UNKNOWN``."""
    for state, (mask, value) in STATUSWORD_STATES.items():
        if sw & mask == value:
            return state
    return "UNKNOWN"


# --- modes of operation 0x6060 / 0x6061 ------------------------------------------------------
MODE_NONE: Final = 0
MODE_PROFILE_TORQUE: Final = 4
MODE_CYCLIC_SYNC_TORQUE: Final = 10
#: 0x6502 bits: profile torque (bit 3), cyclic synchronous torque (bit 9)
SUPPORTED_MODE_BITS: Final[dict[int, int]] = {MODE_PROFILE_TORQUE: 0x0008,
                                              MODE_CYCLIC_SYNC_TORQUE: 0x0200}
TORQUE_MODES: Final = frozenset(SUPPORTED_MODE_BITS)

# --- option codes ----------------------------------------------------------------------------
#: 0x605A quick stop option code: 0 disable drive function (torque off at once); 1–4 slow down
#: on a ramp / quick-stop ramp / current limit / voltage limit, then SWITCH ON DISABLED; 5–8 the
#: same, staying in QUICK STOP ACTIVE.
QUICK_STOP_OPTIONS: Final = frozenset(range(0, 9))
QUICK_STOP_STAYS: Final = frozenset(range(5, 9))
#: 0x6007 abort connection option code (heartbeat lost): 0 no action, 1 fault, 2 disable
#: voltage, 3 quick stop.
ABORT_NO_ACTION: Final = 0
ABORT_FAULT: Final = 1
ABORT_DISABLE_VOLTAGE: Final = 2
ABORT_QUICK_STOP: Final = 3
#: 0x1029:1 error behaviour on a communication error: 0 pre-operational (if operational),
#: 1 no change, 2 stopped.
ERROR_BEHAVIOUR_PRE_OPERATIONAL: Final = 0
ERROR_BEHAVIOUR_NO_CHANGE: Final = 1
ERROR_BEHAVIOUR_STOPPED: Final = 2

# --- EMCY ------------------------------------------------------------------------------------
EMCY_RESET: Final = 0x0000
EMCY_OUTPUT_OVERCURRENT: Final = 0x2310
EMCY_HEARTBEAT: Final = 0x8130
EMCY_RPDO_TIMEOUT: Final = 0x8250
#: error register 0x1001 bits
ERR_GENERIC: Final = 0x01
ERR_CURRENT: Final = 0x02
ERR_VOLTAGE: Final = 0x04
ERR_TEMPERATURE: Final = 0x08
ERR_COMMUNICATION: Final = 0x10
ERR_PROFILE: Final = 0x20
ERR_MANUFACTURER: Final = 0x80

EMCY_TEXTS: Final[dict[int, str]] = {
    0x0000: "error reset or no error",
    0x1000: "generic error",
    0x2300: "output current",
    0x2310: "continuous over-current",
    0x2320: "short circuit / earth leakage",
    0x3210: "DC link over-voltage",
    0x3220: "DC link under-voltage",
    0x4210: "excess device temperature",
    0x5000: "device hardware",
    0x7300: "sensor",
    0x7305: "incremental sensor 1 fault",
    0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN in error passive mode",
    0x8130: "life guard or heartbeat error",
    0x8140: "recovered from bus off",
    0x8250: "RPDO timeout",
    0x8611: "following error",
}
_EMCY_CLASSES: Final[dict[int, str]] = {
    0x10: "generic", 0x20: "current", 0x21: "current, device input side",
    0x22: "current inside the device", 0x23: "current, device output side", 0x30: "voltage",
    0x31: "mains voltage", 0x32: "voltage inside the device", 0x33: "output voltage",
    0x40: "temperature", 0x41: "ambient temperature", 0x42: "device temperature",
    0x50: "device hardware", 0x60: "device software", 0x70: "additional modules",
    0x80: "monitoring", 0x81: "communication", 0x82: "protocol error", 0x90: "external error",
    0xF0: "additional functions", 0xFF: "device specific",
}


def emcy_text(code: int) -> str:
    """A short description of an EMCY error code: the exact code if known, else its class."""
    if code in EMCY_TEXTS:
        return EMCY_TEXTS[code]
    cls = _EMCY_CLASSES.get(code >> 8) or _EMCY_CLASSES.get((code >> 8) & 0xF0)
    return f"{cls} error" if cls else "unknown error"


def emcy_register_bit(code: int) -> int:
    """The error-register (0x1001) bit an EMCY code sets, besides the generic bit 0."""
    group = code >> 12
    return {2: ERR_CURRENT, 3: ERR_VOLTAGE, 4: ERR_TEMPERATURE, 8: ERR_COMMUNICATION,
            0xF: ERR_MANUFACTURER}.get(group, 0)


def heartbeat_consumer_value(producer_id: int, timeout_ms: int) -> int:
    """0x1016:n for a producer node-ID and a timeout [ms] (bits 23–16 and 15–0)."""
    check_range("producer_id", producer_id, 1, 127)
    check_range("timeout_ms", timeout_ms, 0, 0xFFFF, "ms")
    return producer_id << 16 | timeout_ms


# --- the FHA-14C-100 -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Fha14cDrive:
    """FHA-14C-100 actuator + a CiA 402 drive's scaling (module docstring: sources).
    Motor-side figures are what the drive's objects hold; output-side ones the joint sees."""

    kt_motor: float = 0.15  # [N·m/A] 15 N·m/A at the output ÷ 100
    gear_ratio: int = 100  # [-] N (0x6091 = N / 1)
    efficiency: float = 0.78  # [-] η = 28 N·m / (15 N·m/A × 2.4 A)
    rated_current: float = 0.85  # [A] allowable continuous current (0x6075, 0x6076's basis)
    max_current: float = 2.4  # [A] maximum current (0x6072's basis)
    peak_torque: float = 28.0  # [N·m] output, maximum torque
    continuous_torque: float = 6.8  # [N·m] output, allowable continuous torque
    max_speed: float = 58.0 * 2.0 * math.pi / 60.0  # [rad/s] output, 58 r/min
    output_inertia: float = 0.20  # [kg·m²] GD²/4 at the output (incremental encoder)
    counts_per_motor_rev: int = 8000  # [-] US200: 2000 p/rev × 4 (quadrature)

    def __post_init__(self) -> None:
        check_range("kt_motor", self.kt_motor, 1e-4, 10.0, "N·m/A")
        check_range("gear_ratio", self.gear_ratio, 1, 1000)
        if not isinstance(self.gear_ratio, int):
            raise ConfigError("gear_ratio",
                              f"gear_ratio must be a whole number, got {self.gear_ratio!r}")
        check_range("efficiency", self.efficiency, 0.05, 1.0)
        check_range("rated_current", self.rated_current, 0.01, 100.0, "A")
        check_range("max_current", self.max_current, self.rated_current, 100.0, "A")
        check_range("peak_torque", self.peak_torque, 0.0, 1000.0, "N·m")
        check_range("continuous_torque", self.continuous_torque, 0.0, self.peak_torque, "N·m")
        check_range("max_speed", self.max_speed, 0.01, 100.0, "rad/s")
        check_range("output_inertia", self.output_inertia, 1e-6, 100.0, "kg·m²")
        check_range("counts_per_motor_rev", self.counts_per_motor_rev, 4, 1 << 24)
        if not isinstance(self.counts_per_motor_rev, int):
            raise ConfigError("counts_per_motor_rev", "counts_per_motor_rev must be a whole "
                              f"number, got {self.counts_per_motor_rev!r}")

    # --- what the drive's objects hold ---
    @property
    def rated_torque_mnm(self) -> int:
        """0x6076 [mN·m] motor rated torque = K_t × I_rated, to the whole mN·m."""
        return round(1000.0 * self.kt_motor * self.rated_current)

    @property
    def rated_current_ma(self) -> int:
        """0x6075 [mA]."""
        return round(1000.0 * self.rated_current)

    @property
    def max_torque_permille(self) -> int:
        """0x6072 [‰ of 0x6076] the current limit as a torque limit."""
        return round(1000.0 * self.max_current / self.rated_current)

    @property
    def counts_per_output_rev(self) -> int:
        return self.counts_per_motor_rev * self.gear_ratio

    # --- scaling ---
    @property
    def output_torque_per_permille(self) -> float:
        """[N·m/‰] output torque of 1 ‰ of 0x6076 (through the gear with η)."""
        return self.rated_torque_mnm * 1e-6 * self.gear_ratio * self.efficiency

    def permille_for(self, tau: float) -> int:
        """0x6071 value [‰] for an output torque τ [N·m] (rounded to the nearest ‰)."""
        return round(tau / self.output_torque_per_permille)

    def torque_for(self, permille: int) -> float:
        """[N·m] output torque of a 0x6071/0x6077 value."""
        return permille * self.output_torque_per_permille

    def position_for(self, counts: int) -> float:
        """[rad] output angle of a 0x6064 value."""
        return counts * 2.0 * math.pi / self.counts_per_output_rev

    def counts_for(self, angle: float) -> int:
        """0x6064 value for an output angle [rad] (floor: an encoder counts whole edges)."""
        return math.floor(angle * self.counts_per_output_rev / (2.0 * math.pi))

    def velocity_for(self, counts_per_s: int) -> float:
        """[rad/s] output speed of a 0x606C value (increments per second)."""
        return counts_per_s * 2.0 * math.pi / self.counts_per_output_rev


#: The paper's actuator on a CiA 402 drive.
FHA_14C_100_DRIVE = Fha14cDrive()

# --- object dictionary -----------------------------------------------------------------------

#: default PDO layout (the drive's power-up mapping): RPDO1 controlword + target torque;
#: TPDO1 statusword + position + torque (8 bytes); TPDO2 velocity. All synchronous (type 1).
RPDO1_MAPPING: Final = ((CONTROLWORD, 16), (TARGET_TORQUE, 16))
TPDO1_MAPPING: Final = ((STATUSWORD, 16), (POSITION_ACTUAL, 32), (TORQUE_ACTUAL, 16))
TPDO2_MAPPING: Final = ((VELOCITY_ACTUAL, 32),)
SYNCHRONOUS: Final = 1  # PDO transmission type: every SYNC


def _var(name: str, index: int, subindex: int, data_type: int, access: str,
         default: int | None = None, mappable: bool = False) -> ODVariable:
    var = ODVariable(name, index, subindex)
    var.data_type = data_type
    var.access_type = access
    var.default = default
    var.pdo_mappable = mappable
    return var


def _record(name: str, index: int, members: list[ODVariable]) -> ODRecord:
    rec = ODRecord(name, index)
    rec.add_member(_var("Highest sub-index supported", index, 0, od.UNSIGNED8, "const",
                        max(m.subindex for m in members)))
    for m in members:
        rec.add_member(m)
    return rec


def _pdo_records(odict: ObjectDictionary, node_id: int, receive: bool) -> None:
    comm, mapping = (RPDO_COMM, RPDO_MAPPING) if receive else (TPDO_COMM, TPDO_MAPPING)
    defaults = {0: RPDO1_MAPPING} if receive else {0: TPDO1_MAPPING, 1: TPDO2_MAPPING}
    kind = "receive" if receive else "transmit"
    for n in range(PDO_COUNT):
        cob = (0x200 if receive else 0x180) + 0x100 * n + node_id
        entries = defaults.get(n, ())
        if not entries:
            cob |= PDO_INVALID
        members = [_var("COB-ID", comm + n, 1, od.UNSIGNED32, "rw", cob),
                   _var("Transmission type", comm + n, 2, od.UNSIGNED8, "rw", SYNCHRONOUS),
                   _var("Inhibit time", comm + n, 3, od.UNSIGNED16, "rw", 0),
                   _var("Event timer", comm + n, 5, od.UNSIGNED16, "rw", 0)]
        if not receive:
            members.append(_var("SYNC start value", comm + n, 6, od.UNSIGNED8, "rw", 0))
        odict.add_object(_record(f"{kind} PDO {n + 1} communication parameter", comm + n,
                                 members))
        rec = ODRecord(f"{kind} PDO {n + 1} mapping parameter", mapping + n)
        rec.add_member(_var("Number of mapped objects", mapping + n, 0, od.UNSIGNED8, "rw",
                            len(entries)))
        for k in range(8):
            value = entries[k][0] << 16 | entries[k][1] if k < len(entries) else 0
            rec.add_member(_var(f"Mapped object {k + 1}", mapping + n, k + 1, od.UNSIGNED32,
                                "rw", value))
        odict.add_object(rec)


def build_object_dictionary(node_id: int,
                            drive: Fha14cDrive = FHA_14C_100_DRIVE) -> ObjectDictionary:
    """The standard objects of a CiA 402 torque drive for ``node_id`` (1–127), with the
    defaults of ``drive`` and the default PDO layout above. Built in code: these are the same
    on every CiA 402 drive, so the host never needs a vendor EDS to address them."""
    check_range("node_id", node_id, 1, 127)
    odict = ObjectDictionary()
    odict.node_id = node_id
    add = odict.add_object
    add(_var("Device type", DEVICE_TYPE, 0, od.UNSIGNED32, "ro", 0x0002_0192))  # 402, servo
    add(_var("Error register", ERROR_REGISTER, 0, od.UNSIGNED8, "ro", 0, mappable=True))
    add(_var("Communication cycle period", CYCLE_PERIOD, 0, od.UNSIGNED32, "rw", 0))
    hb = ODArray("Consumer heartbeat time", CONSUMER_HEARTBEAT)
    hb.add_member(_var("Number of entries", CONSUMER_HEARTBEAT, 0, od.UNSIGNED8, "const", 1))
    hb.add_member(_var("Consumer heartbeat time 1", CONSUMER_HEARTBEAT, 1, od.UNSIGNED32,
                       "rw", 0))
    add(hb)
    add(_var("Producer heartbeat time", PRODUCER_HEARTBEAT, 0, od.UNSIGNED16, "rw", 0))
    add(_record("Identity object", IDENTITY, [
        _var("Vendor-ID", IDENTITY, 1, od.UNSIGNED32, "ro", 0),
        _var("Product code", IDENTITY, 2, od.UNSIGNED32, "ro", 0x0014_C100),
        _var("Revision number", IDENTITY, 3, od.UNSIGNED32, "ro", 1),
        _var("Serial number", IDENTITY, 4, od.UNSIGNED32, "ro", 0)]))
    add(_record("Error behaviour", ERROR_BEHAVIOUR, [
        _var("Communication error", ERROR_BEHAVIOUR, 1, od.UNSIGNED8, "rw",
             ERROR_BEHAVIOUR_PRE_OPERATIONAL)]))
    _pdo_records(odict, node_id, receive=True)
    _pdo_records(odict, node_id, receive=False)
    add(_var("Abort connection option code", ABORT_CONNECTION_OPTION, 0, od.INTEGER16, "rw",
             ABORT_QUICK_STOP))
    add(_var("Error code", ERROR_CODE, 0, od.UNSIGNED16, "ro", 0, mappable=True))
    add(_var("Controlword", CONTROLWORD, 0, od.UNSIGNED16, "rw", 0, mappable=True))
    add(_var("Statusword", STATUSWORD, 0, od.UNSIGNED16, "ro", 0, mappable=True))
    add(_var("Quick stop option code", QUICK_STOP_OPTION, 0, od.INTEGER16, "rw", 0))
    add(_var("Modes of operation", MODES_OF_OPERATION, 0, od.INTEGER8, "rw", MODE_NONE,
             mappable=True))
    add(_var("Modes of operation display", MODES_OF_OPERATION_DISPLAY, 0, od.INTEGER8, "ro",
             MODE_NONE, mappable=True))
    add(_var("Position actual value", POSITION_ACTUAL, 0, od.INTEGER32, "ro", 0,
             mappable=True))
    add(_var("Velocity actual value", VELOCITY_ACTUAL, 0, od.INTEGER32, "ro", 0,
             mappable=True))
    add(_var("Target torque", TARGET_TORQUE, 0, od.INTEGER16, "rw", 0, mappable=True))
    add(_var("Max torque", MAX_TORQUE, 0, od.UNSIGNED16, "rw", drive.max_torque_permille,
             mappable=True))
    add(_var("Motor rated current", MOTOR_RATED_CURRENT, 0, od.UNSIGNED32, "rw",
             drive.rated_current_ma))
    add(_var("Motor rated torque", MOTOR_RATED_TORQUE, 0, od.UNSIGNED32, "rw",
             drive.rated_torque_mnm))
    add(_var("Torque actual value", TORQUE_ACTUAL, 0, od.INTEGER16, "ro", 0, mappable=True))
    add(_var("Torque slope", TORQUE_SLOPE, 0, od.UNSIGNED32, "rw", 10_000))  # ‰/s
    res = ODArray("Position encoder resolution", POSITION_ENCODER_RESOLUTION)
    res.add_member(_var("Number of entries", POSITION_ENCODER_RESOLUTION, 0, od.UNSIGNED8,
                        "const", 2))
    res.add_member(_var("Encoder increments", POSITION_ENCODER_RESOLUTION, 1, od.UNSIGNED32,
                        "ro", drive.counts_per_motor_rev))
    res.add_member(_var("Motor revolutions", POSITION_ENCODER_RESOLUTION, 2, od.UNSIGNED32,
                        "ro", 1))
    add(res)
    gear = ODArray("Gear ratio", GEAR_RATIO)
    gear.add_member(_var("Number of entries", GEAR_RATIO, 0, od.UNSIGNED8, "const", 2))
    gear.add_member(_var("Motor revolutions", GEAR_RATIO, 1, od.UNSIGNED32, "ro",
                         drive.gear_ratio))
    gear.add_member(_var("Shaft revolutions", GEAR_RATIO, 2, od.UNSIGNED32, "ro", 1))
    add(gear)
    add(_var("Supported drive modes", SUPPORTED_DRIVE_MODES, 0, od.UNSIGNED32, "const",
             sum(SUPPORTED_MODE_BITS.values())))
    return odict
