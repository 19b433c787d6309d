"""sim.fast_core against sim.core_model.CoreModel fed with the pin edges of the same emulator
trajectories stepped tick by tick (the docs/twin.md §1 recurrences, written out again here)."""

import random

import numpy as np
import pytest

from bench_params import CORE_PARAMS
from contract.params import PIN_NAMES
from contract.emulator import EmulatorParams, ONE
from sim.core_model import CoreModel, edges_from_levels
from sim.fast_core import FastCore, ControlSchedule
from contract.quadrature import channel_levels
from sim.trajectory import TableTrajectory, RlgTrajectory, PlatformTrajectory

K = 6                                   # 64 bias counts per revolution
D = ONE >> K
L_BIAS = CORE_PARAMS.latency(CORE_PARAMS.bias_hold)
L_RLG = CORE_PARAMS.latency(CORE_PARAMS.rlg_hold)
TB_MASK = (1 << 64) - 1


def params(seed, **kw):
    rng = random.Random(seed)
    base = dict(
        rlg_cpr=150, bias_cpr_log2=K, bias_index_pos=rng.randrange(1 << K),
        omega_max=D // 8, alpha=D // 2560,                 # 8 ticks per count, ~20 counts to turn
        plat_step_inc=(1 << 31) + 12345, plat_cpr_log2=5, plat_index_pos=rng.randrange(32),
        quad_skew=rng.choice([1, -1]) * ONE // 5,
        theta0=rng.randrange(ONE), phi0=rng.randint(-ONE * 1000, ONE * 1000),
        pi0=rng.randint(0, 1 << 37))
    base.update(kw)
    return EmulatorParams(**base)


# ---------------- the second implementation: stepping tick by tick ----------------

def brute_edges(p, drive, rates, steps, n):
    """Pin changes of ticks 0..n-1 from the recurrences, for drive changes ``[(tick, en, dir)]``,
    rate changes ``[(tick, r)]`` and counted steps ``[(tick, up)]``."""
    drive_at = {t: (e, d) for t, e, d in drive}        # later entries for a tick win
    rate_at = dict(rates)
    step_at = dict(steps)
    theta, omega, rho, pi = p.theta0, 0, p.theta0 * p.rlg_cpr + p.phi0, p.pi0
    en = dr = r = 0
    levels = np.zeros((n, len(PIN_NAMES)), np.uint8)
    bmask, pmask = (1 << K) - 1, (1 << p.plat_cpr_log2) - 1
    rpos, bpos, ppos = [], [], []
    for t in range(n):
        b = theta * (1 << K) // ONE
        q = rho // ONE + 1                          # RLG position: largest q with boundary <= rho
        while q * ONE + (p.quad_skew if q & 1 else 0) > rho:
            q -= 1
        c = pi // (1 << 32)
        levels[t] = (*channel_levels(q), *channel_levels(b), int(b & bmask == p.bias_index_pos),
                     *channel_levels(c), int(c & pmask == p.plat_index_pos))
        rpos.append(q), bpos.append(b), ppos.append(c)
        en, dr = drive_at.get(t, (en, dr))
        r = rate_at.get(t, r)
        target = (p.omega_max if dr else -p.omega_max) if en else 0
        theta, rho = theta + omega, rho + omega * p.rlg_cpr + r
        omega += max(-p.alpha, min(p.alpha, target - omega))
        if t in step_at:
            pi += p.plat_step_inc if step_at[t] else -p.plat_step_inc
    return edges_from_levels(levels), np.array(rpos), np.array(bpos)


# ---------------- scenario: open-loop RLG input, steps and controls; closed-loop drive -------

def open_loop_inputs(rng, n):
    rates, t = [], 0
    while t < n:
        t += rng.randint(30, 400)
        r = rng.choice([0, rng.randint(-ONE // 20, ONE // 20), rng.randint(-ONE // 200, ONE // 200)])
        rates.append((t, r))
    steps, t = [], 300
    while t < n:
        up = rng.random() < 0.6
        for _ in range(rng.randint(5, 80)):
            t += rng.randint(4, 40)
            if rng.random() < 0.1:
                up = not up
            steps.append((t, up))
        t += rng.randint(200, 3000)
    controls = {"plat_moving": [], "seq_state": []}
    for name, top in (("plat_moving", 1), ("seq_state", 7)):
        for _ in range(15):
            controls[name].append((rng.randrange(n), rng.randint(0, top)))
    return rates, steps, controls


def run_closed_loop(p, *, bias_cpr, mark_pos, seed, n, turns=3, still_rlg=False):
    """FastCore with a simple sequencer rule: reverse a few ticks after every ``turns``-th
    mark crossed in the drive direction; once, stop for a while before turning."""
    rng = random.Random(seed)
    rates, steps, controls = open_loop_inputs(rng, n)
    if still_rlg:
        rates = []
    table, plat = TableTrajectory(p), PlatformTrajectory(p)
    rlg = RlgTrajectory(p, table)
    for t, r in rates:
        rlg.set_rate(t, r)
    plat.add_steps([t for t, _ in steps], [u for _, u in steps])
    sched = ControlSchedule(controls)
    drive = [(100, 1, 1)]
    table.set_drive(*drive[0])
    fc = FastCore(CORE_PARAMS, bias_cpr=bias_cpr, mark_pos=mark_pos)
    marks, direction, count, reversals, hold_until = [], 1, 0, 0, 0
    while (m := fc.next_mark(table, rlg, plat, until=n, controls=sched)) is not None:
        marks.append(m)
        count += m.up == bool(direction)
        if count >= turns and m.cycle > hold_until:
            count, direction, reversals = 0, direction ^ 1, reversals + 1
            t = m.strobe + rng.randint(0, 6)
            if reversals == 2:                       # stop, then start the other way
                changes = [(t, 0, direction), (t + 1500, 1, direction)]
                hold_until = t + 1500
            else:
                changes = [(t, 1, direction)]
            for ch in changes:
                table.set_drive(*ch)
                drive.append(ch)
    return marks, drive, rates, steps, controls


def compare(p, marks, drive, rates, steps, controls, *, bias_cpr, mark_pos, n, margin=50):
    edges, rpos, bpos = brute_edges(p, drive, rates, steps, n)
    model = CoreModel(CORE_PARAMS, bias_cpr=bias_cpr, mark_pos=mark_pos).run(edges, controls=controls)
    limit = n - margin
    expected = [r for r in model.records
                if ((r["t_mark"] - CORE_PARAMS.timebase_init) & TB_MASK) + L_BIAS <= limit]
    fast = [m for m in marks if m.cycle <= limit]
    for i, (exp, m) in enumerate(zip(expected, fast)):
        diff = {k: (exp[k], m.record[k]) for k in exp if exp[k] != m.record[k]}
        assert not diff, f"record {i}: (model, fast) differ in {diff}"
        assert m.tick == (exp["t_mark"] - CORE_PARAMS.timebase_init) & TB_MASK
        assert m.cycle == m.tick + L_BIAS and m.strobe == m.cycle + 1
    assert len(expected) == len(fast)
    return expected, rpos, bpos


@pytest.mark.parametrize("seed,bias_cpr", [(1, 64), (2, 64), (3, 64), (4, 48)])
def test_closed_loop_against_core_model(seed, bias_cpr):
    n = 30_000
    p = params(seed)
    mark_pos = random.Random(seed).randrange(bias_cpr)
    marks, drive, rates, steps, controls = run_closed_loop(p, bias_cpr=bias_cpr, mark_pos=mark_pos,
                                                           seed=seed, n=n)
    recs, _, _ = compare(p, marks, drive, rates, steps, controls, bias_cpr=bias_cpr,
                         mark_pos=mark_pos, n=n)
    # the run exercised what it is meant to
    deltas = {r["bias_delta"] for r in recs}
    assert {bias_cpr, -bias_cpr, 0} <= deltas, deltas
    assert recs[0]["first"] == 1 and len(recs) > 20
    assert {r["plat_homed"] for r in recs} == {0, 1}
    assert len({r["plat_pos"] for r in recs}) > 3
    assert {r["ref_dir1"] for r in recs} == {0, 1}
    assert sum(1 for t, e, _ in drive if not e) == 1


def test_rlg_standing_still():
    """No RLG motion at all: every record stale, no reference edge, counts unchanged."""
    n = 12_000
    p = params(9, rlg_cpr=0)
    marks, drive, rates, steps, controls = run_closed_loop(p, bias_cpr=64, mark_pos=0, seed=9, n=n,
                                                           still_rlg=True)
    recs, _, _ = compare(p, marks, drive, rates, steps, controls, bias_cpr=64, mark_pos=0, n=n)
    assert len(recs) > 5
    assert all(r["rlg_stale"] and r["t_ref1"] == r["t_ref0"] == r["rlg_ref"] == 0 for r in recs)
    assert {r["rlg_mark"] for r in recs} == {CORE_PARAMS.rlg_init}


def creep_to(table, t, value):
    """Single-tick forward pulses from the stopped table at tick ``t`` until theta is within one
    pulse (alpha) below ``value``; returns the tick after the last pulse."""
    alpha = table.params.alpha
    while table.theta(t) < value - alpha:
        table.set_drive(t, 1, 1)
        table.set_drive(t + 1, 0, 1)
        t += 2
    return t


def bump(table, t, gap):
    """From rest just below a boundary: forward across it at ``t + 2``, back at ``t + 2 + gap``."""
    table.set_drive(t, 1, 1)                 # omega(t+1) = alpha
    table.set_drive(t + 1, 1, 0)             # omega(t+2) = 0
    if gap > 2:
        table.set_drive(t + 2, 0, 0)         # held at 0
    table.set_drive(t + gap, 1, 0)           # omega(t+gap+1) = -alpha
    table.set_drive(t + gap + 1, 0, 0)       # omega(t+gap+2) = 0


def wiggle(rlg, p, t, g, *, ref, chain):
    """RLG rates from tick ``t``: approach a boundary (the next reference boundary if ``ref``),
    cross it upwards at tick ``g``, then cross back and forth after the gaps ``chain``; returns
    the rate changes made and the tick after them."""
    e, f = ONE // 50, ONE // 5
    rho = rlg.rho(t)
    q = p.rlg_position(rho) + 1
    if ref:
        q += (1 - q) % 4
    bound = p.rlg_boundary(q)
    need = bound - ONE // 8 - rho                # rho(g - 1) = bound - 1/8 count
    steps = g - 1 - t
    seq = [need // steps] * (steps - 1)
    seq.append(need - sum(seq))
    seq.append(ONE // 8 + e)                     # up across at g
    above = True
    for gap in chain:
        seq += [0] * (gap - 1)
        seq.append(-(e + f) if above else e + f)
        above = not above
    changes = [(t + i, r) for i, r in enumerate(seq)]
    for tick, r in changes:
        rlg.set_rate(tick, r)
    return changes, t + len(seq)


def test_glitches_at_the_mark_and_on_the_rlg():
    """Turning points right on a boundary: a bias-mark crossing and its return 2 ticks apart
    (shorter than bias_hold) vanish, 3 ticks apart they are two marks; RLG crossings and returns
    one tick apart vanish (chains pair up in order), around the ticks at which marks sample the
    RLG and at reference edges."""
    p = params(11, rlg_cpr=0, quad_skew=ONE // 7)
    n = 16_000
    mark_pos = 20
    table, plat = TableTrajectory(p), PlatformTrajectory(p)
    flat = RlgTrajectory(p, table)
    table.set_drive(100, 1, 1)
    probe = FastCore(CORE_PARAMS, bias_cpr=64, mark_pos=mark_pos)
    first = [probe.next_mark(table, flat, plat, until=n) for _ in range(2)]
    value = (probe.index_position + mark_pos + 2 * 64) * D      # the third mark's boundary

    def stop_point(ts):
        trial = TableTrajectory(p)
        trial.set_drive(100, 1, 1)
        trial.set_drive(ts, 0, 1)
        return trial.theta(ts + 2000)

    ts = first[1].strobe + 1
    assert stop_point(ts) < value - D // 2
    while stop_point(ts + 1) < value - D // 2:
        ts += 1
    table.set_drive(ts, 0, 1)
    t = creep_to(table, ts + 600, value)
    bumps = []
    for gap in (2, 3, 2, 3):
        bump(table, t, gap)
        assert table.theta(t + 1) < value <= table.theta(t + 2)
        assert table.theta(t + gap + 2) < value <= table.theta(t + gap + 1)
        bumps.append(t + 2)
        t += gap + 20
    table.set_drive(t + 100, 1, 1)
    # where the marks sample the RLG (rlg_cpr = 0: the table does not move it)
    probe = FastCore(CORE_PARAMS, bias_cpr=64, mark_pos=mark_pos)
    samples = []
    while (m := probe.next_mark(table, flat, plat, until=n)) is not None:
        samples.append(m.tick + L_BIAS - L_RLG)
    rng = random.Random(5)
    targets = [(x + (0, -1, 1, -3, -2, 0)[i % 6], i % 2 == 0) for i, x in enumerate(samples)]
    targets += [(g, rng.random() < 0.5) for g in range(400, n - 100, 173)]
    targets.sort()
    rlg = RlgTrajectory(p, table)
    v = ONE // 10
    rates = [(50, v)]
    rlg.set_rate(50, v)
    t = 60
    for g, ref in targets:
        if g - 20 < t + 3:
            continue
        changes, t = wiggle(rlg, p, g - 20, g, ref=ref, chain=rng.choice([(1,), (1, 1), (2,), (1,)]))
        rates += changes + [(t, v)]
        rlg.set_rate(t, v)
    fc = FastCore(CORE_PARAMS, bias_cpr=64, mark_pos=mark_pos)
    marks = []
    while (m := fc.next_mark(table, rlg, plat, until=n)) is not None:
        marks.append(m)
    recs, rpos, _ = compare(p, marks, table.changes, rates, [], {}, bias_cpr=64,
                            mark_pos=mark_pos, n=n)
    tick = [(r["t_mark"] - CORE_PARAMS.timebase_init) & TB_MASK for r in recs]
    # the 2-tick bias bumps vanished, the 3-tick ones gave two records each
    near = [r for r, tk in zip(recs, tick) if any(0 <= tk - b < 6 for b in bumps)]
    assert [(r["dir"], r["bias_delta"]) for r in near] == [(1, 64), (0, 0), (1, 0), (0, 0)]
    # the RLG glitches mattered: counts and reference edges differ from the raw pin positions
    raw_refs = [u for u in range(1, n) if {rpos[u - 1] % 4, rpos[u] % 4} == {0, 1}]
    shifted = refs_moved = 0
    for r, tk in zip(recs, tick):
        x = tk + L_BIAS - L_RLG
        shifted += (r["rlg_mark"] - CORE_PARAMS.rlg_init - (rpos[x] - rpos[0])) % (1 << 32) != 0
        last_raw = max(u for u in raw_refs if u < x)
        refs_moved += r["t_ref1"] != CORE_PARAMS.timebase_init + last_raw
    assert shifted >= 2 and refs_moved >= 2, (shifted, refs_moved)
    assert any(r["rlg_stale"] for r in recs)      # two marks 3 ticks apart, no edge between


def test_peek_cycle_agrees_with_next_mark():
    """peek_cycle finds the cycle next_mark then returns, and takes nothing."""
    from sim.twin import build_setup
    setup = build_setup("ideal", seed=1)
    table, rlg, plat, fc = setup.make_trajectories()
    for t in range(0, 10_000, 1000):
        rlg.set_rate(t, 0)
    table.set_drive(10, 1, 1)
    until = 3 * 10**9
    found = []
    for _ in range(3):
        c = fc.peek_cycle(table, rlg, plat, until=until)
        assert c == fc.peek_cycle(table, rlg, plat, until=until)     # nothing taken
        mark = fc.next_mark(table, rlg, plat, until=until)
        assert mark is not None and mark.cycle == c
        found.append(c)
    assert found == sorted(found) and len(set(found)) == 3
