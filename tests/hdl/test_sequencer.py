"""Runs the bias sequencer's cocotb bench (tb_sequencer.py) under Verilator, one pytest test per
cocotb test, and checks the model's fast path against its cycle-by-cycle steps."""

import random

import pytest

from hdl.sequencer import BiasSequencer
from sim.sequencer_model import SequencerModel, OUTPUTS
from runner import Bench, cocotb_tests
from control_params import SEQ_REVERSALS_INIT

CONFIG = {"reversals_init": SEQ_REVERSALS_INIT}


@pytest.fixture(scope="module")
def sequencer_bench():
    return Bench("bias_sequencer", BiasSequencer(**CONFIG), config=CONFIG)


@pytest.mark.cocotb
@pytest.mark.parametrize("case", cocotb_tests("tb_sequencer"))
def test_sequencer(sequencer_bench, case):
    sequencer_bench.run("tb_sequencer", testcase=case)


def random_events(rng, n_ticks):
    """Strobes and level changes at random ticks (sparse, with bursts of marks)."""
    events = {}
    t = 0
    while t < n_ticks:
        t += rng.choice([1, 1, 2, 3, 7, 20, 60, 150])
        ev = {}
        r = rng.random()
        if r < 0.6:
            ev.update(mark=1, mark_dir=int(rng.random() < 0.6))
        elif r < 0.68:
            ev["start"] = 1
        elif r < 0.7:
            ev["stop"] = 1
        elif r < 0.78:
            ev["clear"] = 1
        elif r < 0.8:
            ev["estop"] = int(rng.random() < 0.3)
        elif r < 0.83:
            ev["drive_fault"] = int(rng.random() < 0.3)
        elif r < 0.88:
            ev["turns"] = rng.choice([0, 1, 2, 3])
        else:
            ev["mark_timeout"] = rng.choice([0, 5, 40, 100, 400])
        events[t] = ev
    return events


def stepped_trace(model, events, end):
    """The reference for :meth:`SequencerModel.run`: one :meth:`step` per cycle."""
    trace, last = [], model.outputs()
    for tick in range(end):
        ev = events.get(tick, {})
        model.step(**ev)
        now = model.outputs()
        trace += [(model.tick, k, now[k]) for k in OUTPUTS if now[k] != last[k]]
        last = now
    return trace


@pytest.mark.parametrize("seed", range(6))
def test_model_fast_path_matches_steps(seed):
    """The model's event-driven replay (quiet cycles jumped) gives the same output trace as
    stepping every cycle, over random commands, marks, faults and configuration changes."""
    rng = random.Random(1000 + seed)
    events = random_events(rng, 20_000)
    end = max(events) + 500
    fast = SequencerModel(reversals_init=SEQ_REVERSALS_INIT, turns=2, mark_timeout=100)
    slow = SequencerModel(reversals_init=SEQ_REVERSALS_INIT, turns=2, mark_timeout=100)
    got = fast.run(events, end)
    assert got == stepped_trace(slow, events, end)
    assert {name for _, name, _ in got} >= {"state", "fault", "fault_cause", "turn", "reversals"}
    assert fast.tick == slow.tick == end


def test_case_names_unambiguous():
    """cocotb_tools selects a case by the regex `\\.(.*NAME)$`: no case name may end another's,
    or running one would also run the other."""
    names = cocotb_tests("tb_sequencer")
    assert not [(a, b) for a in names for b in names if a != b and b.endswith(a)]
