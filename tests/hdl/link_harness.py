"""Test-only design: the protocol engine wired to a real register file whose status registers
read back values the bench can predict (:func:`ro_value`)."""

from amaranth import Module
from amaranth.lib import wiring, stream
from amaranth.lib.wiring import In, Out

from hdl.link import Link, LINK_COUNTERS
from hdl.record import RECORD_LAYOUT
from hdl.regfile import RegisterFile, port_name
from contract.registers import REGISTERS, Access


def ro_value(reg):
    """The value the harness feeds a read-only register: a pattern of its address and width."""
    v = 0
    for k in range(reg.words):
        v |= ((0xA5000000 | (reg.address << 8) | k) & 0xFFFF_FFFF) << (32 * k)
    return v & ((1 << reg.width) - 1)


#: The identification registers, constants in the board (hdl.instrument).
CONSTANTS = ("MAGIC", "PROTOCOL_VERSION", "GATEWARE_VERSION", "BUILD_HASH", "CLOCK_HZ",
             "BOARD_FLAGS")


class LinkHarness(wiring.Component):
    rx: In(stream.Signature(8))
    tx: Out(stream.Signature(8))
    records: In(stream.Signature(RECORD_LAYOUT))
    fault_event: In(1)
    fault_status: In(32)
    command: Out(32)
    stream_ctrl: Out(1)

    def __init__(self, *, small=False):
        #: ``small``: the iCE40's forms, the link's buffers in one memory, its held bus and
        #: the register file's rw copy with the link's counters in it (hdl.link
        #: ``one_buffer``, ``held_bus``, hdl.regfile ``rw_ram``, ``counters``)
        self.small = small
        super().__init__()

    def elaborate(self, platform):
        m = Module()
        m.submodules.link = link = Link(one_buffer=self.small, held_bus=self.small)
        # the small form keeps the identification words as constants in the rw copy
        constants = {name: ro_value(REGISTERS[name]) for name in CONSTANTS} if self.small else {}
        counted = tuple(LINK_COUNTERS.values()) if self.small else ()
        m.submodules.regs = regs = RegisterFile(rw_ram=self.small, constants=constants,
                                                counters=counted)
        for event, name in LINK_COUNTERS.items():
            if name in counted:
                m.d.comb += getattr(regs, f"{name.lower()}_inc").eq(getattr(link.events, event))
        wiring.connect(m, wiring.flipped(self.rx), link.rx)
        wiring.connect(m, link.tx, wiring.flipped(self.tx))
        wiring.connect(m, wiring.flipped(self.records), link.records)
        m.d.comb += [
            regs.addr.eq(link.addr), regs.r_en.eq(link.r_en), link.r_data.eq(regs.r_data),
            regs.w_en.eq(link.w_en), regs.w_data.eq(link.w_data),
            link.stream_enable.eq(regs.stream_ctrl), link.fault_event.eq(self.fault_event),
            link.fault_status.eq(self.fault_status),
            self.command.eq(regs.command), self.stream_ctrl.eq(regs.stream_ctrl),
        ]
        counters = {"LINK_FRAMES_OK": link.frames_ok, "LINK_CRC_ERRORS": link.crc_errors,
                    "LINK_FRAMING_ERRORS": link.framing_errors,
                    "LINK_ERROR_RESPONSES": link.error_responses, "LINK_BUSY_DROPS": link.busy_drops,
                    "LINK_RESENDS": link.resends}
        for reg in REGISTERS:
            if reg.access is Access.RO and reg.name not in constants and reg.name not in counted:
                value = counters.get(reg.name, ro_value(reg))
                m.d.comb += getattr(regs, port_name(reg)).eq(value)
        return m
