"""Runs the cocotb bench of the register file's counters in memory (tb_regfile_counters.py)
under Verilator."""

import pytest

from block_params import COUNT_BELOW_WRAP
from regfile_harness import CounterHarness
from runner import Bench, cocotb_tests

pytestmark = pytest.mark.cocotb

CONFIG = {"below_wrap": COUNT_BELOW_WRAP}


@pytest.fixture(scope="module")
def counters_bench():
    return Bench("regfile_counters", CounterHarness(below_wrap=COUNT_BELOW_WRAP), config=CONFIG)


@pytest.mark.parametrize("case", cocotb_tests("tb_regfile_counters"))
def test_regfile_counters(counters_bench, case):
    counters_bench.run("tb_regfile_counters", testcase=case)
