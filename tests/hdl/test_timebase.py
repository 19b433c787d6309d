"""Runs the time base's cocotb bench (tb_timebase.py) under Verilator, one pytest test per
cocotb test."""

import pytest

from hdl.timebase import Timebase
from runner import Bench, cocotb_tests
from block_params import TB_WIDTH, TB_INIT

pytestmark = pytest.mark.cocotb

CONFIG = {"width": TB_WIDTH, "init": TB_INIT}


@pytest.fixture(scope="module")
def timebase_bench():
    return Bench("timebase", Timebase(**CONFIG), config=CONFIG)


@pytest.mark.parametrize("case", cocotb_tests("tb_timebase"))
def test_timebase(timebase_bench, case):
    timebase_bench.run("tb_timebase", testcase=case)
