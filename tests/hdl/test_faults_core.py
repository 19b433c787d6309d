"""Runs the acquisition core's lost-signal bench (tb_faults_core.py) under Verilator, one pytest
test per cocotb test (a build of its own, beside tb_core's)."""

import dataclasses

import pytest

from hdl.core import AcquisitionCore
from runner import Bench, cocotb_tests
from bench_params import CORE_PARAMS

pytestmark = pytest.mark.cocotb


@pytest.fixture(scope="module")
def faults_bench():
    return Bench("acq_core_faults", AcquisitionCore(params=CORE_PARAMS),
                 config={"params": dataclasses.asdict(CORE_PARAMS)})


@pytest.mark.parametrize("case", cocotb_tests("tb_faults_core"))
def test_faults_core(faults_bench, case):
    faults_bench.run("tb_faults_core", testcase=case)
