"""Runs the instrument emulator's cocotb bench (tb_emulator.py) under Verilator, without and with
a servo-ripple table."""

import dataclasses

import pytest

from hdl.emulator import InstrumentEmulator
from runner import Bench, cocotb_tests
from emulator_params import EMU_PARAMS, EMU_RIPPLE_PARAMS

pytestmark = pytest.mark.cocotb

_VARIANTS = {"instrument_emulator": EMU_PARAMS, "instrument_emulator_ripple": EMU_RIPPLE_PARAMS}


@pytest.fixture(scope="module", params=sorted(_VARIANTS))
def emulator_bench(request):
    params = _VARIANTS[request.param]
    return Bench(request.param, InstrumentEmulator(params=params),
                 config={"params": dataclasses.asdict(params)})


@pytest.mark.parametrize("case", cocotb_tests("tb_emulator"))
def test_emulator(emulator_bench, case):
    emulator_bench.run("tb_emulator", testcase=case)
