"""The board's register map, defined once: the gateware's register file, the host's names, the
twin and ``docs/registers.md`` are all derived from :data:`REGISTERS`.

Registers are 32-bit words at word addresses. A register wider than 32 bits takes consecutive
addresses, least significant word first; reading its first word latches the others, so a burst
read from the first word is atomic (one latch is shared by all wide registers: read each wide
register first word first, without reading another wide register in between). Access:

* ``ro``  status from the gateware; writes are ignored (acknowledged, no effect);
* ``rw``  configuration held in the register file, read back as written;
* ``cmd`` write-only command bits: writing 1 to a bit pulses it for one clock cycle; reads 0.

A register whose value is made of parts has named bitfields (:class:`Field`): the gateware
composes its status words from them, and the host and the twin use :meth:`Register.unpack` and
:meth:`Register.pack` instead of shifting by hand. Bits outside every field read 0. The single
bits of COMMAND, FAULT_STATUS and BOARD_FLAGS are the flags :class:`Command`, :class:`FaultBit`
and :class:`BoardFlag`.

``python -m contract.registers > docs/registers.md`` writes the register map's documentation.
"""

import enum
from dataclasses import dataclass

from .accumulator import ACC_FLAG_NAMES, N_WIDTH
from .params import ERROR_COUNTER_WIDTH, TURNS_WIDTH

__all__ = ["Access", "Field", "Register", "RegisterMap", "REGISTERS", "MAGIC", "GATEWARE_VERSION",
           "Command", "FaultBit", "BoardFlag", "registers_markdown"]

#: Value of the MAGIC register: "NFRG" in ASCII.
MAGIC = 0x4E46_5247
#: Version of the gateware's register-level behaviour (major << 16 | minor).
GATEWARE_VERSION = (0 << 16) | 2


class Access(enum.Enum):
    RO = "ro"
    RW = "rw"
    CMD = "cmd"


@dataclass(frozen=True)
class Field:
    """Bits ``offset .. offset + width - 1`` of a register, unsigned."""
    name: str
    offset: int
    width: int
    doc: str

    @property
    def bits(self):
        """The bit range as the docs write it: ``[hi:lo]``, or ``[n]`` for one bit."""
        hi = self.offset + self.width - 1
        return f"[{hi}:{self.offset}]" if self.width > 1 else f"[{self.offset}]"


@dataclass(frozen=True)
class Register:
    """One register: ``width`` bits at word ``address`` (allocated by :class:`RegisterMap`), its
    bitfields in ``fields`` (lowest first)."""
    name: str
    width: int
    access: Access
    doc: str
    unit: str = ""
    reset: int = 0
    signed: bool = False
    address: int = -1
    fields: tuple = ()

    @property
    def words(self):
        return (self.width + 31) // 32

    @property
    def description(self):
        """``doc`` followed by the bitfields, as docs/registers.md shows them."""
        parts = ", ".join(f"{f.bits} {f.doc}" for f in self.fields)
        if not parts:
            return self.doc
        return f"{self.doc}: {parts}" if self.doc else parts

    def field(self, name):
        """The :class:`Field` called ``name``."""
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"register {self.name} has no field {name!r}")

    def unpack(self, value):
        """The bitfields of ``value`` as a dict of field names to ints."""
        return {f.name: (value >> f.offset) & ((1 << f.width) - 1) for f in self.fields}

    def pack(self, **values):
        """The register value with the named bitfields set (absent fields are 0); a value that
        does not fit its field is a ValueError, an unknown name a KeyError."""
        unknown = set(values) - {f.name for f in self.fields}
        if unknown:
            raise KeyError(f"register {self.name} has no fields {sorted(unknown)}")
        word = 0
        for f in self.fields:
            v = int(values.get(f.name, 0))
            if not 0 <= v < 1 << f.width:
                raise ValueError(f"{self.name}.{f.name} = {v} does not fit {f.width} bits")
            word |= v << f.offset
        return word

    def _check_fields(self):
        names, used = set(), 0
        for f in self.fields:
            if f.name in names:
                raise ValueError(f"register {self.name}: field {f.name} defined twice")
            names.add(f.name)
            if f.width < 1 or f.offset < 0 or f.offset + f.width > self.width:
                raise ValueError(f"register {self.name}: field {f.name} {f.bits} outside "
                                 f"{self.width} bits")
            mask = ((1 << f.width) - 1) << f.offset
            if used & mask:
                raise ValueError(f"register {self.name}: field {f.name} overlaps another")
            used |= mask
        if list(self.fields) != sorted(self.fields, key=lambda f: f.offset):
            raise ValueError(f"register {self.name}: fields not in bit order")


class Command(enum.IntFlag):
    """Bits of the COMMAND register."""
    CLEAR_ERRORS = 1 << 0      #: clear the decoders' sticky error flags
    BIAS_START = 1 << 1        #: start the bias sequencer (forward)
    BIAS_STOP = 1 << 2         #: stop the bias motor
    PLAT_GO = 1 << 3           #: start a platform move to PLAT_TARGET
    PLAT_STOP = 1 << 4         #: stop the platform
    CLEAR_FAULTS = 1 << 5      #: clear sequencer and motion faults
    ACC_START = 1 << 6         #: start a new accumulator dwell at the next mark


class FaultBit(enum.IntFlag):
    """Bits of FAULT_STATUS (and of the FAULT frame's body)."""
    BIAS_FAULT = 1 << 0        #: the bias sequencer is in FAULT
    PLAT_FAULT = 1 << 1        #: the platform motion controller is in FAULT
    ESTOP = 1 << 2             #: the e-stop input is active (level)
    PLAT_DRIVE = 1 << 3        #: the platform drive-fault input is active (level)
    BIAS_DRIVE = 1 << 4        #: the bias drive-fault input is active (level)
    RECORD_LOST = 1 << 5       #: a record was lost since the last FAULT frame


class BoardFlag(enum.IntFlag):
    """Bits of BOARD_FLAGS."""
    SIMULATED = 1 << 0         #: the board is the twin's model, not hardware
    RTL = 1 << 1               #: the board is the gateware running in a simulator
    SELFTEST = 1 << 2          #: the instrument emulated on the board itself (contract.selftest)


R = Register
A = Access
F = Field
_DEFS = (
    # identification
    R("MAGIC", 32, A.RO, "constant 0x4E465247 ('NFRG')", reset=MAGIC),
    R("PROTOCOL_VERSION", 32, A.RO, "version of the framed protocol (contract.protocol)"),
    R("GATEWARE_VERSION", 32, A.RO, "version of the gateware, major << 16 | minor", reset=GATEWARE_VERSION),
    R("BUILD_HASH", 64, A.RO, "first 64 bits of the SHA-256 of the design (see hdl.build)"),
    R("CLOCK_HZ", 32, A.RO, "system clock frequency", "Hz"),
    R("BOARD_FLAGS", 32, A.RO, "BoardFlag bits: simulated, RTL, self-test"),
    # commands
    R("COMMAND", 32, A.CMD, "Command bits, each a one-cycle pulse"),
    # acquisition core
    R("BIAS_CPR", 24, A.RW, "bias-table encoder counts per revolution (x4)", "counts", reset=16384),
    R("MARK_POS", 24, A.RW, "mark position within the revolution, counts from the index", "counts"),
    R("STREAM_CTRL", 1, A.RW, "", fields=(
        F("enable", 0, 1, "send each record as a RECORD frame as it is latched"),)),
    R("TIMEBASE", 64, A.RO, "system clock ticks since reset", "ticks"),
    R("RLG_COUNT", 32, A.RO, "live RLG count", "counts", signed=True),
    R("BIAS_COUNT", 32, A.RO, "live bias-encoder count", "counts", signed=True),
    R("PLAT_COUNT", 32, A.RO, "live platform-encoder count (0 at its first index)", "counts", signed=True),
    R("DECODER_ERRORS", 32, A.RO, "illegal transitions, wrapping", fields=(
        F("rlg", 0, ERROR_COUNTER_WIDTH, "RLG"),
        F("bias", 16, ERROR_COUNTER_WIDTH, "bias encoder"))),
    R("PLAT_ERRORS", 16, A.RO, "illegal platform-encoder transitions, wrapping"),
    R("CORE_STATUS", 32, A.RO, "", fields=(
        F("error_flags", 0, 3, "sticky decoder errors (RLG, bias, platform)"),
        F("index_seen", 3, 1, "bias index seen"),
        F("plat_homed", 4, 1, "platform homed"),
        F("fifo_level", 8, 8, "records waiting in the FIFO"))),
    R("BIAS_PHASE", 24, A.RO, "bias-table phase, counts from the index", "counts"),
    R("SEQ", 32, A.RO, "sequence number the next mark will get"),
    R("LOST_TOTAL", 32, A.RO, "records lost to a full FIFO since reset, wrapping", "records"),
    # bias sequencer
    R("BIAS_TURNS", 8, A.RW, "revolutions per direction between reversals", "turns", reset=8),
    R("BIAS_MARK_TIMEOUT", 32, A.RW, "fault when no mark arrives for this long while running (0: never)",
      "ticks"),
    R("BIAS_STATUS", 32, A.RO, "", fields=(
        F("state", 0, 3, "SeqState"),
        F("turn", 8, TURNS_WIDTH, "turn in this direction"),
        F("fault", 16, 1, "fault"),
        F("fault_cause", 17, 3, "fault cause (mark timeout, e-stop, drive fault)"),
        F("motor_en", 20, 1, "motor enable"),
        F("motor_dir", 21, 1, "motor direction"))),
    R("BIAS_REVERSALS", 16, A.RO, "reversals since reset, wrapping"),
    # platform motion
    R("PLAT_TARGET", 32, A.RW, "target platform-encoder position", "counts", signed=True),
    R("PLAT_MOVE_STEPS", 32, A.RW, "open-loop steps of the main move, sign = direction", "steps", signed=True),
    R("PLAT_V_MAX", 32, A.RW, "cruise step rate, steps per tick x 2^32", "steps/tick/2^32"),
    R("PLAT_V_APPROACH", 32, A.RW, "final-approach step rate, steps per tick x 2^32", "steps/tick/2^32"),
    R("PLAT_ACCEL", 32, A.RW, "step-rate change per tick, steps per tick^2 x 2^48", "steps/tick^2/2^48"),
    R("PLAT_TOLERANCE", 16, A.RW, "settled when |target - position| <= this", "counts", reset=2),
    R("PLAT_SETTLE", 32, A.RW, "time within tolerance before settled", "ticks"),
    R("PLAT_TIMEOUT", 32, A.RW, "fault when a move has not settled after this long (0: never)", "ticks"),
    R("PLAT_FOLLOW_STEPS", 16, A.RW, "fault after this many steps without an encoder change (0: never)",
      "steps"),
    R("PLAT_CONFIG", 1, A.RW, "", fields=(
        F("dir_invert", 0, 1, "the encoder counts up when dir is low"),)),
    R("PLAT_STATUS", 32, A.RO, "", fields=(
        F("state", 0, 4, "MotionState"),
        F("moving", 4, 1, "moving"),
        F("settled", 5, 1, "settled"),
        F("fault", 6, 1, "fault"),
        F("fault_cause", 8, 4, "fault cause (timeout, not following, e-stop, drive fault)"),
        F("enable", 12, 1, "enable"),
        F("dir", 13, 1, "dir"))),
    R("PLAT_ERROR", 32, A.RO, "target - position", "counts", signed=True),
    R("PLAT_STEPS", 32, A.RO, "steps issued in the current move", "steps"),
    # moving-average accumulator
    R("ACC_N", 9, A.RW, "samples per dwell N", "samples", reset=48),
    R("ACC_M", 9, A.RW, "moving-average start points M (1..N)", "samples", reset=16),
    R("ACC_K", 48, A.RW, "RLG counts per bias-table revolution, 16 fractional bits", "counts/2^16",
      signed=True),
    R("ACC_STATUS", 32, A.RO, "", fields=(
        F("busy", 0, 1, "busy"),
        F("done", 1, 1, "done"),
        F("count", 2, N_WIDTH, "samples taken"),
        F("flags", 16, len(ACC_FLAG_NAMES), "flags, from bit 16: " + " ".join(ACC_FLAG_NAMES)))),
    R("ACC_FIRST_SEQ", 32, A.RO, "sequence number of the dwell's first mark (sample point 0)"),
    R("ACC_SUM_A", 96, A.RO, "sum of the input increments C_N", "counts/2^16", signed=True),
    R("ACC_SUM_D", 96, A.RO, "sum of the durations D_N", "ticks"),
    R("ACC_START_A", 96, A.RO, "sum of C_0..C_(M-1)", "counts/2^16", signed=True),
    R("ACC_END_A", 96, A.RO, "sum of C_(N-M+1)..C_N", "counts/2^16", signed=True),
    R("ACC_START_D", 96, A.RO, "sum of D_0..D_(M-1)", "ticks"),
    R("ACC_END_D", 96, A.RO, "sum of D_(N-M+1)..D_N", "ticks"),
    # faults and inputs
    R("FAULT_STATUS", 32, A.RO, "FaultBit bits"),
    # link
    R("LINK_FRAMES_OK", 32, A.RO, "good frames received, wrapping", "frames"),
    R("LINK_CRC_ERRORS", 32, A.RO, "frames dropped for a bad CRC, wrapping", "frames"),
    R("LINK_FRAMING_ERRORS", 32, A.RO, "frames dropped as too short, too long or badly escaped", "frames"),
    R("LINK_UART_ERRORS", 32, A.RO, "wrapping", fields=(
        F("frame_errors", 0, 16, "UART bytes with a bad stop bit"),
        F("overruns", 16, 16, "bytes lost to overrun"))),
    R("LINK_ERROR_RESPONSES", 32, A.RO, "ERROR responses sent (unknown command, bad length, ...)", "frames"),
    R("LINK_BUSY_DROPS", 32, A.RO, "good commands dropped because a response was still being sent",
      "frames"),
    R("LINK_RESENDS", 32, A.RO, "WRITEs with the tag of the last command: acknowledged, not "
      "executed again, wrapping", "frames"),
)
del R, A, F


class RegisterMap:
    """Registers with their word addresses allocated in order (wide registers take several)."""

    def __init__(self, defs):
        self._regs = {}
        address = 0
        for reg in defs:
            if reg.name in self._regs:
                raise ValueError(f"register {reg.name} defined twice")
            if not 1 <= reg.width <= 128:
                raise ValueError(f"register {reg.name}: width {reg.width}")
            reg._check_fields()
            self._regs[reg.name] = Register(**{**reg.__dict__, "address": address})
            address += reg.words
        self.size = address

    def __getitem__(self, name):
        return self._regs[name]

    def __iter__(self):
        return iter(self._regs.values())

    def __contains__(self, name):
        return name in self._regs

    def at(self, address):
        """(register, word index) at a word address, or None."""
        for reg in self._regs.values():
            if reg.address <= address < reg.address + reg.words:
                return reg, address - reg.address
        return None


REGISTERS = RegisterMap(_DEFS)


def registers_markdown(regs=REGISTERS):
    """The text of docs/registers.md."""
    lines = [
        "# Register map",
        "",
        "Generated from `contract/registers.py` by `python -m contract.registers > docs/registers.md`;",
        "a test checks that this file is up to date. Word addresses; registers wider than 32 bits take",
        "consecutive words, least significant first, and reading the first word latches the others.",
        "",
        "| address | name | bits | access | reset | unit | description |",
        "|---|---|---|---|---|---|---|",
    ]
    for reg in regs:
        addr = f"0x{reg.address:03x}" + (f"–0x{reg.address + reg.words - 1:03x}" if reg.words > 1 else "")
        kind = ("s" if reg.signed else "u") + str(reg.width)
        lines.append(f"| {addr} | `{reg.name}` | {kind} | {reg.access.value} | 0x{reg.reset:x} | "
                     f"{reg.unit} | {reg.description} |")
    lines += ["", "## Bitfields", "",
              "Field names for `Register.unpack` / `Register.pack` (`contract.registers`).", ""]
    lines += [f"- `{reg.name}`: " + ", ".join(f"`{f.name}` {f.bits}" for f in reg.fields)
              for reg in regs if reg.fields]
    lines += ["", "## Command bits (`COMMAND`)", ""]
    lines += [f"- bit {c.value.bit_length() - 1}: `{c.name}`" for c in Command]
    lines += ["", "## Fault bits (`FAULT_STATUS`, FAULT frames)", ""]
    lines += [f"- bit {f.value.bit_length() - 1}: `{f.name}`" for f in FaultBit]
    lines += ["", "## Board flags (`BOARD_FLAGS`)", ""]
    lines += [f"- bit {f.value.bit_length() - 1}: `{f.name}`" for f in BoardFlag]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(registers_markdown(), end="")
