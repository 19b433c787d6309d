"""Runs the protocol engine's cocotb bench (tb_link.py) under Verilator."""

import pytest

from link_harness import LinkHarness
from runner import Bench, cocotb_tests

pytestmark = pytest.mark.cocotb


@pytest.fixture(scope="module")
def link_bench():
    return Bench("link_harness", LinkHarness())


@pytest.mark.parametrize("case", cocotb_tests("tb_link"))
def test_link(link_bench, case):
    link_bench.run("tb_link", testcase=case)
