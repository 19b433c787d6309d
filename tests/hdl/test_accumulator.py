"""Runs the moving-average accumulator's cocotb bench (tb_accumulator.py) under Verilator, one
pytest test per cocotb test."""

import pytest

from hdl.accumulator import MovingAverageAccumulator
from runner import Bench, cocotb_tests
from accumulator_params import REGISTERED_ONLY

pytestmark = pytest.mark.cocotb


@pytest.fixture(scope="module", params=[True, False], ids=["registered", "direct"])
def accumulator_bench(request):
    """Both forms of the adder's operand (ECP5: registered; iCE40: direct)."""
    name = "moving_average_accumulator" + ("" if request.param else "_direct")
    return Bench(name, MovingAverageAccumulator(registered_operand=request.param),
                 config={"registered_operand": request.param})


@pytest.mark.parametrize("case", cocotb_tests("tb_accumulator"))
def test_accumulator(accumulator_bench, case):
    if case in REGISTERED_ONLY and not accumulator_bench.config["registered_operand"]:
        pytest.skip("the host's own read port exists with registered_operand only")
    accumulator_bench.run("tb_accumulator", testcase=case)
