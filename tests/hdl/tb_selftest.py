"""Cocotb bench of the self-test board (hdl.selftest.SelftestBoard, scenario selftest_params.py):
the host's own find procedure (homing, coarse find, the east-west fine find) on the board over
its UART pins, the board's RLG input rate made on the chip from its own platform angle.

Beside the find (tb_find_rtl's host side and transport, with the session a self-test board
gets: host.selftest), the bench logs every change of the emulator's platform count and of the
rate the table gives it (value-change triggers, no Python per cycle), for the bit-exact
comparison with contract.selftest.reference_rates, and the motor outputs and command strobes
for the board model's replay (test_selftest.py). The log goes to the JSON file named by the
bench configuration (``log``).
"""

import json
import time

import cocotb
from cocotb.task import bridge

from host.selftest import latitude as selftest_latitude, truth as selftest_truth
from host.session import Session
from tb_common import ClockedTB, PERIOD_NS, bench_config
from tb_find_rtl import FindTB, host_find
from find_rtl_transport import UartHost, RtlDevice
import selftest_params as P

BIT_NS = P.PARAMS.uart_divisor * PERIOD_NS


class SelftestTB(FindTB):
    """The find bench's clock, reset and monitors, on a board with no inputs but its UART."""

    def __init__(self, dut):
        ClockedTB.__init__(self, dut)
        dut.uart_rx.value = 1
        self.log = {"commands": [], "rates": [], "drive": [], "writes": [], "plat": []}

    async def start(self, reset_cycles=4):
        await super().start(reset_cycles)
        self.log["plat"].append((0, self.dut.plat_pos.value.to_signed()))
        self.log["rates"].append((0, self.dut.rlg_rate.value.to_signed()))
        cocotb.start_soon(self._watch("plat_pos", "plat"))
        cocotb.start_soon(self._watch("rlg_rate", "rates"))

    async def _watch(self, port, key):
        """Every change of ``port`` as (cycle from which it shows, signed value)."""
        sig = getattr(self.dut, port)
        while True:
            await sig.value_change
            self.log[key].append((self.edge_tick(), sig.value.to_signed()))


def selftest_session(board):
    """The session of a self-test board, as ``host.session.open_session`` makes it (the
    truth and the latitude from host.selftest), with the scaled instrument of this scenario."""
    if not board.info.selftest:
        raise AssertionError("the board does not say it is a self-test board")
    return Session(board, P.INSTRUMENT, latitude=selftest_latitude(None), truth=selftest_truth())


@cocotb.test()
async def selftest_find(dut):
    """One find on the self-test board; log it for test_selftest.py."""
    cfg = bench_config()
    wall0 = time.perf_counter()
    tb = SelftestTB(dut)
    await tb.start()
    uart = UartHost(tb, bit_ns=BIT_NS)
    uart.start()
    device = RtlDevice(uart, idle_ticks=P.IDLE_TICKS)
    out = await bridge(host_find)(device, coarse=True, estimator=cfg.get("estimator", "moving"),
                                  session_for=selftest_session)
    end_tick = tb.tick_now()
    await tb.until_tick(end_tick + P.DRAIN_TICKS)
    wall = time.perf_counter() - wall0
    ticks = tb.tick_now()
    dut._log.info("self-test find: %d records, %.3f s simulated in %.1f s wall (%.0f cycles/s)",
                  len(uart.records), ticks / P.CLOCK_HZ, wall, ticks / wall)
    log = {**tb.log, "writes": uart.writes, "records": uart.records, "faults": uart.faults,
           "host": out, "end_tick": end_tick, "ticks": ticks, "wall_s": wall}
    with open(cfg["log"], "w") as f:
        json.dump(log, f)
    assert out["error"] is None, out["error"]
