"""Runs the protocol engine's cocotb bench (tb_link.py) under Verilator."""

import pytest

from link_harness import LinkHarness
from runner import Bench, cocotb_tests

pytestmark = pytest.mark.cocotb


@pytest.fixture(scope="module", params=["fast", "small"])
def link_bench(request):
    """The link and register file as the ECP5 builds them ("fast") and as the iCE40 does."""
    small = request.param == "small"
    return Bench("link_harness_small" if small else "link_harness", LinkHarness(small=small),
                 config={"small": small})


@pytest.mark.parametrize("case", cocotb_tests("tb_link"))
def test_link(link_bench, case):
    link_bench.run("tb_link", testcase=case)
