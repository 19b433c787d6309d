"""Runs the quadrature decoder's cocotb bench (tb_quadrature.py) under Verilator, one pytest
test per cocotb test."""

import pytest

from hdl.quadrature import QuadratureDecoder
from runner import Bench, cocotb_tests
from block_params import QUAD_WIDTH, QUAD_INIT, QUAD_ERROR_WIDTH, QUAD_ERRORS_INIT

pytestmark = pytest.mark.cocotb

CONFIG = {"width": QUAD_WIDTH, "init": QUAD_INIT, "error_width": QUAD_ERROR_WIDTH,
          "errors_init": QUAD_ERRORS_INIT}


@pytest.fixture(scope="module", params=[False, True], ids=["two_adders", "one_adder"])
def decoder_bench(request):
    """The decoder's count with ``up`` added and ``down`` subtracted (ECP5), and as one
    operand (``one_adder``, the iCE40's)."""
    config = {**CONFIG, "one_adder": request.param}
    name = "quadrature_decoder" + ("_one_adder" if request.param else "")
    return Bench(name, QuadratureDecoder(**config), config=config)


@pytest.mark.parametrize("case", cocotb_tests("tb_quadrature"))
def test_quadrature(decoder_bench, case):
    decoder_bench.run("tb_quadrature", testcase=case)
