"""Cocotb bench of the instrument emulator: random drive, rate and step inputs; every pin change
and sampled state against the closed-form trajectories of sim.trajectory, tick for tick (with the
servo-ripple table of the bench's parameters, if it has one)."""

import random

import cocotb
from cocotb.triggers import ReadOnly, FallingEdge
import math

from contract.emulator import EmulatorParams, ONE
from sim.trajectory import TableTrajectory, RlgTrajectory, PlatformTrajectory
from tb_common import ClockedTB, PinDriver, PERIOD_NS, bench_config
from emulator_params import TICKS, SEED

PARAMS = EmulatorParams(**bench_config()["params"])
PINS = ("rlg_a", "rlg_b", "bias_a", "bias_b", "bias_z", "plat_a", "plat_b", "plat_z")
M64 = (1 << 64) - 1


def stimulus(rng, n):
    """Input changes ``{port: [(tick, value)]}``: drive reversals (also mid-acceleration), a
    stop, RLG rates of both signs, step pulses with enable, stall and direction changes."""
    drive_en, drive_dir = [(40, 1)], [(40, 1)]
    t, d = 40, 1
    while t < n:
        t += rng.choice([rng.randint(20, 200), rng.randint(600, 4000)])
        if rng.random() < 0.1:
            drive_en += [(t, 0), (t + rng.randint(100, 900), 1)]
            t = drive_en[-1][0]
        else:
            d ^= 1
            drive_dir.append((t, d))
    rates, t = [], 0
    while t < n:
        t += rng.randint(1, 400)
        rates.append((t, rng.choice([0, rng.randint(-ONE // 20, ONE // 20), rng.randint(-99, 99)])))
    step, en, stall, pdir = [], [(0, 1)], [], []
    t = 20
    while t < n:
        w = rng.randint(1, 3)
        step += [(t, 1), (t + w, 0)]
        t += w + rng.randint(1, 25)
        if rng.random() < 0.03:
            en.append((t, rng.random() < 0.7))
        if rng.random() < 0.03:
            stall += [(t, 1), (t + rng.randint(5, 60), 0)]
        if rng.random() < 0.05:
            pdir.append((t, rng.random() < 0.5))
    clean = lambda ch: sorted({tk: int(v) for tk, v in ch if tk < n}.items())
    return {"bias_en": clean(drive_en), "bias_dir": clean(drive_dir),
            "rlg_rate": clean(rates), "plat_step": clean(step), "plat_en": clean(en),
            "plat_stall": clean(stall), "plat_dir": clean(pdir)}


def level_at(changes, tick):
    v = 0
    for t, val in changes:
        if t > tick:
            break
        v = val
    return v


def trajectories(inputs):
    """The closed-form model of the emulator for the same inputs."""
    table = TableTrajectory(PARAMS)
    en, dr = dict(inputs["bias_en"]), dict(inputs["bias_dir"])
    cur_en = cur_dir = 0
    for tick in sorted(set(en) | set(dr)):
        cur_en, cur_dir = en.get(tick, cur_en), dr.get(tick, cur_dir)
        table.set_drive(tick, cur_en, cur_dir)
    rlg = RlgTrajectory(PARAMS, table)
    for tick, r in inputs["rlg_rate"]:
        rlg.set_rate(tick, r)
    plat = PlatformTrajectory(PARAMS)
    # counted steps: plat_step high at t and low at t - 1, with plat_en and not plat_stall at t
    ens, stalls, dirs = (sorted(inputs[k]) for k in ("plat_en", "plat_stall", "plat_dir"))
    for tick, v in inputs["plat_step"]:
        if v and level_at(ens, tick) and not level_at(stalls, tick):
            plat.add_step(tick, level_at(dirs, tick))
    return table, rlg, plat


def expected_changes(table, rlg, plat, n):
    """Per pin, ``[(tick, level)]`` from the trajectories, the first entry the level at tick 0."""
    out = {name: [] for name in PINS}
    for t in range(n):
        levels = (*rlg.pins(t), *table.pins(t), *plat.pins(t))
        for name, lv in zip(PINS, levels):
            if not out[name] or out[name][-1][1] != lv:
                out[name].append((t, lv))
    return out


class EmulatorTB(ClockedTB):
    def __init__(self, dut):
        super().__init__(dut)
        for name in ("bias_en", "bias_dir", "plat_step", "plat_dir", "plat_en", "plat_stall",
                     "rlg_rate"):
            getattr(dut, name).value = 0
        self.seen = {name: [] for name in PINS}

    def edge_tick(self):
        """The tick whose cycle starts at the present rising edge."""
        return math.ceil((cocotb.utils.get_sim_time("ns") - self.t0_ns) / PERIOD_NS)

    async def watch(self, name):
        sig = getattr(self.dut, name)
        while True:
            await sig.value_change
            self.seen[name].append((self.edge_tick(), int(sig.value)))

    async def sample(self, ticks, out):
        dut = self.dut
        for tick in ticks:
            await self.until_tick(tick)
            await ReadOnly()
            out.append((tick, dut.omega.value.to_signed(), int(dut.theta_frac.value),
                        dut.bias_pos.value.to_signed(), dut.rlg_pos.value.to_signed(),
                        dut.plat_pos.value.to_signed()))
            await FallingEdge(dut.clk)


@cocotb.test()
async def pins_follow_trajectories(dut):
    """Every change of every pin at the tick the closed-form model gives, and the state
    registers equal to the model's at random ticks."""
    rng = random.Random(SEED)
    inputs = stimulus(rng, TICKS)
    tb = EmulatorTB(dut)
    await tb.start()
    # the levels of tick 0 (the reset values), then every change
    for name in PINS:
        tb.seen[name].append((0, int(getattr(dut, name).value)))
        cocotb.start_soon(tb.watch(name))
    driven = dict(inputs)
    driven["rlg_rate"] = [(t, r & M64) for t, r in inputs["rlg_rate"]]
    samples = []
    sample_ticks = sorted(rng.sample(range(1, TICKS - 10), 300))
    cocotb.start_soon(tb.sample(sample_ticks, samples))
    await PinDriver(tb, driven).run()
    await tb.until_tick(TICKS)

    table, rlg, plat = trajectories(inputs)
    expect = expected_changes(table, rlg, plat, TICKS)
    for name in PINS:
        seen = [(t, v) for t, v in tb.seen[name] if t < TICKS]
        # (a value_change with no net change of level is not a pin change)
        merged = [seen[0]] + [c for a, c in zip(seen, seen[1:]) if c[1] != a[1]]
        for i, (e, s) in enumerate(zip(expect[name], merged)):
            assert e == s, f"{name}: change {i}: model {e}, RTL {s}"
        assert len(expect[name]) == len(merged), (name, len(expect[name]), len(merged))
        assert len(merged) > 50, name

    k = PARAMS.bias_cpr_log2
    mods = (1 << (PARAMS.theta_int_bits + k), 1 << PARAMS.rho_int_bits, 1 << PARAMS.pi_int_bits)
    for tick, omega, frac, bpos, rpos, ppos in samples:
        assert omega == table.omega(tick), tick
        assert frac == table.theta(tick) & M64, tick
        assert (bpos - table.bias_position(tick)) % mods[0] == 0, tick
        assert (rpos - rlg.position(tick)) % mods[1] == 0, tick
        assert (ppos - plat.position(tick)) % mods[2] == 0, tick
    omegas = {table.omega(t) for t, *_ in samples}
    if PARAMS.ripple:
        # cruising at rippled speeds: +/-omega_max plus several sectors' offsets, both ways
        cruise = {d * PARAMS.omega_max + r for d in (1, -1) for r in PARAMS.ripple}
        assert len(omegas & cruise) > 6, sorted(omegas & cruise)
        assert max(omegas) > PARAMS.omega_max and min(omegas) < -PARAMS.omega_max
    else:
        assert max(omegas) == PARAMS.omega_max and min(omegas) == -PARAMS.omega_max
    assert len(omegas) > 20                 # sampled during accelerations too
    dut._log.info("pin changes: %s", {n: len(expect[n]) for n in PINS})
