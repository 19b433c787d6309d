"""Bench top of the twin bench: the real board (:class:`hdl.instrument.Instrument`) wired pin to
pin to the instrument emulator (:class:`hdl.emulator.InstrumentEmulator`).

Emulator RLG and encoder pins drive the board's inputs; the board's bias and platform motor
outputs drive the emulator. The bench keeps the host link (UART), the RLG input rate, the fault
inputs and a stall of the platform motor, and observes the motor outputs and the emulator's
state registers. Submodules are named ``inst`` and ``emu`` (the bench probes ``inst.command``).
"""

from amaranth import Module, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from contract.params import PIN_NAMES
from hdl.emulator import InstrumentEmulator, POS_WIDTH
from hdl.instrument import Instrument, INPUT_PINS, OUTPUT_PINS

__all__ = ["TwinTop", "TWIN_PROBES"]

#: The signals inside the board the bench reads besides the top's ports (``runner.Bench``
#: ``probes``): the register file's command strobes.
TWIN_PROBES = ("command",)


class TwinTop(wiring.Component):
    """Board plus emulator. ``params``: :class:`hdl.instrument.InstrumentParams`; ``emulator``:
    :class:`contract.emulator.EmulatorParams`."""

    def __init__(self, *, params, emulator):
        self.params = params
        self.emulator = emulator
        super().__init__({
            "uart_rx": In(1), "uart_tx": Out(1, init=1),
            "rlg_rate": In(signed(emulator.rate_width)),
            "plat_stall": In(1),
            **{name: In(1) for name in INPUT_PINS},
            **{name: Out(1) for name in OUTPUT_PINS},
            "leds": Out(8),
            "omega": Out(signed(64)), "theta_frac": Out(64),
            "bias_pos": Out(signed(POS_WIDTH)), "rlg_pos": Out(signed(POS_WIDTH)),
            "plat_pos": Out(signed(POS_WIDTH)),
        })

    def elaborate(self, platform):
        m = Module()
        m.submodules.inst = inst = Instrument(params=self.params)
        m.submodules.emu = emu = InstrumentEmulator(params=self.emulator)
        for name in PIN_NAMES:
            m.d.comb += getattr(inst, name).eq(getattr(emu, name))
        for name in OUTPUT_PINS:
            m.d.comb += getattr(self, name).eq(getattr(inst, name))
        for name in ("bias_en", "bias_dir", "plat_step", "plat_dir", "plat_en"):
            m.d.comb += getattr(emu, name).eq(getattr(inst, name))
        for name in INPUT_PINS:
            m.d.comb += getattr(inst, name).eq(getattr(self, name))
        m.d.comb += [
            inst.uart_rx.eq(self.uart_rx), self.uart_tx.eq(inst.uart_tx),
            self.leds.eq(inst.leds),
            emu.rlg_rate.eq(self.rlg_rate), emu.plat_stall.eq(self.plat_stall),
        ]
        for name in ("omega", "theta_frac", "bias_pos", "rlg_pos", "plat_pos"):
            m.d.comb += getattr(self, name).eq(getattr(emu, name))
        return m
