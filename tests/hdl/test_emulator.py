"""Runs the instrument emulator's cocotb bench (tb_emulator.py) under Verilator."""

import dataclasses

import pytest

from hdl.emulator import InstrumentEmulator
from runner import Bench, cocotb_tests
from emulator_params import EMU_PARAMS

pytestmark = pytest.mark.cocotb


@pytest.fixture(scope="module")
def emulator_bench():
    return Bench("instrument_emulator", InstrumentEmulator(params=EMU_PARAMS),
                 config={"params": dataclasses.asdict(EMU_PARAMS)})


@pytest.mark.parametrize("case", cocotb_tests("tb_emulator"))
def test_emulator(emulator_bench, case):
    emulator_bench.run("tb_emulator", testcase=case)
