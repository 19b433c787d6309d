"""Runs the quadrature decoder's cocotb bench (tb_quadrature.py) under Verilator, one pytest
test per cocotb test."""

import pytest

from hdl.quadrature import QuadratureDecoder
from runner import Bench, cocotb_tests
from block_params import QUAD_WIDTH, QUAD_INIT, QUAD_ERROR_WIDTH, QUAD_ERRORS_INIT

pytestmark = pytest.mark.cocotb

CONFIG = {"width": QUAD_WIDTH, "init": QUAD_INIT, "error_width": QUAD_ERROR_WIDTH,
          "errors_init": QUAD_ERRORS_INIT}


@pytest.fixture(scope="module")
def decoder_bench():
    return Bench("quadrature_decoder", QuadratureDecoder(**CONFIG), config=CONFIG)


@pytest.mark.parametrize("case", cocotb_tests("tb_quadrature"))
def test_quadrature(decoder_bench, case):
    decoder_bench.run("tb_quadrature", testcase=case)
