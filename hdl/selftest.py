"""The self-test board: the instrument (:class:`hdl.instrument.Instrument`) wired on the chip to the
instrument emulator (:class:`hdl.emulator.InstrumentEmulator`), whose RLG input rate comes from a
table of the emulated platform's angle (:class:`SelftestRate`). With it a board and no gyro runs
``nf-host find`` end to end and gets the emulated heading back (``contract/selftest.py``: the
truth, the table and its bit-exact model).

Wiring, as the twin bench's (``tests/hdl/twin_top.py``): the emulator's RLG and encoder pins drive
the instrument's inputs; the instrument's bias-motor and platform-stepper outputs drive the
emulator. The e-stop and drive-fault inputs of the instrument are held inactive (there are no
motors; a bare board's pulled-up e-stop pin would read as an open loop), and the platform never
stalls. The board's real motor outputs are not driven from here: the top holds them inactive.
"""

from amaranth import Module, Signal, Mux, signed
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from contract.params import PIN_NAMES
from contract.selftest import ENTRY_WIDTH, LATENCY, rate_table
from .emulator import InstrumentEmulator, POS_WIDTH
from .instrument import Instrument, INPUT_PINS, OUTPUT_PINS

__all__ = ["SelftestRate", "SelftestBoard"]


class SelftestRate(wiring.Component):
    """The RLG input rate of the emulated gyro from the platform's encoder count: a ROM of one
    signed :data:`contract.selftest.ENTRY_WIDTH`-bit entry per count (``entries``, from
    :func:`contract.selftest.rate_table`), read at the count's low bits and registered once
    more (the block RAM's output is slow, and the emulator's RLG adder follows it): the entry of
    the count at tick ``t`` shows from tick ``t + LATENCY`` on, shifted left by ``shift``
    (:func:`contract.selftest.reference_rates`). The rate is 0 until ``bias_en`` has been high
    (the emulated gyro is still until the table first runs: the acquisition core's start-up,
    which the board model takes as still, sees no RLG motion).

    Ports
    -----
    plat_count : In(signed(POS_WIDTH))
        The emulator's platform-encoder position (counts from the index; only its low
        ``log2(len(entries))`` bits are used).
    bias_en : In(1)
        The instrument's bias-motor enable.
    rlg_rate : Out(signed(64))
        The emulator's ``rlg_rate``, 2^-64 count per tick.
    """

    def __init__(self, *, entries, shift):
        n = len(entries)
        if n < 2 or n & (n - 1):
            raise ValueError("the table needs a power-of-two number of entries")
        if any(not -(1 << (ENTRY_WIDTH - 1)) <= e < 1 << (ENTRY_WIDTH - 1) for e in entries):
            raise ValueError(f"entries must be signed {ENTRY_WIDTH}-bit integers")
        if not 0 <= shift <= 64 - ENTRY_WIDTH:
            raise ValueError("shift out of range")
        self.entries = tuple(entries)
        self.shift = shift
        super().__init__({"plat_count": In(signed(POS_WIDTH)), "bias_en": In(1),
                          "rlg_rate": Out(signed(64))})

    def elaborate(self, platform):
        m = Module()
        k = len(self.entries).bit_length() - 1
        m.submodules.rom = rom = Memory(shape=signed(ENTRY_WIDTH), depth=len(self.entries),
                                        init=self.entries)
        port = rom.read_port(domain="sync")
        entry = Signal(signed(ENTRY_WIDTH))
        started = Signal()
        m.d.comb += port.addr.eq(self.plat_count[:k])
        m.d.sync += [started.eq(started | self.bias_en), entry.eq(Mux(started, port.data, 0))]
        m.d.comb += self.rlg_rate.eq(entry << self.shift)
        return m


class SelftestBoard(wiring.Component):
    """Instrument, emulator and rate table on one chip. ``params``:
    :class:`hdl.instrument.InstrumentParams` (its ``board_flags`` should carry
    ``BoardFlag.SELFTEST``); ``instrument``: :class:`contract.selftest.SelftestInstrument`; the
    emulator's parameters and the rate table are made from it for ``params.clock_hz``.

    Ports: the host link (``uart_rx``, ``uart_tx``) and the LEDs (as the instrument's); for
    observation only, the instrument's motor outputs (``OUTPUT_PINS``), the emulator's platform
    position ``plat_pos`` and the rate it is given ``rlg_rate``.
    """

    def __init__(self, *, params, instrument):
        self.params = params
        self.instrument = instrument
        self.emulator = instrument.emulator_params(params.clock_hz)
        self.entries, self.shift = rate_table(instrument, params.clock_hz)
        super().__init__({
            "uart_rx": In(1), "uart_tx": Out(1, init=1),
            "leds": Out(8),
            **{name: Out(1) for name in OUTPUT_PINS},
            "plat_pos": Out(signed(POS_WIDTH)), "rlg_rate": Out(signed(64)),
        })

    def elaborate(self, platform):
        m = Module()
        m.submodules.inst = inst = Instrument(params=self.params)
        m.submodules.emu = emu = InstrumentEmulator(params=self.emulator)
        m.submodules.rate = rate = SelftestRate(entries=self.entries, shift=self.shift)
        for name in PIN_NAMES:
            m.d.comb += getattr(inst, name).eq(getattr(emu, name))
        for name in OUTPUT_PINS:
            m.d.comb += [getattr(emu, name).eq(getattr(inst, name)),
                         getattr(self, name).eq(getattr(inst, name))]
        for name in INPUT_PINS:
            m.d.comb += getattr(inst, name).eq(0)
        m.d.comb += [
            inst.uart_rx.eq(self.uart_rx), self.uart_tx.eq(inst.uart_tx), self.leds.eq(inst.leds),
            emu.plat_stall.eq(0),
            rate.plat_count.eq(emu.plat_pos), rate.bias_en.eq(inst.bias_en),
            emu.rlg_rate.eq(rate.rlg_rate),
            self.plat_pos.eq(emu.plat_pos), self.rlg_rate.eq(rate.rlg_rate),
        ]
        return m
