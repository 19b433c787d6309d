"""What the board's register values mean to the host, for :mod:`host.board`: the typed values
the board API takes and returns (:class:`BoardInfo`, :class:`PlatformProfile`,
:class:`AccResult`), register words to and from values, the exception for a FAULT_STATUS value,
and the status summary decoded from a register snapshot. No I/O here: :class:`host.board.Board`
reads and writes, this module decodes and encodes.
"""

from dataclasses import dataclass

from contract.accumulator import FRAC_BITS
from contract.states import MotionState, SeqState
from contract.registers import REGISTERS, FaultBit

from .errors import DeviceFault, BiasFault, PlatformFault, EStop, RecordLoss, LinkLost

__all__ = ["BoardInfo", "PlatformProfile", "AccResult", "fault_error", "board_reset",
           "reg_value", "reg_words", "STATUS_READS", "status_summary"]

_R = REGISTERS


@dataclass(frozen=True)
class BoardInfo:
    """What :meth:`Board.identify` read."""
    url: str
    magic: int
    protocol_version: int
    gateware_version: tuple      # (major, minor)
    build_hash: int
    clock_hz: int
    simulated: bool
    rtl: bool
    #: the instrument is emulated on the board itself (``VARIANT=selftest``, host.selftest)
    selftest: bool = False


@dataclass(frozen=True)
class PlatformProfile:
    """Platform move profile in SI-like units (converted with the board clock)."""
    v_max: float                 #: cruise step rate, steps/s
    v_approach: float            #: final-approach step rate, steps/s
    accel: float                 #: step-rate change, steps/s^2
    steps_per_count: float       #: motor steps per platform-encoder count
    tolerance: int = 2           #: settled within this many counts
    settle: float = 0.1          #: time within tolerance before settled, s
    timeout: float = 30.0        #: fault if not settled after this, s (0: never)
    follow_steps: int = 0        #: fault after this many steps without an encoder change (0: never)
    dir_invert: bool = False     #: the encoder counts up when dir is low


@dataclass(frozen=True)
class AccResult:
    """The accumulator's registers: sums in counts * 2**16 (``*_a``) and ticks (``*_d``)."""
    busy: bool
    done: bool
    count: int
    flags: dict
    first_seq: int
    sum_a: int
    sum_d: int
    start_a: int
    end_a: int
    start_d: int
    end_d: int

    @property
    def ordinary_rate(self):
        """Eq. 9: mean input rate, RLG counts per tick."""
        return self.sum_a / (1 << FRAC_BITS) / self.sum_d

    @property
    def moving_rate(self):
        """Eq. 11: moving-average input rate, RLG counts per tick."""
        return (self.end_a - self.start_a) / (1 << FRAC_BITS) / (self.end_d - self.start_d)


def fault_error(status, detail=""):
    """The exception for a FAULT_STATUS value (most severe cause first)."""
    names = [bit.name for bit in FaultBit if status & bit]
    text = f"board fault: {', '.join(names) or 'none'}" + (f" ({detail})" if detail else "")
    if status & FaultBit.ESTOP:
        cls = EStop
    elif status & (FaultBit.PLAT_FAULT | FaultBit.PLAT_DRIVE):
        cls = PlatformFault
    elif status & (FaultBit.BIAS_FAULT | FaultBit.BIAS_DRIVE):
        cls = BiasFault
    elif status & FaultBit.RECORD_LOST:
        cls = RecordLoss
    else:
        cls = DeviceFault
    return cls(text, status=status)


def board_reset(why):
    """The LinkLost for a board that restarted under the host (``why``: how it showed)."""
    return LinkLost(f"the board restarted under the host: {why}",
                    hint="check the board's power and reset line; its configuration and the "
                         "running measurement are gone: run again")


# --- register words ----------------------------------------------------------------------------

def _signed(value, width):
    return value - (1 << width) if value >> (width - 1) else value


def reg_value(reg, words):
    """Value of register ``reg`` from its 32-bit ``words``, least significant first
    (sign-extended if it is signed)."""
    value = sum(w << (32 * k) for k, w in enumerate(words)) & ((1 << reg.width) - 1)
    return _signed(value, reg.width) if reg.signed else value


def reg_words(reg, value):
    """The 32-bit words, least significant first, that write ``value`` to register ``reg``;
    ValueError if it does not fit the register's width (and signedness)."""
    lo, hi = (-(1 << (reg.width - 1)), (1 << (reg.width - 1)) - 1) if reg.signed else \
             (0, (1 << reg.width) - 1)
    if not lo <= value <= hi:
        raise ValueError(f"{reg.name} = {value} does not fit {reg.width} bits")
    value &= (1 << reg.width) - 1
    return [(value >> (32 * k)) & 0xFFFF_FFFF for k in range(reg.words)]


# --- status summary ----------------------------------------------------------------------------

#: The register groups :meth:`host.board.Board.status` reads, one
#: :meth:`~host.board.Board.read_regs` each.
STATUS_READS = (
    ("TIMEBASE", "RLG_COUNT", "BIAS_COUNT", "PLAT_COUNT", "DECODER_ERRORS", "PLAT_ERRORS",
     "CORE_STATUS", "BIAS_PHASE", "SEQ", "LOST_TOTAL"),
    ("BIAS_TURNS", "BIAS_STATUS", "BIAS_REVERSALS"),
    ("PLAT_TARGET", "PLAT_STATUS", "PLAT_ERROR", "PLAT_STEPS"),
    ("ACC_N", "ACC_M", "ACC_STATUS", "ACC_FIRST_SEQ"),
    ("FAULT_STATUS", "LINK_FRAMES_OK", "LINK_CRC_ERRORS", "LINK_FRAMING_ERRORS",
     "LINK_UART_ERRORS", "LINK_ERROR_RESPONSES", "LINK_BUSY_DROPS", "LINK_RESENDS"),
)


def _enum_name(enum, value):
    try:
        return enum(value).name
    except ValueError:
        return str(value)


def status_summary(v, info, clock_hz, host_link):
    """The board's state as a JSON-friendly dict, from ``v`` (``{name: value}`` of every
    register in :data:`STATUS_READS`), its :class:`BoardInfo` (or None), its clock and the host
    link's counters."""
    bias, plat, core, acc, errors = (
        _R[name].unpack(v[name]) for name in ("BIAS_STATUS", "PLAT_STATUS", "CORE_STATUS",
                                              "ACC_STATUS", "DECODER_ERRORS"))
    return {
        "board": None if info is None else {
            "url": info.url, "gateware_version": "%d.%d" % info.gateware_version,
            "build_hash": f"{info.build_hash:016x}", "clock_hz": info.clock_hz,
            "simulated": info.simulated, "rtl": info.rtl},
        "time_s": v["TIMEBASE"] / clock_hz,
        "core": {"rlg_count": v["RLG_COUNT"], "bias_count": v["BIAS_COUNT"],
                 "bias_phase": v["BIAS_PHASE"], "seq": v["SEQ"], "lost_total": v["LOST_TOTAL"],
                 "decoder_errors": {"rlg": errors["rlg"], "bias": errors["bias"],
                                    "platform": v["PLAT_ERRORS"]},
                 "sticky_errors": core["error_flags"],
                 "bias_index_seen": bool(core["index_seen"]),
                 "platform_homed": bool(core["plat_homed"]), "fifo_level": core["fifo_level"]},
        "bias": {"state": _enum_name(SeqState, bias["state"]), "turn": bias["turn"],
                 "turns": v["BIAS_TURNS"], "fault": bool(bias["fault"]),
                 "fault_cause": bias["fault_cause"], "motor_enable": bool(bias["motor_en"]),
                 "motor_dir": bias["motor_dir"], "reversals": v["BIAS_REVERSALS"]},
        "platform": {"state": _enum_name(MotionState, plat["state"]),
                     "position": v["PLAT_COUNT"], "target": v["PLAT_TARGET"],
                     "error": v["PLAT_ERROR"], "steps": v["PLAT_STEPS"],
                     "moving": bool(plat["moving"]), "settled": bool(plat["settled"]),
                     "fault": bool(plat["fault"]), "fault_cause": plat["fault_cause"],
                     "enable": bool(plat["enable"])},
        "accumulator": {"n": v["ACC_N"], "m": v["ACC_M"], "busy": bool(acc["busy"]),
                        "done": bool(acc["done"]), "count": acc["count"],
                        "first_seq": v["ACC_FIRST_SEQ"]},
        "faults": [bit.name for bit in FaultBit if v["FAULT_STATUS"] & bit],
        "board_link": {"frames_ok": v["LINK_FRAMES_OK"], "crc_errors": v["LINK_CRC_ERRORS"],
                       "framing_errors": v["LINK_FRAMING_ERRORS"],
                       "uart_errors": v["LINK_UART_ERRORS"],
                       "error_responses": v["LINK_ERROR_RESPONSES"],
                       "busy_drops": v["LINK_BUSY_DROPS"], "resends": v["LINK_RESENDS"]},
        "host_link": host_link,
    }
