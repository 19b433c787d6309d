"""Cocotb bench of the gateware-in-the-loop find: the host's own find procedure
(:func:`host.procedures._run_find` on a :class:`host.session.Session`, coarse find optional, then
the east-west two-position fine find) drives the real board wired to the instrument emulator
(twin_top.TwinTop, scenario find_rtl_params.py) through the UART pins.

The host runs in a thread started with :func:`cocotb.task.bridge`; its byte device
(find_rtl_transport.RtlDevice) resumes the bench's UART coroutines, so the simulation advances
only while the host waits for the board. Once per physics step the bench sets the emulator's
RLG input rate from the twin's physics at the platform's present heading
(find_rtl_params.ScaledPhysics). It logs what the board model needs to replay the run (the
cycle of every command strobe and register write, every rate change), the records the board
sent and those the host received, and the host's result, as JSON to the file named by the
bench configuration (``log``; ``coarse``: run the coarse find first; ``estimator``).
test_find_rtl.py checks the azimuth and replays the run on the board model.
"""

import json
import math
import time
import traceback

import cocotb
from cocotb.task import bridge
from cocotb.triggers import Timer

import numpy as np

from host.board import open_board
from host.procedures import _run_find, _link_summary
from host.session import Session
from tb_common import PERIOD_NS, bench_config
from tb_twin import TwinTB, M64
from find_rtl_transport import UartHost, RtlDevice
import find_rtl_params as P

BIT_NS = P.PARAMS.uart_divisor * PERIOD_NS


class FindTB(TwinTB):
    """The twin bench's clock, reset and monitors (commands, bias drive, platform steps); the
    UART belongs to a :class:`find_rtl_transport.UartHost`."""

    async def _uart_monitor(self):
        return

    async def physics(self, model):
        """``rlg_rate`` from the middle of every PHYSICS_TICKS-th cycle on, from ``model``
        (:class:`find_rtl_params.ScaledPhysics`) at the emulator's platform position."""
        tick = P.PHYSICS_TICKS
        while True:
            await self.until_tick(tick)
            r = model.step(self.dut.plat_pos.value.to_signed())
            self.dut.rlg_rate.value = r & M64
            self.log["rates"].append((tick, r))
            tick += P.PHYSICS_TICKS


def _plain(x):
    """JSON-able copy of a result (numpy scalars and arrays to Python)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    return x


def _find_session(board):
    """The session of this scenario's find on the opened ``board``."""
    return Session(board, P.INSTRUMENT, latitude=P.LATITUDE,
                   truth={"true_azimuth": P.TRUE_AZIMUTH, "true_latitude": P.LATITUDE})


def host_find(device, *, coarse, estimator, session_for=_find_session):
    """The host's side, in the bridge thread: open and identify the board, make its session
    (``session_for(board)``), one find, stop the bias. Returns ``{"result", "records",
    "error"}`` (records as dicts, error a traceback)."""
    out = {"result": None, "records": [], "error": None}
    session = None
    try:
        board = open_board(device=device)
        session = session_for(board)
        res = _run_find(session, estimator=estimator, samples=P.SAMPLES, moving_points=None,
                        east_angle=None if coarse else P.EAST_ANGLE, progress=None)
        board.bias_stop()
        res["link"] = _link_summary(session)
        res["board_info"] = {"clock_hz": board.info.clock_hz, "rtl": board.info.rtl,
                             **({"selftest": True} if board.info.selftest else {})}
        out["result"] = _plain(res)
    except BaseException:
        out["error"] = traceback.format_exc()
    if session is not None:
        session.take()
        recs = session.records()
        out["records"] = [{name: int(row[name]) for name in recs.dtype.names} for row in recs]
    return out


@cocotb.test()
async def find_rtl(dut):
    """One find by the host's procedure on the board in Verilator; log everything for the
    model's replay and the checks of test_find_rtl.py."""
    cfg = bench_config()
    wall0 = time.perf_counter()
    tb = FindTB(dut)
    await tb.start()
    uart = UartHost(tb, bit_ns=BIT_NS)
    uart.start()
    cocotb.start_soon(tb.physics(P.ScaledPhysics()))
    device = RtlDevice(uart, idle_ticks=P.IDLE_TICKS)
    out = await bridge(host_find)(device, coarse=bool(cfg.get("coarse", True)),
                                  estimator=cfg.get("estimator", "moving"))
    end_tick = tb.tick_now()
    await tb.until_tick(end_tick + P.DRAIN_TICKS)
    wall = time.perf_counter() - wall0
    ticks = tb.tick_now()
    sim_s = ticks / P.CLOCK_HZ
    dut._log.info("RTL find: %d records, %.3f s simulated in %.1f s wall: %.4f simulated s per "
                  "wall s (%.0f cycles/s); %d bytes to the board, %d from it", len(uart.records),
                  sim_s, wall, sim_s / wall, ticks / wall, uart.bytes_out, uart.bytes_in)
    log = {**tb.log, "writes": uart.writes, "records": uart.records, "faults": uart.faults,
           "host": out, "end_tick": end_tick, "ticks": ticks, "wall_s": wall,
           "coarse": bool(cfg.get("coarse", True)),
           "bytes": {"to_board": uart.bytes_out, "from_board": uart.bytes_in}}
    with open(cfg["log"], "w") as f:
        json.dump(log, f)
    assert out["error"] is None, out["error"]
    assert math.isfinite(out["result"]["azimuth"])
