"""Board top: PLL system clock and reset around :class:`hdl.instrument.Instrument`.

The board pins come from the pinout tables in ``constraints/`` (see :mod:`hdl.build`); the clock
and the UART are the board's own amaranth-boards resources (``default_clk``, ``"uart"``).
"""

import math
from dataclasses import dataclass, field, replace

from amaranth import Elaboratable, Module, Signal, ClockDomain, ClockSignal, ResetSignal, Const
from amaranth.lib import io, cdc
from amaranth.lib.wiring import connect
from amaranth.vendor import LatticePlatform, SiliconBluePlatform

from contract.params import CoreParams, PIN_NAMES, BAUD
from .core import AcquisitionCore
from .record_dump import RecordDump
from .uart import UARTTransmitter

__all__ = ["SystemClock", "SYSTEM_CLOCKS", "SELFTEST_CLOCKS", "system_clock", "AcquisitionTop",
           "VARIANTS", "INPUT_NAMES", "OUTPUT_NAMES"]

#: What a top contains: "bringup" is the acquisition core with a raw record dump on the UART
#: (no commands, motors off); "instrument" is the whole board (hdl.instrument); "selftest" is the
#: whole board with the instrument emulated on the chip (hdl.selftest; motors off).
VARIANTS = ("bringup", "instrument", "selftest")
#: Bias-encoder counts per revolution and mark position of the bring-up top (no registers).
BIAS_CPR = 16384
MARK_POS = 0
#: Digital inputs besides the core's quadrature lines (hdl.instrument.INPUT_PINS).
INPUT_NAMES = ("estop", "plat_fault", "bias_fault")
#: Motor outputs (hdl.instrument.OUTPUT_PINS).
OUTPUT_NAMES = ("plat_step", "plat_dir", "plat_en", "bias_dir", "bias_en")
#: Time the PLL must have been locked before the ``sync`` domain leaves reset, s. More than the
#: 3 us after configuration during which iCE40 block RAM reads as zero.
RESET_HOLD = 15e-6


@dataclass(frozen=True)
class SystemClock:
    """A PLL set-up that makes the ``sync`` clock from the board oscillator.

    ``params`` are the PLL primitive's parameters as the vendor tool printed them for
    ``f_in_hz -> f_out_hz`` (the command is in ``tool``).
    """
    family: str
    f_in_hz: float
    f_out_hz: float
    primitive: str
    params: dict = field(hash=False)
    tool: str = ""

    @property
    def mhz(self):
        return self.f_out_hz / 1e6


SYSTEM_CLOCKS = {
    # `yowasp-ecppll -i 25 -o 100`: refclk divisor 1, feedback divisor 4, CLKOP divisor 6,
    # VCO 600 MHz; CPHASE and the analog attributes are from its Verilog output (-f).
    "ecp5": SystemClock(
        family="ecp5", f_in_hz=25e6, f_out_hz=100e6, primitive="EHXPLLL",
        tool="yowasp-ecppll -i 25 -o 100",
        params=dict(CLKI_DIV=1, CLKFB_DIV=4, CLKOP_DIV=6, CLKOP_CPHASE=2, CLKOP_FPHASE=0)),
    # `yowasp-icepll -i 12 -o 48`: DIVR 0, DIVF 63, DIVQ 4, FILTER_RANGE 1, simple feedback,
    # VCO 768 MHz. The 12 MHz oscillator pin (J3) is not a PLL pad, so SB_PLL40_CORE is fed
    # from the global buffer of that pin.
    "ice40": SystemClock(
        family="ice40", f_in_hz=12e6, f_out_hz=48e6, primitive="SB_PLL40_CORE",
        tool="yowasp-icepll -i 12 -o 48",
        params=dict(DIVR=0, DIVF=63, DIVQ=4, FILTER_RANGE=1)),
}


#: The self-test board's clock where it differs from :data:`SYSTEM_CLOCKS`: on the ECP5 the
#: instrument emulator's 64-bit table-velocity logic (its ramp tests and the velocity registers'
#: enable, one tick each) reaches about 84 MHz beside the instrument, so the self-test runs at
#: 75 MHz (`yowasp-ecppll -i 25 -o 75`: feedback divisor 3, CLKOP divisor 8, VCO 600 MHz).
SELFTEST_CLOCKS = {
    "ecp5": SystemClock(
        family="ecp5", f_in_hz=25e6, f_out_hz=75e6, primitive="EHXPLLL",
        tool="yowasp-ecppll -i 25 -o 75",
        params=dict(CLKI_DIV=1, CLKFB_DIV=3, CLKOP_DIV=8, CLKOP_CPHASE=4, CLKOP_FPHASE=0)),
}


def system_clock(platform, *, variant="bringup"):
    """The :class:`SystemClock` for ``platform`` (an ECP5 or iCE40 amaranth platform) and the
    top's ``variant`` (:data:`SELFTEST_CLOCKS` for the self-test where it has one)."""
    if isinstance(platform, LatticePlatform) and platform.family == "ecp5":
        clock = SYSTEM_CLOCKS["ecp5"]
        if variant == "selftest":
            clock = SELFTEST_CLOCKS["ecp5"]
    elif isinstance(platform, SiliconBluePlatform):
        clock = SYSTEM_CLOCKS["ice40"]
    else:
        raise TypeError(f"no system clock set-up for {type(platform).__name__}")
    if platform.default_clk_frequency != clock.f_in_hz:
        raise ValueError(f"{type(platform).__name__} oscillator is "
                         f"{platform.default_clk_frequency / 1e6} MHz, the PLL set-up expects "
                         f"{clock.f_in_hz / 1e6} MHz")
    return clock


def _pll(clock, clk_in, clk_out, locked):
    """The PLL instance for ``clock``: ``clk_in`` (board oscillator) to ``clk_out``."""
    from amaranth.hdl import Instance
    p = clock.params
    if clock.family == "ecp5":
        return Instance(
            "EHXPLLL",
            a_FREQUENCY_PIN_CLKI=str(round(clock.f_in_hz / 1e6)),
            a_FREQUENCY_PIN_CLKOP=str(round(clock.f_out_hz / 1e6)),
            a_ICP_CURRENT="12", a_LPF_RESISTOR="8",
            a_MFG_ENABLE_FILTEROPAMP="1", a_MFG_GMCREF_SEL="2",
            p_PLLRST_ENA="DISABLED", p_INTFB_WAKE="DISABLED", p_STDBY_ENABLE="DISABLED",
            p_DPHASE_SOURCE="DISABLED",
            p_OUTDIVIDER_MUXA="DIVA", p_OUTDIVIDER_MUXB="DIVB",
            p_OUTDIVIDER_MUXC="DIVC", p_OUTDIVIDER_MUXD="DIVD",
            p_CLKI_DIV=p["CLKI_DIV"], p_CLKOP_ENABLE="ENABLED", p_CLKOP_DIV=p["CLKOP_DIV"],
            p_CLKOP_CPHASE=p["CLKOP_CPHASE"], p_CLKOP_FPHASE=p["CLKOP_FPHASE"],
            p_FEEDBK_PATH="CLKOP", p_CLKFB_DIV=p["CLKFB_DIV"],
            i_RST=0, i_STDBY=0, i_CLKI=clk_in, i_CLKFB=clk_out,
            i_PHASESEL0=0, i_PHASESEL1=0, i_PHASEDIR=1, i_PHASESTEP=1, i_PHASELOADREG=1,
            i_PLLWAKESYNC=0, i_ENCLKOP=0,
            o_CLKOP=clk_out, o_LOCK=locked)
    if clock.family == "ice40":
        return Instance(
            "SB_PLL40_CORE",
            p_FEEDBACK_PATH="SIMPLE", p_PLLOUT_SELECT="GENCLK",
            p_DIVR=Const(p["DIVR"], 4), p_DIVF=Const(p["DIVF"], 7), p_DIVQ=Const(p["DIVQ"], 3),
            p_FILTER_RANGE=Const(p["FILTER_RANGE"], 3),
            i_REFERENCECLK=clk_in, i_RESETB=1, i_BYPASS=0,
            o_PLLOUTGLOBAL=clk_out, o_LOCK=locked)
    raise ValueError(clock.family)


class AcquisitionTop(Elaboratable):
    """A board top (``variant`` in :data:`VARIANTS`), the UART on the board's USB bridge at ``baud``
    (default :data:`contract.params.BAUD`).

    Clocking: the board oscillator feeds a PLL (:data:`SYSTEM_CLOCKS`) whose output is the
    ``sync`` domain clock; ``sync`` is held in reset until the PLL has been locked for
    :data:`RESET_HOLD` seconds. Pins: the pinout-table pins of the same names as the
    instrument's ports; LEDs as :class:`hdl.instrument.Instrument` describes. ``build_hash`` is
    the value of the BUILD_HASH register (see :func:`hdl.build.build`).
    """

    def __init__(self, *, variant="bringup", params=CoreParams(), baud=BAUD, build_hash=0):
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, not {variant!r}")
        self.variant = variant
        self.params = params
        self.baud = baud
        self.build_hash = build_hash
        self.clock = None    # the SystemClock, known once elaborated for a platform
        self.divisor = None  # UART clock cycles per bit, likewise

    def elaborate(self, platform):
        m = Module()
        clock = self.clock = system_clock(platform, variant=self.variant)
        f_clk = clock.f_out_hz

        # Clock and reset.
        clk_pin = platform.request(platform.default_clk, dir="-")
        m.submodules.clk_buf = clk_buf = io.Buffer("i", clk_pin)
        clk = Signal()
        pll_locked = Signal()
        m.submodules.pll = _pll(clock, clk_buf.i, clk, pll_locked)

        m.domains.por = ClockDomain("por", reset_less=True, local=True)
        m.domains.sync = ClockDomain("sync")
        m.d.comb += [ClockSignal("por").eq(clk), ClockSignal("sync").eq(clk)]
        # No explicit constraint on `clk`: nextpnr derives the PLL output's frequency from the
        # board oscillator's constraint and the PLL parameters (a check of those parameters; the
        # build looks for a clock constrained at f_clk in nextpnr's report).

        locked = Signal()
        m.submodules.lock_sync = cdc.FFSynchronizer(pll_locked, locked, o_domain="por")
        hold = max(1, math.ceil(RESET_HOLD * f_clk))
        timer = Signal(range(hold + 1))
        ready = Signal()
        with m.If(~locked):
            m.d.por += [timer.eq(0), ready.eq(0)]
        with m.Elif(timer == hold):
            m.d.por += ready.eq(1)
        with m.Else():
            m.d.por += timer.eq(timer + 1)
        m.d.comb += ResetSignal("sync").eq(~ready)

        if self.variant == "instrument":
            self._instrument(m, platform, f_clk, clock)
        elif self.variant == "selftest":
            self._selftest(m, platform, f_clk, clock)
        else:
            self._bringup(m, platform, f_clk)
        return m

    def _instrument_params(self, f_clk, clock, *, board_flags=0):
        """The whole board's :class:`hdl.instrument.InstrumentParams` for ``clock``'s family.

        The accumulator's operand register and the record register in front of the FIFO are
        needed at 100 MHz only (ECP5), not at 48 (iCE40, short of logic cells); there the
        decoders count with one adder, the record FIFO is kept in lanes that pick the link's
        bytes, the motion takes its configuration without register stages, and the rw
        registers read back from a block RAM, the one the link's two buffers in one free, which
        also keeps the link's and the UART's counters (fewer cells, the same behaviour; the
        counters need a UART divisor of 8 or more; the ECP5's netlist stays as it was)."""
        from .instrument import InstrumentParams
        fast = clock.family == "ecp5"
        p = self.params
        return InstrumentParams(
            clock_hz=round(f_clk), baud=self.baud, build_hash=self.build_hash,
            board_flags=board_flags,
            core=replace(p, record_stage=p.record_stage and fast,
                         mark_lookahead=p.mark_lookahead and fast,
                         decoder_one_adder=p.decoder_one_adder or not fast,
                         record_lanes=p.record_lanes or not fast),
            acc_registered_operand=fast, motion_registered_ramp=fast,
            motion_config_stages=2 if fast else 0,
            link_one_buffer=not fast, regs_rw_ram=not fast)

    def _instrument(self, m, platform, f_clk, clock):
        """The whole board: :class:`hdl.instrument.Instrument`."""
        from .instrument import Instrument, INPUT_PINS, OUTPUT_PINS
        assert (INPUT_PINS, OUTPUT_PINS) == (INPUT_NAMES, OUTPUT_NAMES)
        self.divisor = round(f_clk / self.baud)
        m.submodules.instrument = inst = Instrument(params=self._instrument_params(f_clk, clock))
        for name in PIN_NAMES + INPUT_NAMES:
            m.d.comb += getattr(inst, name).eq(self._input(m, platform, name))
        for name in OUTPUT_NAMES:
            m.d.comb += self._output(m, platform, name).eq(getattr(inst, name))
        self._link_and_leds(m, platform, inst)

    def _selftest(self, m, platform, f_clk, clock):
        """The self-test board (:class:`hdl.selftest.SelftestBoard`): the whole board in the
        instrument variant's forms for the family, its inputs from the emulator on the chip;
        the encoder, e-stop and fault pins unused, the motor outputs held inactive (low)."""
        from contract.registers import BoardFlag
        from contract.selftest import INSTRUMENT
        from .selftest import SelftestBoard
        self.divisor = round(f_clk / self.baud)
        params = self._instrument_params(f_clk, clock, board_flags=int(BoardFlag.SELFTEST))
        m.submodules.selftest = board = SelftestBoard(params=params, instrument=INSTRUMENT)
        self._link_and_leds(m, platform, board)
        for name in OUTPUT_NAMES:
            m.d.comb += self._output(m, platform, name).eq(0)

    def _link_and_leds(self, m, platform, board):
        """The board's UART (``uart_rx``, ``uart_tx``) on the USB bridge, its ``leds`` on the
        LEDs."""
        uart = platform.request("uart", 0, dir="-")
        m.submodules.uart_rx_buf = uart_rx_buf = io.Buffer("i", uart.rx)
        m.submodules.uart_tx_buf = uart_tx_buf = io.Buffer("o", uart.tx)
        m.d.comb += [board.uart_rx.eq(uart_rx_buf.i), uart_tx_buf.o.eq(board.uart_tx)]
        for i in range(8):
            m.d.comb += self._output(m, platform, "led", i).eq(board.leds[i])

    def _bringup(self, m, platform, f_clk):
        """The acquisition core alone, its records sent raw over the UART (bring-up)."""
        # Acquisition core.
        m.submodules.core = core = AcquisitionCore(params=self.params)
        for name in PIN_NAMES:
            m.d.comb += getattr(core, name).eq(self._input(m, platform, name))
        m.d.comb += [
            core.bias_cpr.eq(BIAS_CPR),
            core.mark_pos.eq(MARK_POS),
            core.plat_moving.eq(0),
            core.seq_state.eq(0),
            core.clear_errors.eq(0),
        ]

        # Records out: raw bytes over the board's USB-UART bridge.
        self.divisor = round(f_clk / self.baud)
        m.submodules.dump = dump = RecordDump()
        m.submodules.uart_tx = uart_tx = UARTTransmitter(divisor=self.divisor)
        connect(m, core.records, dump.records)
        connect(m, dump.bytes, uart_tx.data)
        # Only the TX line of the board's UART is used; the others stay out of the design.
        uart = platform.request("uart", 0, dir="-")
        m.submodules.uart_tx_buf = uart_tx_buf = io.Buffer("o", uart.tx)
        m.d.comb += uart_tx_buf.o.eq(uart_tx.tx)

        # Motor outputs: inactive (no sequencer or motion controller in bring-up).
        for name in OUTPUT_NAMES:
            m.d.comb += self._output(m, platform, name).eq(0)

        # E-stop and drive faults: synchronised, on LEDs.
        inputs = {}
        for name in INPUT_NAMES:
            inputs[name] = Signal(name=f"{name}_sync")
            m.submodules[f"{name}_ff"] = cdc.FFSynchronizer(self._input(m, platform, name),
                                                            inputs[name])

        any_error = Signal()
        m.d.sync += any_error.eq((core.error_flags != 0) | (core.rlg_errors != 0)
                                 | (core.bias_errors != 0) | (core.plat_errors != 0))
        any_lost = Signal()
        m.d.sync += any_lost.eq(core.lost_total != 0)
        heartbeat_bit = max(0, round(math.log2(f_clk / 2)))  # half period 2**bit / f_clk
        leds = [inputs["estop"], inputs["plat_fault"], inputs["bias_fault"],
                core.index_seen, core.plat_homed, any_error, any_lost,
                core.timebase[heartbeat_bit]]
        for i, value in enumerate(leds):
            m.d.comb += self._output(m, platform, "led", i).eq(value)

    @staticmethod
    def _input(m, platform, name, number=0):
        """The level of input pin ``name`` (through a plain input buffer; inverted if the
        resource is active low)."""
        buf = io.Buffer("i", platform.request(name, number, dir="-"))
        m.submodules[f"{name}_{number}_buf"] = buf
        return buf.i

    @staticmethod
    def _output(m, platform, name, number=0):
        """The signal that drives output pin ``name``."""
        buf = io.Buffer("o", platform.request(name, number, dir="-"))
        m.submodules[f"{name}_{number}_buf"] = buf
        return buf.o
