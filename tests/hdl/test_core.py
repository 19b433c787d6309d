"""Runs the acquisition core's cocotb bench (tb_core.py) under Verilator, one pytest test per
cocotb test."""

import dataclasses

import pytest

from hdl.core import AcquisitionCore
from runner import Bench, cocotb_tests
from bench_params import CORE_PARAMS

pytestmark = pytest.mark.cocotb


@pytest.fixture(scope="module")
def core_bench():
    return Bench("acq_core", AcquisitionCore(params=CORE_PARAMS),
                 config={"params": dataclasses.asdict(CORE_PARAMS)})


@pytest.mark.parametrize("case", cocotb_tests("tb_core"))
def test_core(core_bench, case):
    core_bench.run("tb_core", testcase=case)
