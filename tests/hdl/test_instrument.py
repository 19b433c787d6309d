"""Runs the whole-board cocotb bench (tb_instrument.py) under Verilator."""

import pytest

from hdl.instrument import Instrument
from instrument_params import PARAMS
from runner import Bench, cocotb_tests

pytestmark = pytest.mark.cocotb


@pytest.fixture(scope="module")
def board_bench():
    return Bench("instrument", Instrument(params=PARAMS))


@pytest.mark.parametrize("case", cocotb_tests("tb_instrument"))
def test_instrument(board_bench, case):
    board_bench.run("tb_instrument", testcase=case)
