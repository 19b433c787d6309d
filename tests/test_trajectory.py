"""sim.trajectory against brute-force stepping of the docs/twin.md §1 recurrences, tick by tick,
with and without the servo-ripple table."""

import random

import pytest

from contract.emulator import EmulatorParams, ONE
from contract.quadrature import channel_levels
from sim.trajectory import TableTrajectory, RlgTrajectory, PlatformTrajectory

N = 2500


def random_ripple(rng, omega_max):
    """A servo-ripple table: 2..32 sectors, offsets up to 60 % of omega_max, some repeated."""
    n = 1 << rng.randint(1, 5)
    lim = omega_max * 3 // 5
    return tuple(rng.choice([rng.randint(-lim, lim), rng.randint(-99, 99), 0]) for _ in range(n))


def random_params(rng, *, ripple=False, **kw):
    k = rng.randint(2, 6)
    omega_max = (ONE >> k) // rng.randint(3, 9)
    if ripple:                  # (its own generator: the same scenario as without ripple)
        kw.setdefault("ripple", random_ripple(random.Random(omega_max), omega_max))
    # at most about half an RLG count per tick from the table (the searches' tests assume
    # at most one boundary per tick)
    base = dict(
        rlg_cpr=rng.randint(0, (ONE // 3) // omega_max), bias_cpr_log2=k, bias_index_pos=rng.randrange(1 << k),
        omega_max=omega_max, alpha=max(1, omega_max // rng.randint(1, 60) + rng.randint(-3, 3)),
        plat_step_inc=rng.randint(1, 1 << 32), plat_cpr_log2=rng.randint(2, 5),
        quad_skew=rng.randint(-(1 << 62), 1 << 62), theta0=rng.randint(-ONE * 3, ONE * 3),
        phi0=rng.randint(-ONE * 50, ONE * 50), pi0=rng.randint(-(1 << 40), 1 << 40))
    base.update(kw)
    base["plat_index_pos"] = rng.randrange(1 << base["plat_cpr_log2"])
    return EmulatorParams(**base)


def random_drive(rng, n, changes):
    """Drive changes ``[(tick, en, dir)]``, including same-tick replacements."""
    ticks = sorted(rng.randrange(n) for _ in range(changes))
    out = [(t, rng.random() < 0.8, rng.random() < 0.5) for t in ticks]
    if out:
        t = out[len(out) // 2][0]
        out.insert(len(out) // 2 + 1, (t, True, rng.random() < 0.5))
    return out


def brute_table(p, drive, n, targets=None):
    """theta[0..n], omega[0..n] by the recurrence (the ripple offset of sector ``floor(theta *
    sectors / 2**64) mod sectors`` added to the target while enabled)."""
    theta, omega = [p.theta0], [0]
    en = d = 0
    changes = {}
    for t, e, dr in drive:
        changes[t] = (e, dr)
    for t in range(n):
        if t in changes:
            en, d = changes[t]
        target = (p.omega_max if d else -p.omega_max) if en else 0
        if en and p.ripple:
            sectors = len(p.ripple)
            target += p.ripple[(theta[-1] * sectors // ONE) % sectors]
        w = omega[-1]
        if targets is not None:
            targets.append(target)
        theta.append(theta[-1] + w)
        omega.append(w + max(-p.alpha, min(p.alpha, target - w)))
    return theta, omega


def brute_rho(p, omega, rates, n):
    rho, phi = [p.rho0], [p.phi0]
    r = 0
    changes = dict(rates)
    for t in range(n):
        r = changes.get(t, r)
        rho.append(rho[-1] + omega[t] * p.rlg_cpr + r)
        phi.append(phi[-1] + r)
    return rho, phi


def rlg_position_by_boundaries(p, rho):
    """Largest n with boundary(n) <= rho, boundaries n*2^64 (+ skew when n is odd)."""
    n = rho // ONE + 1
    while p.rlg_boundary(n) > rho:
        n -= 1
    return n


def make(seed, *, drive_changes=8, rate_changes=40, ripple=False):
    rng = random.Random(seed)
    p = random_params(rng, ripple=ripple)
    drive = random_drive(rng, N, drive_changes)
    table = TableTrajectory(p)
    for t, e, d in drive:
        table.set_drive(t, e, d)
    rate_ticks = sorted(set(rng.randrange(N) for _ in range(rate_changes)))
    lim = ONE // 4
    rates = [(t, rng.choice([0, rng.randint(-lim, lim), rng.randint(-1000, 1000)])) for t in rate_ticks]
    rlg = RlgTrajectory(p, table)
    for t, r in rates:
        rlg.set_rate(t, r)
    theta, omega = brute_table(p, drive, N + 1)
    rho, phi = brute_rho(p, omega, rates, N + 1)
    return rng, p, table, rlg, theta, omega, rho, phi


@pytest.mark.parametrize("ripple", [False, True])
@pytest.mark.parametrize("seed", range(6))
def test_table_and_rlg_every_tick(seed, ripple):
    _, p, table, rlg, theta, omega, rho, phi = make(seed, ripple=ripple)
    k = p.bias_cpr_log2
    for t in range(N):
        assert table.theta(t) == theta[t], t
        assert table.omega(t) == omega[t], t
        assert rlg.rho(t) == rho[t], t
        assert rlg.phi(t) == phi[t], t
        assert table.bias_position(t) == theta[t] * (1 << k) // ONE
        pos = rlg_position_by_boundaries(p, rho[t])
        assert rlg.position(t) == pos
        assert rlg.pins(t) == channel_levels(pos)
        bpos = table.bias_position(t)
        assert table.pins(t) == (*channel_levels(bpos), int(bpos % (1 << k) == p.bias_index_pos))
    # the scenario had reversals, stops and both table directions
    assert min(omega) < 0 < max(omega) or p.omega_max == 0
    if ripple:                  # ... and the ripple changed the cruise speed
        assert len({w for w in omega if abs(w) > p.omega_max // 3}) > 4


@pytest.mark.parametrize("ripple", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_knots(seed, ripple):
    """knots: every drive change, and the tick at which omega first lands on its target after
    it (when it was not there already), by brute force."""
    rng = random.Random(seed + 400)
    p = random_params(rng, ripple=ripple)
    drive = random_drive(rng, N, 10)
    targets = []
    theta, omega = brute_table(p, drive, N + 1, targets)
    table = TableTrajectory(p)
    for t, e, d in drive:
        table.set_drive(t, e, d)
    table.plan(N)
    ticks = sorted({t for t, _, _ in drive})
    expect = [0]
    for i, t in enumerate(ticks):
        expect.append(t)
        end = ticks[i + 1] if i + 1 < len(ticks) else N
        if omega[t] != targets[t]:
            land = next((u for u in range(t + 1, end + 1) if omega[u] == targets[u - 1]), None)
            if land is not None and land < end:
                expect.append(land)
    got = [k for k in table.knots if k < N]
    assert got == sorted(set(expect)), (got, expect)


def test_ripple_queries_out_of_order():
    """The lazily planned ripple segments do not depend on the order of the queries."""
    rng = random.Random(77)
    p = random_params(rng, ripple=True)
    drive = [(5, True, True), (900, True, False), (1700, False, False), (2000, True, True)]
    theta, omega = brute_table(p, drive, N + 1)
    table = TableTrajectory(p)
    for t, e, d in drive:
        table.set_drive(t, e, d)
    ticks = list(range(N))
    rng.shuffle(ticks)
    for t in ticks:
        assert (table.theta(t), table.omega(t)) == (theta[t], omega[t]), t
    table = TableTrajectory(p)              # queries far ahead between drive changes
    for t, e, d in drive:
        table.theta(N)
        table.set_drive(t, e, d)
    assert [table.theta(t) for t in range(N)] == theta[:N]


def brute_crossings(xs, base, period, t0, t1):
    out = []
    for t in range(t0, t1):
        a, b = xs[t - 1], xs[t]
        ja, jb = (a - base) // period, (b - base) // period     # boundaries <= value
        if jb > ja:
            assert jb == ja + 1
            out.append((t, True, base + jb * period))
        elif jb < ja:
            assert jb == ja - 1
            out.append((t, False, base + ja * period))
    return out


@pytest.mark.parametrize("ripple", [False, True])
@pytest.mark.parametrize("seed", range(6))
def test_crossing_searches(seed, ripple):
    rng, p, table, rlg, theta, omega, rho, phi = make(seed + 100, ripple=ripple)
    cases = [(table, theta, ONE >> p.bias_cpr_log2), (rlg, rho, ONE)]
    checked = 0
    for obj, xs, unit in cases:
        for _ in range(60):
            period = unit * rng.randint(1, 6)
            base = rng.randint(-period * 3, period * 3)
            t0 = rng.randint(1, N - 2)
            t1 = rng.randint(t0, N)
            expect = brute_crossings(xs, base, period, t0, t1)
            first = obj.first_crossing(t0, t1, base, period)
            last = obj.last_crossing(t1, t0, base, period)
            assert first == (expect[0] if expect else None), (t0, t1)
            assert last == (expect[-1] if expect else None), (t0, t1)
            checked += len(expect)
    assert checked > 100


@pytest.mark.parametrize("ripple", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_named_searches(seed, ripple):
    rng, p, table, rlg, theta, omega, rho, phi = make(seed + 200, ripple=ripple)
    k = p.bias_cpr_log2
    bpos = [x * (1 << k) // ONE for x in theta]
    rpos = [rlg_position_by_boundaries(p, x) for x in rho]
    for _ in range(40):
        t0, t1 = sorted(rng.randint(1, N) for _ in range(2))
        target = rng.randint(min(bpos), max(bpos) + 1)
        exp = next(((t, bpos[t] > bpos[t - 1]) for t in range(t0, t1)
                    if (bpos[t - 1] >= target) != (bpos[t] >= target)), None)
        assert table.next_bias_crossing(t0, t1, target) == exp
        period = rng.choice([None, 1 << k])
        hit = (lambda b: b == target) if period is None else (lambda b: (b - target) % period == 0)
        exp = next((t for t in range(t0, t1) if hit(bpos[t]) and not hit(bpos[t - 1])), None)
        assert table.next_bias_position(t0, t1, target, period) == exp
        exp = next(((t, bpos[t] > bpos[t - 1]) for t in range(t0, t1) if bpos[t] != bpos[t - 1]),
                   None)
        assert table.next_bias_change(t0, t1) == exp
        refs = [(t, rpos[t] > rpos[t - 1], max(rpos[t], rpos[t - 1])) for t in range(t0, t1)
                if {rpos[t] % 4, rpos[t - 1] % 4} == {0, 1} and rpos[t] != rpos[t - 1]]
        assert rlg.last_ref_crossing(t1, t0) == (refs[-1] if refs else None)
        assert rlg.next_ref_crossing(t0, t1) == (refs[0] if refs else None)


@pytest.mark.parametrize("seed", range(4))
def test_platform(seed):
    rng = random.Random(seed + 300)
    p = random_params(rng, plat_step_inc=rng.choice([1 << 32, rng.randint(1 << 29, 1 << 32)]))
    # pin-level inputs: plat_step pulses, plat_en, plat_stall and plat_dir levels per tick
    step = [0] * N
    t = 5
    while t < N - 10:
        w = rng.randint(1, 4)
        step[t:t + w] = [1] * w
        t += w + rng.randint(1, 6)
    en = [int(rng.random() < 0.9) for _ in range(N)]
    stall = [int(rng.random() < 0.05) for _ in range(N)]
    dirs, d = [], 1
    for _ in range(N):
        d ^= rng.random() < 0.03
        dirs.append(d)
    pi, prev = [p.pi0], 0
    counted = []
    for t in range(N):
        rise = step[t] and not prev
        prev = step[t]
        if rise and en[t] and not stall[t]:
            counted.append((t, dirs[t]))
            pi.append(pi[-1] + (p.plat_step_inc if dirs[t] else -p.plat_step_inc))
        else:
            pi.append(pi[-1])
    plat = PlatformTrajectory(p)
    half = len(counted) // 2
    for tk, up in counted[:half]:
        plat.add_step(tk, up)
    plat.add_steps([c[0] for c in counted[half:]], [c[1] for c in counted[half:]])
    mask = (1 << p.plat_cpr_log2) - 1
    pos = [x >> 32 for x in pi]
    for t in range(N):
        assert plat.pi(t) == pi[t]
        assert plat.position(t) == pos[t]
        assert plat.pins(t) == (*channel_levels(pos[t]), int(pos[t] & mask == p.plat_index_pos))
    entries = [t for t in range(1, N) if pos[t] != pos[t - 1] and pos[t] & mask == p.plat_index_pos]
    assert plat.index_entries == entries
    for t0 in (0, N // 3, N // 2):
        assert plat.first_index_entry(t0) == next((e for e in entries if e >= t0), None)
    assert len(set(pos)) > 3


def test_set_drive_and_rate_order():
    p = EmulatorParams(omega_max=1 << 50, alpha=1 << 45, rlg_cpr=3, bias_cpr_log2=8)
    table = TableTrajectory(p)
    table.set_drive(10, 1, 1)
    with pytest.raises(ValueError):
        table.set_drive(9, 0, 0)
    rlg = RlgTrajectory(p, table)
    rlg.set_rate(5, 7)
    rlg.set_rate(5, 0)            # back to the previous value: the segment disappears
    assert rlg.segments == 1
    with pytest.raises(ValueError):
        rlg.set_rate(4, 1)


def test_platform_truncate_takes_back_later_steps():
    """truncate() restores the state as if the later steps had never been added."""
    from contract.emulator import EmulatorParams
    p = EmulatorParams(plat_step_inc=3 << 30, plat_cpr_log2=4, plat_index_pos=2, pi0=0)
    a, b = PlatformTrajectory(p), PlatformTrajectory(p)
    ticks = list(range(10, 400, 7))
    ups = [1] * 40 + [0] * (len(ticks) - 40)
    a.add_steps(ticks[:30], ups[:30])
    a.add_steps(ticks[30:], ups[30:])
    b.add_steps(ticks[:25], ups[:25])
    assert a.truncate(ticks[24] + 3) == len(ticks) - 25
    assert a.steps == b.steps == 25
    assert a.index_entries == b.index_entries
    assert all(a.pi(t) == b.pi(t) for t in range(0, 450))
