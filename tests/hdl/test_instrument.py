"""Runs the whole-board cocotb bench (tb_instrument.py) under Verilator."""

import pytest

from hdl.instrument import Instrument
from instrument_params import FORMS
from runner import Bench, cocotb_tests

pytestmark = pytest.mark.cocotb


@pytest.fixture(scope="module", params=sorted(FORMS))
def board_bench(request):
    """The board in the ECP5's form ("fast") and in the iCE40's ("small")."""
    name = "instrument" if request.param == "fast" else f"instrument_{request.param}"
    return Bench(name, Instrument(params=FORMS[request.param]),
                 config={"form": request.param})


@pytest.mark.parametrize("case", cocotb_tests("tb_instrument"))
def test_instrument(board_bench, case):
    board_bench.run("tb_instrument", testcase=case)
