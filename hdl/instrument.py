"""The complete acquisition board behind its pins: acquisition core, bias sequencer, platform
motion, moving-average accumulator, register file and the framed protocol over the UART.

Board tops (:mod:`hdl.top`) wrap this with a PLL and I/O buffers; the full-top bench drives the
same pins under Verilator.
"""

from dataclasses import dataclass, field

from amaranth import Module, Signal, Cat
from amaranth.lib import wiring, cdc
from amaranth.lib.wiring import In, Out

from contract.accumulator import SUM_NAMES
from contract.params import CoreParams, PIN_NAMES, BAUD
from contract.protocol import PROTOCOL_VERSION
from contract.registers import REGISTERS, Command, FaultBit
from .accumulator import MovingAverageAccumulator
from .core import AcquisitionCore
from .link import Link, LINK_COUNTERS
from .motion import PlatformMotion
from .regfile import RegisterFile, count_spacing, counter_strobes
from .sequencer import BiasSequencer
from .status import status_word, flag_word, field_of
from .uart import UARTReceiver, UARTTransmitter

__all__ = ["InstrumentParams", "Instrument", "INPUT_PINS", "OUTPUT_PINS"]

#: Logical inputs besides the encoders: high = stop / fault.
INPUT_PINS = ("estop", "plat_fault", "bias_fault")
#: Motor outputs.
OUTPUT_PINS = ("plat_step", "plat_dir", "plat_en", "bias_dir", "bias_en")
#: The accumulator's sums, read from its memory (contract.accumulator.SUM_NAMES order).
ACC_REGISTERS = tuple(f"ACC_{name.upper()}" for name in SUM_NAMES)
#: With ``regs_rw_ram``: the counters kept in the register file's block RAM (hdl.regfile
#: ``counters``): the UART's (two 16-bit fields), the link's.
RAM_COUNTERS = ("LINK_UART_ERRORS", *LINK_COUNTERS.values())
#: Their strobes, one per field (hdl.regfile.counter_strobes).
COUNTER_STROBES = counter_strobes(REGISTERS, RAM_COUNTERS)


@dataclass(frozen=True)
class InstrumentParams:
    """Elaboration-time parameters of the board."""
    #: System clock, Hz (read back in CLOCK_HZ).
    clock_hz: int = 100_000_000
    #: UART bit rate, bit/s.
    baud: int = BAUD
    #: Acquisition core parameters.
    core: CoreParams = field(default_factory=CoreParams)
    #: Width of a platform step pulse, ticks.
    step_width: int = 100
    #: Register the accumulator's adder operand (hdl.accumulator; for fast clocks).
    acc_registered_operand: bool = True
    #: The ramp keeps a registered choice of its increment (hdl.motion; for fast clocks).
    motion_registered_ramp: bool = True
    #: Register stages of the motion's configuration (hdl.motion ``config_stages``: 2 for fast
    #: clocks; 1 and 0 save 96 flip-flops each).
    motion_config_stages: int = 2
    #: The link's receive and transmit buffers in one memory (hdl.link ``one_buffer``).
    link_one_buffer: bool = False
    #: The rw registers read back from a copy in a memory (hdl.regfile ``rw_ram``: logic cells
    #: fewer, one block RAM more, the one ``link_one_buffer`` frees on the iCE40), the link's
    #: bus held for it (hdl.link ``held_bus``), and the link's counters kept in that memory
    #: (:data:`RAM_COUNTERS`).
    regs_rw_ram: bool = False
    #: BOARD_FLAGS value.
    board_flags: int = 0
    #: BUILD_HASH value (64 bits; see hdl.build).
    build_hash: int = 0

    def __post_init__(self):
        if self.regs_rw_ram and 9 * self.uart_divisor < count_spacing(len(COUNTER_STROBES)):
            # no count lost: each strobe comes once per received byte at most (nine bit times)
            raise ValueError(f"UART divisor {self.uart_divisor}: too fast for the counters in "
                             f"the register file's memory ({count_spacing(len(COUNTER_STROBES))} "
                             "cycles between two strobes of one)")

    @property
    def uart_divisor(self):
        return max(4, round(self.clock_hz / self.baud))


class Instrument(wiring.Component):
    """The acquisition board's logic, pins as ports (logical levels: 1 = active).

    Ports
    -----
    rlg_a … plat_z : In(1)
        Encoder and RLG inputs (asynchronous), see :class:`hdl.core.AcquisitionCore`.
    estop, plat_fault, bias_fault : In(1)
        E-stop and drive-fault inputs (asynchronous), high = stop / fault.
    uart_rx : In(1), uart_tx : Out(1)
        The host link, 8N1.
    plat_step, plat_dir, plat_en, bias_dir, bias_en : Out(1)
        Motor outputs.
    leds : Out(8)
        Status: e-stop, platform fault, bias fault, bias index seen, platform homed, decoder
        error, record lost, bias running.
    """

    def __init__(self, *, params=InstrumentParams()):
        self.params = params
        super().__init__({
            **{name: In(1) for name in PIN_NAMES + INPUT_PINS},
            "uart_rx": In(1), "uart_tx": Out(1, init=1),
            **{name: Out(1) for name in OUTPUT_PINS},
            "leds": Out(8),
        })

    def elaborate(self, platform):
        p = self.params
        m = Module()

        m.submodules.core = core = AcquisitionCore(params=p.core)
        m.submodules.seq = seq = BiasSequencer()
        m.submodules.motion = motion = PlatformMotion(step_width=p.step_width,
                                                      registered_ramp=p.motion_registered_ramp,
                                                      config_stages=p.motion_config_stages)
        m.submodules.acc = acc = MovingAverageAccumulator(
            registered_operand=p.acc_registered_operand)
        # the identification words, constants (in the rw copy's block RAM when there is one)
        constants = {
            "MAGIC": REGISTERS["MAGIC"].reset,
            "PROTOCOL_VERSION": PROTOCOL_VERSION,
            "GATEWARE_VERSION": REGISTERS["GATEWARE_VERSION"].reset,
            "BUILD_HASH": p.build_hash & ((1 << 64) - 1),
            "CLOCK_HZ": p.clock_hz,
            "BOARD_FLAGS": p.board_flags,
        }
        m.submodules.regs = regs = RegisterFile(external=ACC_REGISTERS, rw_ram=p.regs_rw_ram,
                                                constants=constants if p.regs_rw_ram else None,
                                                counters=RAM_COUNTERS if p.regs_rw_ram else ())
        m.submodules.link = link = Link(record_lanes=p.core.record_lanes,
                                        one_buffer=p.link_one_buffer,
                                        held_bus=p.regs_rw_ram)
        m.submodules.uart_rx = urx = UARTReceiver(divisor=p.uart_divisor)
        m.submodules.uart_tx = utx = UARTTransmitter(divisor=p.uart_divisor)

        # --- pins ---
        for name in PIN_NAMES:
            m.d.comb += getattr(core, name).eq(getattr(self, name))
        inputs = {}
        for name in INPUT_PINS:
            inputs[name] = Signal(name=f"{name}_sync")
            m.submodules[f"sync_{name}"] = cdc.FFSynchronizer(getattr(self, name), inputs[name])
        m.d.comb += [
            urx.rx.eq(self.uart_rx), self.uart_tx.eq(utx.tx),
            self.plat_step.eq(motion.step), self.plat_dir.eq(motion.dir),
            self.plat_en.eq(motion.enable),
            self.bias_dir.eq(seq.motor_dir), self.bias_en.eq(seq.motor_en),
        ]

        # --- link ---
        wiring.connect(m, urx.data, link.rx)
        wiring.connect(m, link.tx, utx.data)
        wiring.connect(m, core.records, link.records)
        if p.core.record_lanes:
            m.d.comb += core.record_lanes.eq(link.rec_lanes)
        m.d.comb += [
            regs.addr.eq(link.addr), regs.r_en.eq(link.r_en), link.r_data.eq(regs.r_data),
            regs.w_en.eq(link.w_en), regs.w_data.eq(link.w_data),
            link.stream_enable.eq(field_of(regs.stream_ctrl, REGISTERS["STREAM_CTRL"], "enable")),
        ]

        # --- commands and configuration ---
        cmd = regs.command
        m.d.comb += [
            core.bias_cpr.eq(regs.bias_cpr), core.mark_pos.eq(regs.mark_pos),
            core.plat_moving.eq(motion.moving), core.seq_state.eq(seq.state),
            core.clear_errors.eq(cmd[Command.CLEAR_ERRORS.bit_length() - 1]),

            seq.mark.eq(core.mark), seq.mark_dir.eq(core.mark_record.flags.dir),
            seq.start.eq(cmd[Command.BIAS_START.bit_length() - 1]),
            seq.stop.eq(cmd[Command.BIAS_STOP.bit_length() - 1]),
            seq.clear.eq(cmd[Command.CLEAR_FAULTS.bit_length() - 1]),
            seq.turns.eq(regs.bias_turns), seq.mark_timeout.eq(regs.bias_mark_timeout),
            seq.estop.eq(inputs["estop"]), seq.drive_fault.eq(inputs["bias_fault"]),

            motion.position.eq(core.plat_count),
            motion.target.eq(regs.plat_target), motion.move_steps.eq(regs.plat_move_steps),
            motion.v_max.eq(regs.plat_v_max), motion.v_approach.eq(regs.plat_v_approach),
            motion.accel.eq(regs.plat_accel), motion.tolerance.eq(regs.plat_tolerance),
            motion.settle_ticks.eq(regs.plat_settle), motion.timeout_ticks.eq(regs.plat_timeout),
            motion.follow_steps.eq(regs.plat_follow_steps),
            motion.dir_invert.eq(field_of(regs.plat_config, REGISTERS["PLAT_CONFIG"], "dir_invert")),
            motion.go.eq(cmd[Command.PLAT_GO.bit_length() - 1]),
            motion.stop.eq(cmd[Command.PLAT_STOP.bit_length() - 1]),
            motion.clear.eq(cmd[Command.CLEAR_FAULTS.bit_length() - 1]),
            motion.estop.eq(inputs["estop"]), motion.drive_fault.eq(inputs["plat_fault"]),

            # every mark's record as early as the core has it (without the core's record stage,
            # the iCE40's, a cycle before ``mark``: the accumulator's entry buffer is then the
            # only copy of the record's fields it reads)
            acc.sample_valid.eq(core.sample), acc.record.eq(core.sample_record),
            acc.start.eq(cmd[Command.ACC_START.bit_length() - 1]),
            acc.n.eq(regs.acc_n), acc.m.eq(regs.acc_m), acc.k_fixed.eq(regs.acc_k),
            acc.bias_cpr.eq(regs.bias_cpr),
            acc.r_en.eq(regs.ext_r_en), acc.r_sel.eq(regs.ext_r_sel),
            regs.ext_r_data.eq(acc.r_data),
        ]

        # sequence number of the accumulator dwell's first mark
        acc_armed = Signal()
        acc_first_seq = Signal(32)
        with m.If(acc.start):
            m.d.sync += acc_armed.eq(1)
        with m.Elif(acc_armed & core.sample):
            m.d.sync += [acc_armed.eq(0), acc_first_seq.eq(core.sample_record.seq)]

        # --- faults: FAULT_STATUS, and a FAULT frame whenever a fault appears ---
        # ``record_lost``: the lost-record total has changed since the last fault event. The
        # total moves by at most one per cycle, so its lowest bit's toggle shows every change;
        # ``lost_held`` keeps the flag up until a fault event (no 32-bit comparator).
        lost_bit_q, lost_held = Signal(), Signal()
        record_lost = Signal()
        fault_status = Signal(32)
        m.d.sync += lost_bit_q.eq(core.lost_total[0])
        m.d.comb += [
            record_lost.eq((core.lost_total[0] != lost_bit_q) | lost_held),
            fault_status.eq(flag_word({
                FaultBit.BIAS_FAULT: seq.fault, FaultBit.PLAT_FAULT: motion.fault,
                FaultBit.ESTOP: inputs["estop"], FaultBit.PLAT_DRIVE: inputs["plat_fault"],
                FaultBit.BIAS_DRIVE: inputs["bias_fault"], FaultBit.RECORD_LOST: record_lost})),
        ]
        n_faults = max(bit.bit_length() for bit in FaultBit)
        fault_prev = Signal(n_faults)
        m.d.sync += fault_prev.eq(fault_status[:n_faults])
        event = Signal()
        m.d.comb += [
            event.eq((fault_status[:n_faults] & ~fault_prev).any()),
            link.fault_event.eq(event), link.fault_status.eq(fault_status),
        ]
        m.d.sync += lost_held.eq(record_lost & ~event)

        # --- status registers (words with bitfields composed from contract.registers) ---
        R = REGISTERS
        status = {
            **({} if p.regs_rw_ram else constants),
            "TIMEBASE": core.timebase,
            "RLG_COUNT": core.rlg_count, "BIAS_COUNT": core.bias_count, "PLAT_COUNT": core.plat_count,
            "DECODER_ERRORS": status_word(R["DECODER_ERRORS"], rlg=core.rlg_errors,
                                          bias=core.bias_errors),
            "PLAT_ERRORS": core.plat_errors,
            "CORE_STATUS": status_word(R["CORE_STATUS"], error_flags=core.error_flags,
                                       index_seen=core.index_seen, plat_homed=core.plat_homed,
                                       fifo_level=core.fifo_level),
            "BIAS_PHASE": core.phase, "SEQ": core.seq, "LOST_TOTAL": core.lost_total,
            "BIAS_STATUS": status_word(R["BIAS_STATUS"], state=seq.state, turn=seq.turn,
                                       fault=seq.fault, fault_cause=seq.fault_cause,
                                       motor_en=seq.motor_en, motor_dir=seq.motor_dir),
            "BIAS_REVERSALS": seq.reversals,
            "PLAT_STATUS": status_word(R["PLAT_STATUS"], state=motion.state, moving=motion.moving,
                                       settled=motion.settled, fault=motion.fault,
                                       fault_cause=motion.fault_cause, enable=motion.enable,
                                       dir=motion.dir),
            "PLAT_ERROR": motion.error, "PLAT_STEPS": motion.steps_issued,
            "ACC_STATUS": status_word(R["ACC_STATUS"], busy=acc.busy, done=acc.done,
                                      count=acc.count, flags=acc.flags),
            "ACC_FIRST_SEQ": acc_first_seq,
            "FAULT_STATUS": fault_status,
            "LINK_FRAMES_OK": link.frames_ok, "LINK_CRC_ERRORS": link.crc_errors,
            "LINK_FRAMING_ERRORS": link.framing_errors,
            "LINK_UART_ERRORS": status_word(R["LINK_UART_ERRORS"], frame_errors=urx.frame_errors,
                                            overruns=urx.overruns),
            "LINK_ERROR_RESPONSES": link.error_responses, "LINK_BUSY_DROPS": link.busy_drops,
            "LINK_RESENDS": link.resends,
        }
        if p.regs_rw_ram:                # counted in the register file's memory instead
            for name in RAM_COUNTERS:
                del status[name]
            m.d.comb += regs.link_uart_errors_inc.eq(Cat(urx.frame_error, urx.overrun))
            for event, name in LINK_COUNTERS.items():
                m.d.comb += getattr(regs, f"{name.lower()}_inc").eq(getattr(link.events, event))
        for reg in REGISTERS:
            if reg.name in status:
                m.d.comb += getattr(regs, reg.name.lower()).eq(status[reg.name])
            elif (reg.access.value == "ro" and reg.name not in ACC_REGISTERS
                  and reg.name not in constants and reg.name not in RAM_COUNTERS):
                raise AssertionError(f"status register {reg.name} is not connected")

        m.d.comb += self.leds.eq(Cat(inputs["estop"], motion.fault, seq.fault, core.index_seen,
                                     core.plat_homed, core.error_flags.any(), core.lost_total != 0,
                                     seq.motor_en))
        return m
