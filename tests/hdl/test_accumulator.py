"""Runs the moving-average accumulator's cocotb bench (tb_accumulator.py) under Verilator, one
pytest test per cocotb test."""

import pytest

from hdl.accumulator import MovingAverageAccumulator
from runner import Bench, cocotb_tests

pytestmark = pytest.mark.cocotb


@pytest.fixture(scope="module")
def accumulator_bench():
    return Bench("moving_average_accumulator", MovingAverageAccumulator())


@pytest.mark.parametrize("case", cocotb_tests("tb_accumulator"))
def test_accumulator(accumulator_bench, case):
    accumulator_bench.run("tb_accumulator", testcase=case)
