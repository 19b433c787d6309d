"""Runs the acquisition core's cocotb bench (tb_core.py) under Verilator, one pytest test per
cocotb test."""

import dataclasses

import pytest

from hdl.core import AcquisitionCore
from runner import Bench, cocotb_tests
from bench_params import CORE_PARAMS

pytestmark = pytest.mark.cocotb


@pytest.fixture(scope="module", params=[True, False], ids=["fast", "small"])
def core_bench(request):
    """The core as the ECP5 builds it and as the iCE40 does: without the record register in
    front of the FIFO (record_stage) and the mark look-ahead (mark_lookahead), with the
    decoders' one-adder count (decoder_one_adder) and the record FIFO in lanes (record_lanes,
    every lane read: the whole record)."""
    params = dataclasses.replace(CORE_PARAMS, record_stage=request.param,
                                 mark_lookahead=request.param,
                                 decoder_one_adder=not request.param,
                                 record_lanes=not request.param)
    name = "acq_core" if request.param else "acq_core_small"
    return Bench(name, AcquisitionCore(params=params),
                 config={"params": dataclasses.asdict(params)})


@pytest.mark.parametrize("case", cocotb_tests("tb_core"))
def test_core(core_bench, case):
    core_bench.run("tb_core", testcase=case)
