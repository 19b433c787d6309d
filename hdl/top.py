"""Board top: PLL system clock, acquisition core and the raw record dump over the board's UART.

The board pins come from the pinout tables in ``constraints/`` (see :mod:`hdl.build`); the clock
and the UART are the board's own amaranth-boards resources (``default_clk``, ``"uart"``).

This is the bring-up top. The bias sequencer and the platform motion controller come later: until
then the motor outputs sit at their inactive levels, and the e-stop and drive-fault inputs are only
synchronised and shown on LEDs.
"""

import math
from dataclasses import dataclass, field

from amaranth import Elaboratable, Module, Signal, ClockDomain, ClockSignal, ResetSignal, Const
from amaranth.lib import io, cdc
from amaranth.lib.wiring import connect
from amaranth.vendor import LatticePlatform, SiliconBluePlatform

from .core import AcquisitionCore, PIN_NAMES
from .params import CoreParams
from .record_dump import RecordDump
from .uart_tx import UARTTransmitter

__all__ = ["SystemClock", "SYSTEM_CLOCKS", "system_clock", "AcquisitionTop",
           "INPUT_NAMES", "OUTPUT_NAMES", "BIAS_CPR", "MARK_POS", "BAUD"]

#: Digital inputs besides the core's quadrature lines (synchronised, shown on LEDs for now).
INPUT_NAMES = ("estop", "plat_fault", "bias_fault")
#: Motor outputs, held at their inactive (logical 0) level until the sequencer and motion
#: controller exist.
OUTPUT_NAMES = ("plat_step", "plat_dir", "plat_en", "bias_dir", "bias_en")
#: Bias-encoder counts per revolution (x4) tied to the core until the register file exists.
BIAS_CPR = 16384
#: Mark position, counts from the bias index, tied to the core until the register file exists.
MARK_POS = 0
#: Bit rate of the bring-up UART, bit/s.
BAUD = 3_000_000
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


def system_clock(platform):
    """The :class:`SystemClock` for ``platform`` (an ECP5 or iCE40 amaranth platform)."""
    if isinstance(platform, LatticePlatform) and platform.family == "ecp5":
        clock = SYSTEM_CLOCKS["ecp5"]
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
    """The acquisition core on a board, records dumped raw over the board's UART at 3 Mbaud.

    Clocking: the board oscillator feeds a PLL (:data:`SYSTEM_CLOCKS`) whose output is the
    ``sync`` domain clock; ``sync`` is held in reset until the PLL has been locked for
    :data:`RESET_HOLD` seconds.

    Connections: the core's quadrature/index inputs from the pinout-table pins of the same name;
    ``bias_cpr`` = :data:`BIAS_CPR`, ``mark_pos`` = :data:`MARK_POS`, ``plat_moving``,
    ``seq_state`` and ``clear_errors`` = 0; records through :class:`~hdl.record_dump.RecordDump`
    and :class:`~hdl.uart_tx.UARTTransmitter` (divisor ``round(f_clk / baud)``) to ``uart.tx``.

    LEDs: 0 e-stop, 1 platform drive fault, 2 bias drive fault, 3 bias index seen,
    4 platform index seen, 5 any decoder error (sticky flag or error counter non-zero),
    6 a record was lost, 7 heartbeat (about 0.7 Hz, from the time base).
    """

    def __init__(self, *, params=CoreParams(), baud=BAUD):
        self.params = params
        self.baud = baud
        self.clock = None    # the SystemClock, known once elaborated for a platform
        self.divisor = None  # UART clock cycles per bit, likewise

    def elaborate(self, platform):
        m = Module()
        clock = self.clock = system_clock(platform)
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

        # Motor outputs: inactive until the sequencer and the motion controller exist.
        for name in OUTPUT_NAMES:
            m.d.comb += self._output(m, platform, name).eq(0)

        # E-stop and drive faults: synchronised, on LEDs for now.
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
        return m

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
