"""Runs the platform motion controller's cocotb bench (tb_motion.py) under Verilator, one pytest
test per cocotb test, and checks the model's fast path against its cycle-by-cycle steps."""

import random

import pytest

from amaranth import Module, Signal
from amaranth.sim import Simulator

from hdl.motion import PlatformMotion, gt_const
from contract.params import velocity_cap
from sim.motion_model import MotionModel, OUTPUTS, floor_sum
from runner import Bench, cocotb_tests
from control_params import MOT_STEP_WIDTH, MOT_ACCEL_FRAC

CONFIG = {"step_width": MOT_STEP_WIDTH, "accel_frac": MOT_ACCEL_FRAC}


FORMS = {"registered_ramp": (True, 2), "direct_ramp_0stage": (False, 0),
         "direct_ramp_1stage": (False, 1), "direct_ramp": (False, 2)}


@pytest.fixture(scope="module", params=list(FORMS))
def motion_bench(request):
    """Both forms of the ramp's increment register (ECP5: registered choice; iCE40: direct,
    with no configuration stage), and the direct ramp with one and two; the model takes the
    number of configuration stages (the ramp's form changes nothing it shows)."""
    registered_ramp, stages = FORMS[request.param]
    config = {**CONFIG, "registered_ramp": registered_ramp, "config_stages": stages}
    name = "platform_motion" + {"registered_ramp": "", "direct_ramp": "_direct",
                                "direct_ramp_1stage": "_direct1",
                                "direct_ramp_0stage": "_direct0"}[request.param]
    return Bench(name, PlatformMotion(**config), config=config)


@pytest.mark.cocotb
@pytest.mark.parametrize("case", cocotb_tests("tb_motion"))
def test_motion(motion_bench, case):
    motion_bench.run("tb_motion", testcase=case)


def test_floor_sum():
    rng = random.Random(7)
    for _ in range(300):
        n, m = rng.randrange(60), rng.randrange(1, 300)
        a, b = rng.randrange(900), rng.randrange(900)
        assert floor_sum(n, m, a, b) == sum((a * i + b) // m for i in range(n))


def closed_loop_stepped(rng, cycles, *, step_width, accel_frac, config_stages):
    """One :meth:`MotionModel.step` per cycle against a small plant (a step moves the encoder
    2-4 counts a few cycles later, sometimes not at all), with random commands, faults,
    disturbances and configuration changes. Returns the input events, the output trace and
    whether the model's pipeline bookkeeping always held."""
    cap = (1 << 32) // (2 * step_width)
    levels = dict(position=0, target=0, move_steps=0, v_max=cap // 3, v_approach=cap // 12,
                  accel=(cap << accel_frac) // 4000, tolerance=2, settle_ticks=30,
                  timeout_ticks=6000, follow_steps=5, dir_invert=0)
    model = MotionModel(step_width=step_width, accel_frac=accel_frac,
                        config_stages=config_stages, **levels)
    events, trace, last, pending = {}, [], model.outputs(), []
    pos, steps, stalled, bookkeeping, release = 0, 0, False, True, {}
    for t in range(cycles):
        ev = dict(release.pop(t, {}))
        while pending and pending[0][0] <= t:
            pos = pending.pop(0)[1]
        if pos != model.x["position"]:
            ev["position"] = pos
        r = rng.random()
        if r < 0.0015:
            counts = rng.randrange(-400, 400)
            ev.update(target=pos + counts, move_steps=counts // 3 + rng.randrange(-3, 4))
        elif r < 0.0025:
            ev["go"] = 1
        elif r < 0.0027:
            ev["stop"] = 1
        elif r < 0.0032:
            ev["clear"] = 1
        elif r < 0.0034:
            name = rng.choice(["estop", "drive_fault"])
            ev[name] = 1
            release.setdefault(t + rng.randrange(1, 800), {})[name] = 0
        elif r < 0.0040:
            name = rng.choice(["v_max", "v_approach", "accel", "tolerance", "settle_ticks",
                               "timeout_ticks", "follow_steps", "dir_invert"])
            ev[name] = {"v_max": rng.randrange(cap + 5000),
                        "v_approach": rng.randrange(cap + 5000),
                        "accel": rng.randrange(1 << 32), "tolerance": rng.randrange(5),
                        "settle_ticks": rng.randrange(60),
                        "timeout_ticks": rng.choice([0, 3000, 9000]),
                        "follow_steps": rng.choice([0, 3, 8]), "dir_invert": rng.randrange(2)}[name]
        elif r < 0.0043:
            stalled = not stalled
        elif r < 0.0046:
            pos += rng.randrange(-6, 7)
            ev["position"] = pos
        if ev:
            events[t] = ev
        prev = model.step_out
        model.step(**ev)
        bookkeeping &= bool(model._unsettled or model._settled_pipelines())
        now = model.outputs()
        trace += [(model.tick, k, now[k]) for k in OUTPUTS if now[k] != last[k]]
        last = now
        if model.step_out and not prev and not stalled:
            steps += 1 if model.dir ^ model.x["dir_invert"] else -1
            pending.append((model.tick + rng.randrange(1, 4), round(steps * 2.9)))
    return levels, events, trace, bookkeeping


@pytest.mark.parametrize("seed", range(8))
def test_model_fast_path_matches_steps(seed):
    """Replaying the inputs of a cycle-by-cycle closed-loop run through the model's event-driven
    path (quiet cycles jumped: ramps by floor sums, cruise and approach to the next carry,
    settling, timeouts) gives the same output trace (seeds 3..5: one configuration stage,
    6..7: none)."""
    rng = random.Random(2000 + seed)
    w, f = (MOT_STEP_WIDTH, MOT_ACCEL_FRAC) if seed % 2 else (3, 16)
    stages = 2 if seed < 3 else 1 if seed < 6 else 0
    levels, events, trace, bookkeeping = closed_loop_stepped(rng, 80_000, step_width=w,
                                                             accel_frac=f, config_stages=stages)
    assert bookkeeping
    fast = MotionModel(step_width=w, accel_frac=f, config_stages=stages, **levels)
    assert fast.run(events, 80_000) == trace
    kinds = {name for _, name, _ in trace}
    assert {"step", "dir", "state", "fault", "fault_cause", "steps_issued"} <= kinds
    states = {v for _, name, v in trace if name == "state"}
    assert len(states) >= 6, states


def test_case_names_unambiguous():
    """cocotb_tools selects a case by the regex `\\.(.*NAME)$`: no case name may end another's,
    or running one would also run the other."""
    names = cocotb_tests("tb_motion")
    assert not [(a, b) for a in names for b in names if a != b and b.endswith(a)]


@pytest.mark.slow
def test_gt_const():
    """The carry-free constant comparator against Python's ``>``: the velocity caps of several
    step widths and edge constants, at the values around each constant and at random ones."""
    rng = random.Random(11)
    consts = [velocity_cap(w) for w in (1, 3, 4, 100)] + [0, 1, 2, 5, 0xFFFF_FFFE, 0xFFFF_FFFF]
    v, outs = Signal(32), []
    m = Module()
    for c in consts:
        o = Signal()
        m.d.comb += o.eq(gt_const(v, c))
        outs.append(o)
    values = [x & 0xFFFF_FFFF for c in consts for x in range(c - 3, c + 4)]
    values += [rng.randrange(1 << 32) for _ in range(300)] + [0, 0xFFFF_FFFF]
    bad = []

    async def bench(ctx):
        for x in values:
            ctx.set(v, x)
            bad.extend((x, c) for c, o in zip(consts, outs) if ctx.get(o) != int(x > c))

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    assert not bad, bad[:5]
