"""The core model's pieces on analytic cases (the RTL comparison is in tests/hdl)."""

import numpy as np
import pytest

from contract.params import CoreParams, SYNC_STAGES
from sim.core_model import CoreModel, condition_line, edges_from_levels
from sim.stimulus import quadrature_edges
from contract.quadrature import channel_levels


@pytest.mark.parametrize("hold", [1, 3, 8])
def test_filter_passes_hold_and_removes_shorter(hold):
    # a pulse of `hold` ticks passes, delayed by SYNC_STAGES + hold
    assert condition_line([(100, 1), (100 + hold, 0)], hold) == [
        (100 + SYNC_STAGES + hold, 1), (100 + hold + SYNC_STAGES + hold, 0)]
    if hold > 1:
        assert condition_line([(100, 1), (100 + hold - 1, 0)], hold) == []
    # a burst of short pulses on a steady low level
    trans = []
    for i in range(10):
        trans += [(300 + 3 * hold * i, 1), (300 + 3 * hold * i + hold - 1, 0)] if hold > 1 else []
    assert condition_line(trans, hold) == []


def test_channel_convention():
    # counting up: (0,0) -> (1,0) -> (1,1) -> (0,1), A leads B
    assert [channel_levels(p) for p in range(4)] == [(0, 0), (1, 0), (1, 1), (0, 1)]


def test_levels_and_edges_front_ends_agree():
    params = CoreParams(rlg_hold=2, bias_hold=2, plat_hold=2)
    cpr, mark = 12, 3
    ticks = 50 + 7 * np.arange(1, 200)
    steps = np.ones(len(ticks), int)
    edges = quadrature_edges(ticks, steps, start=1, index_pos=0, cpr=cpr, prefix="bias_")
    rl = quadrature_edges(50 + 3 * np.arange(1, 450), np.ones(449, int), prefix="rlg_")
    edges.update(rl)
    n = 50 + 7 * 200 + 20
    names = ("rlg_a", "rlg_b", "bias_a", "bias_b", "bias_z", "plat_a", "plat_b", "plat_z")
    levels = np.zeros((n, len(names)), np.uint8)
    for i, name in enumerate(names):
        cur = 0
        changes = dict(edges.get(name, []))
        for t in range(n):
            cur = changes.get(t, cur)
            levels[t, i] = cur
    model = CoreModel(params, bias_cpr=cpr, mark_pos=mark)
    a = model.run(edges).records
    b = model.run(edges_from_levels(levels)).records
    assert a == b and len(a) == (199 - 1) // cpr
    # one revolution apart in time and counts
    assert all(r2["t_mark"] - r1["t_mark"] == 7 * cpr for r1, r2 in zip(a, a[1:]))
    assert all(r["bias_delta"] == cpr for r in a[1:])


def test_model_rejects_bad_configuration():
    with pytest.raises(ValueError):
        CoreModel(CoreParams(), bias_cpr=0, mark_pos=0)
    with pytest.raises(ValueError):
        CoreModel(CoreParams(), bias_cpr=100, mark_pos=100)
    with pytest.raises(ValueError):
        CoreParams(rlg_hold=0)
