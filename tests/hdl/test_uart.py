"""Runs the UART cocotb bench (tb_uart.py) under Verilator, one pytest test per cocotb test.
One design holds a transmitter and a receiver for every lane of :data:`uart_params.UART_LANES`,
so the bench costs one Verilator build."""

import gc
import warnings

import pytest
from amaranth import Module, Mux
from amaranth.hdl import UnusedElaboratable
from amaranth.lib import wiring, stream
from amaranth.lib.wiring import In, Out

from hdl.uart import UARTTransmitter, UARTReceiver
from runner import Bench, cocotb_tests
from uart_params import UART_LANES

pytestmark = pytest.mark.cocotb


class UARTLanes(wiring.Component):
    """Independent lanes side by side, each a UARTTransmitter and a UARTReceiver of one divisor.

    Ports of lane ``<n>``: ``<n>_txdata`` (stream in) -> transmitter -> ``<n>_tx``, ``<n>_busy``;
    the receiver's line is ``<n>_tx`` when ``<n>_loop`` is high (loopback), else the pin
    ``<n>_rx``; receiver -> ``<n>_rxdata`` (stream out), ``<n>_frame_error``, ``<n>_overrun``,
    ``<n>_frame_errors``, ``<n>_overruns``.
    """

    def __init__(self, lanes):
        self.lanes = lanes
        ports = {}
        for name, _, _ in lanes:
            ports.update({
                f"{name}_txdata": In(stream.Signature(8)),
                f"{name}_tx": Out(1, init=1),
                f"{name}_busy": Out(1),
                f"{name}_rx": In(1, init=1),
                f"{name}_loop": In(1),
                f"{name}_rxdata": Out(stream.Signature(8)),
                f"{name}_frame_error": Out(1),
                f"{name}_overrun": Out(1),
                f"{name}_frame_errors": Out(16),
                f"{name}_overruns": Out(16),
            })
        super().__init__(ports)

    def elaborate(self, platform):
        m = Module()
        for name, divisor, counters_init in self.lanes:
            port = lambda suffix: getattr(self, f"{name}_{suffix}")
            m.submodules[f"{name}_tx"] = tx = UARTTransmitter(divisor=divisor)
            m.submodules[f"{name}_rx"] = rx = UARTReceiver(divisor=divisor,
                                                           counters_init=counters_init)
            txdata, rxdata = port("txdata"), port("rxdata")
            m.d.comb += [
                tx.data.valid.eq(txdata.valid),
                tx.data.payload.eq(txdata.payload),
                txdata.ready.eq(tx.data.ready),
                port("tx").eq(tx.tx),
                port("busy").eq(tx.busy),
                rx.rx.eq(Mux(port("loop"), tx.tx, port("rx"))),
                rxdata.valid.eq(rx.data.valid),
                rxdata.payload.eq(rx.data.payload),
                rx.data.ready.eq(rxdata.ready),
                port("frame_error").eq(rx.frame_error),
                port("overrun").eq(rx.overrun),
                port("frame_errors").eq(rx.frame_errors),
                port("overruns").eq(rx.overruns),
            ]
        return m


@pytest.fixture(scope="module")
def uart_bench():
    return Bench("uart_lanes", UARTLanes(UART_LANES),
                 config={"lanes": [list(lane) for lane in UART_LANES]})


@pytest.mark.parametrize("case", cocotb_tests("tb_uart"))
def test_uart(uart_bench, case):
    uart_bench.run("tb_uart", testcase=case)


@pytest.mark.parametrize("cls", [UARTTransmitter, UARTReceiver])
@pytest.mark.parametrize("divisor", [3, 0, -1, 4.0, True])
def test_divisor_checked(cls, divisor):
    """Divisors below 4 cycles per bit (or not integers) are refused at construction."""
    # the half-built component is dropped here, not at some later garbage collection, so its
    # "created but never used" warning cannot turn up in another test
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnusedElaboratable)
        with pytest.raises(ValueError, match="divisor") as exc:
            cls(divisor=divisor)
        del exc
        gc.collect()
