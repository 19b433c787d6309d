"""Cocotb bench of the platform motion controller (:class:`hdl.motion.PlatformMotion`).

A stepper + gear + encoder model closes the loop: every rising edge of ``step`` moves the motor
one step in the direction ``dir`` shows, and ``MOT_LATENCY`` ticks later the encoder count
(``position``) becomes ``base + sign * round(steps * counts_per_step)``. The ratio can be off from
the nominal one the host plans with (the main move then over- or undershoots), the encoder can be
mounted inverted (``dir_invert``), the motor can stall, and the test can push the encoder (a
disturbance). The model is event driven: it wakes on step edges only.

Every test records the inputs it applied (commands, levels, every encoder change) with their
ticks and every output change of the RTL, replays the inputs through
:class:`sim.motion_model.MotionModel` and requires identical output traces. The tests' own
assertions use the plant (where the platform really is) and continuous kinematics.
"""

import math
from fractions import Fraction

import cocotb
from cocotb.triggers import First, RisingEdge, Timer

from contract.states import (MotionState as S, MOT_CAUSE_TIMEOUT, MOT_CAUSE_FOLLOW, MOT_CAUSE_ESTOP,
                             MOT_CAUSE_DRIVE)
from contract.params import velocity_cap
from sim.motion_model import MotionModel, OUTPUTS
from tb_common import ClockedTB, PERIOD_NS, bench_config
from control_params import (MOT_V_MAX, MOT_V_APPROACH, MOT_ACCEL, MOT_COUNTS_PER_STEP,
                            MOT_TOLERANCE, MOT_SETTLE_TICKS, MOT_TIMEOUT_TICKS, MOT_FOLLOW_STEPS,
                            MOT_LATENCY, MOT_MOVE_STEPS)

CFG = bench_config()
W, F = CFG["step_width"], CFG["accel_frac"]
STAGES = CFG.get("config_stages", 2)
CAP = velocity_cap(W)
DEFAULTS = dict(v_max=MOT_V_MAX, v_approach=MOT_V_APPROACH, accel=MOT_ACCEL,
                tolerance=MOT_TOLERANCE, settle_ticks=MOT_SETTLE_TICKS,
                timeout_ticks=MOT_TIMEOUT_TICKS, follow_steps=MOT_FOLLOW_STEPS, dir_invert=0)
SIGNED = ("position", "target", "move_steps", "error")


class Plant:
    """Stepper, gear and encoder."""

    def __init__(self, position, counts_per_step=MOT_COUNTS_PER_STEP, inverted=False):
        self.base, self.n, self.ratio = position, 0, Fraction(counts_per_step)
        self.sign = -1 if inverted else 1
        self.stall_after = None      # pulses after which the motor no longer turns
        self.pulses = 0

    @property
    def position(self):
        return wrap32(self.base + self.sign * round(self.n * self.ratio))

    def set_ratio(self, counts_per_step):
        self.base, self.n, self.ratio = self.position, 0, Fraction(counts_per_step)

    def pulse(self, direction):
        self.pulses += 1
        if self.stall_after is None or self.pulses <= self.stall_after:
            self.n += 1 if direction else -1
        return self.position


class MotionTB(ClockedTB):
    def __init__(self, dut, *, position=1000, counts_per_step=MOT_COUNTS_PER_STEP,
                 inverted=False, **config):
        super().__init__(dut)
        self.plant = Plant(position, counts_per_step, inverted)
        self.levels0 = dict(DEFAULTS, position=position, target=position, move_steps=0,
                            estop=0, drive_fault=0)
        self.levels0.update(config)
        for name in ("go", "stop", "clear"):
            getattr(dut, name).value = 0
        for name, value in self.levels0.items():
            self._drive(name, value)
        self.events, self.trace, self.rises = {}, [], []

    def _drive(self, name, value):
        getattr(self.dut, name).value = value & ((1 << 32) - 1) if name in SIGNED else value

    async def start(self, reset_cycles=4):
        await super().start(reset_cycles)
        for name in OUTPUTS:
            cocotb.start_soon(self._watch(name))
        cocotb.start_soon(self._run_plant())

    def edge_tick(self):
        return math.ceil((cocotb.utils.get_sim_time("ns") - self.t0_ns) / PERIOD_NS)

    def read(self, name):
        v = getattr(self.dut, name).value
        return v.to_signed() if name in SIGNED else int(v)

    async def _watch(self, name):
        sig = getattr(self.dut, name)
        while True:
            await sig.value_change
            self.trace.append((self.edge_tick(), name, self.read(name)))

    def log(self, tick, **inputs):
        self.events.setdefault(tick, {}).update(inputs)

    async def _run_plant(self):
        while True:
            await RisingEdge(self.dut.step)
            tick = self.edge_tick()
            self.rises.append(tick)
            cocotb.start_soon(self.encoder(tick + MOT_LATENCY,
                                           self.plant.pulse(int(self.dut.dir.value))))

    async def encoder(self, tick, value):
        await self.until_tick(tick)
        if value != self.read("position"):
            self.dut.position.value = value & ((1 << 32) - 1)
            self.log(tick, position=value)

    async def push(self, counts, tick=None):
        """A disturbance: the encoder moves by ``counts`` without a step."""
        tick = self.tick_now() + 1 if tick is None else tick
        self.plant.base += counts
        await self.encoder(tick, self.plant.position)
        return tick

    async def command(self, name, tick=None):
        tick = self.tick_now() + 1 if tick is None else tick
        await self.until_tick(tick)
        getattr(self.dut, name).value = 1
        self.log(tick, **{name: 1})
        await Timer(PERIOD_NS, unit="ns")
        getattr(self.dut, name).value = 0
        return tick

    async def set(self, tick=None, **levels):
        tick = self.tick_now() + 1 if tick is None else tick
        await self.until_tick(tick)
        for name, value in levels.items():
            self._drive(name, value)
        self.log(tick, **levels)
        return tick

    async def move(self, counts, *, steps=None, tick=None):
        """Host side of a move: target = present position + ``counts``, main move planned with
        the nominal ratio; then go. Returns the tick of go."""
        target = wrap32(self.plant.position + counts)
        steps = round(counts / MOT_COUNTS_PER_STEP) if steps is None else steps
        t = await self.set(tick, target=target, move_steps=steps)
        return await self.command("go", t + 3)

    async def mid(self):
        """To the middle of the present cycle (from a clock edge: of the cycle it begins)."""
        await self.until_tick(self.edge_tick())

    async def next_step_edge(self):
        """To the middle of the first cycle of the next step pulse."""
        await RisingEdge(self.dut.step)
        await self.mid()

    async def wait_state(self, state, limit):
        """Waits (at most ``limit`` ticks) for ``state``; returns the tick it shows from, in
        the middle of that cycle."""
        deadline = self.edge_tick() + limit
        while self.read("state") != state:
            left = deadline - self.edge_tick()
            assert left > 0, (f"no state {S(state).name} in {limit} ticks, "
                              f"at {S(self.read('state')).name}")
            await First(self.dut.state.value_change, Timer(left * PERIOD_NS, unit="ns"))
        await self.mid()
        return self.changes("state")[-1][0]

    def go_ticks(self):
        return [t for t in sorted(self.events) if self.events[t].get("go")]

    def changes(self, name, after=-1):
        return [(t, v) for t, n, v in sorted(self.trace) if n == name and t > after]

    def value_at(self, name, tick):
        value = MotionModel(step_width=W, accel_frac=F, config_stages=STAGES).outputs()[name]
        for t, v in self.changes(name):
            if t > tick:
                break
            value = v
        return value

    def check_model(self):
        end = self.tick_now()
        model = MotionModel(step_width=W, accel_frac=F, config_stages=STAGES, **self.levels0)
        expected = sorted(model.run(self.events, end))
        got = sorted(t for t in self.trace if t[0] <= end)
        if got != expected:
            diff = next((i for i, (a, b) in enumerate(zip(got, expected)) if a != b),
                        min(len(got), len(expected)))
            raise AssertionError(f"RTL and model traces differ at entry {diff}: RTL "
                                 f"{got[diff:diff + 3]}, model {expected[diff:diff + 3]}")

    def assert_settled_at(self, target):
        assert self.read("state") == S.DONE and self.read("settled") == 1
        error = wrap32(target - self.plant.position)
        assert abs(error) <= MOT_TOLERANCE, (self.plant.position, target)
        assert self.read("error") == error
        assert self.read("enable") == 1 and self.read("moving") == 0


def wrap32(v):
    v &= (1 << 32) - 1
    return v - (1 << 32) if v >> 31 else v


def pulse_widths(tb):
    """(rise, high ticks, low ticks before the next rise) of every step pulse."""
    edges = tb.changes("step")
    rises = [t for t, v in edges if v]
    falls = [t for t, v in edges if not v]
    return [(r, f - r, (n - f) if n else None)
            for r, f, n in zip(rises, falls, rises[1:] + [None])]


def ramp_phase(rises, t0, v0, accel, cycles):
    """Kinematics of a ramp that starts in cycle ``t0`` at increment ``v0`` and changes by
    ``accel`` (2**-F units, signed) per cycle: after ``n`` cycles the NCO has integrated
    ``s(n) = (v0*n + accel/2**F * n*(n-1)/2) / 2**32`` steps; a step edge shows two cycles
    after the cycle whose sum carries (the carry is registered, then the pulse), so with a
    start phase ``p`` the ``j``-th step edge ``r_j`` satisfies
    ``s(r_j - 2 - t0) < j - p <= s(r_j - 1 - t0)``. Returns the
    interval of start phases consistent with every edge in the first ``cycles`` cycles (empty:
    the edges do not follow the ramp). Exact up to the NCO's truncation of the increment's
    fractional bits (< 1e-6 step here)."""
    def s(n):
        return Fraction(v0 * n * 2 ** F + accel * n * (n - 1) // 2, 2 ** (32 + F))
    lo, hi, used = Fraction(-10), Fraction(10), 0
    for j, r in enumerate(rises, 1):
        if r - t0 > cycles:
            break
        lo, hi, used = max(lo, j - s(r - 1 - t0)), min(hi, j - s(r - 2 - t0)), j
    return lo, hi, used


@cocotb.test()
async def move_reaches_target_and_settles(dut):
    """A 400-step move with the nominal ratio: exactly 400 steps, each pulse step_width ticks
    high and at least step_width low; the state runs ACCEL, CRUISE, DECEL, APPROACH, SETTLING,
    DONE; the platform ends on target, settled after settle_ticks within tolerance; the move
    crosses the 32-bit wrap of the encoder count."""
    start = (1 << 31) - 600
    tb = MotionTB(dut, position=start)
    await tb.start()
    target = wrap32(start + MOT_COUNTS_PER_STEP * MOT_MOVE_STEPS)
    t_go = await tb.move(MOT_COUNTS_PER_STEP * MOT_MOVE_STEPS)
    t_done = await tb.wait_state(S.DONE, 30_000)
    tb.assert_settled_at(target)
    assert tb.plant.position == target and target < 0
    assert tb.read("steps_issued") == MOT_MOVE_STEPS == len(tb.rises) == tb.plant.pulses
    assert [v for _, v in tb.changes("state")] == [S.ACCEL, S.CRUISE, S.DECEL, S.APPROACH,
                                                  S.SETTLING, S.DONE]
    t_settling = tb.changes("state")[-2][0]
    assert t_done - t_settling == MOT_SETTLE_TICKS
    assert tb.changes("enable") == [(t_go + 1, 1)] and tb.changes("dir") == [(t_go + 1, 1)]
    assert tb.changes("settled") == [(t_done, 1)] and tb.read("fault") == 0
    for rise, high, low in pulse_widths(tb):
        assert high == W and (low is None or low >= W), (rise, high, low)
    await tb.until_tick(t_done + 100)
    tb.check_model()


@cocotb.test()
async def moves_both_directions(dut):
    """Forward, then back from DONE (dir 0), then with an inverted encoder (dir_invert) and a
    2 % long gear (so the approach reverses): the direction output follows the encoder sense
    and every move ends on target."""
    tb = MotionTB(dut, position=-5000)
    await tb.start()
    for counts, expect_dir in ((900, 1), (-600, 0)):
        target = tb.plant.position + counts
        t_go = await tb.move(counts)
        await tb.wait_state(S.DONE, 30_000)
        tb.assert_settled_at(target)
        assert tb.value_at("dir", t_go + 1) == expect_dir
        assert tb.read("steps_issued") == abs(counts) // MOT_COUNTS_PER_STEP
    tb.plant.set_ratio("3.06")               # the approach has to correct both moves
    tb.plant.sign = -1                       # the encoder now counts down for dir = 1
    await tb.set(dir_invert=1)
    for counts, expect_dir in ((450, 0), (-300, 1)):
        target = tb.plant.position + counts
        t_go = await tb.move(counts)
        await tb.wait_state(S.DONE, 30_000)
        tb.assert_settled_at(target)
        assert tb.value_at("dir", t_go + 1) == expect_dir
        assert [v for _, v in tb.changes("dir", t_go + 1)] == [1 - expect_dir]   # reversed
    tb.check_model()


@cocotb.test()
async def profile_respects_vmax_and_accel(dut):
    """Step edges against the kinematics of a constant acceleration: the ramp up starts at
    v_approach with phase 0 and follows accel exactly; cruise intervals are 24 ticks (v_max)
    and none is shorter; braking follows -accel from v_max and ends (v_approach reached) within one
    approach step of the last step; a short move is triangular (no CRUISE, peak speed as
    predicted); v_max and v_approach above the cap are clamped to a step per 2*step_width."""
    tb = MotionTB(dut, position=0)
    await tb.start()
    n = 600
    t_go = await tb.move(MOT_COUNTS_PER_STEP * n)
    t_app = await tb.wait_state(S.APPROACH, 30_000)
    states = dict((v, t) for t, v in tb.changes("state", t_go))
    ramp = (MOT_V_MAX - MOT_V_APPROACH) * 2 ** F / MOT_ACCEL      # ticks
    assert abs(states[S.CRUISE] - (t_go + 1) - ramp) <= 2
    # ramp up: from the first ACCEL cycle, start phase 0
    lo, hi, used = ramp_phase(tb.rises, t_go + 1, MOT_V_APPROACH, MOT_ACCEL, int(ramp))
    assert lo <= 1e-6 and hi >= -1e-6 and used >= 35, (float(lo), float(hi), used)
    # ramp down: from the first DECEL cycle, some start phase
    t_dec = states[S.DECEL]
    braking = [r for r in tb.rises if r > t_dec]
    lo, hi, used = ramp_phase(braking, t_dec, MOT_V_MAX, -MOT_ACCEL, int(ramp))
    assert lo <= hi + 1e-6 and 0 <= hi and lo < 1 and used >= 35, (float(lo), float(hi), used)
    assert abs(t_app - t_dec - ramp) <= 2 ** 32 / MOT_V_APPROACH, (t_app - t_dec, ramp)
    intervals = [b - a for a, b in zip(tb.rises, tb.rises[1:])]
    assert min(intervals) == 2 ** 32 // MOT_V_MAX == 24
    cruise = [b - a for a, b in zip(tb.rises, tb.rises[1:]) if a > states[S.CRUISE] and b < t_dec]
    # 24 * v_max falls 16 short of 2**32: a 25-tick interval only every ~1e7 steps
    assert set(cruise) == {24} and len(cruise) > 500, cruise
    assert len(tb.rises) == n
    await tb.wait_state(S.DONE, 5_000)
    v0, a = MOT_V_APPROACH / 2 ** 32, MOT_ACCEL / 2 ** (32 + F)

    # short move: triangular
    short, mark = 40, len(tb.rises)
    t_go = await tb.move(MOT_COUNTS_PER_STEP * short)
    await tb.wait_state(S.DONE, 10_000)
    states = [v for _, v in tb.changes("state", t_go)]
    assert S.CRUISE not in states and states[:2] == [S.ACCEL, S.DECEL], states
    rises = tb.rises[mark:]
    shortest = min(b - a for a, b in zip(rises, rises[1:]))
    v_peak = math.sqrt(v0 ** 2 + a * short)               # half the steps accelerating
    assert 24 < shortest and abs(shortest - 1 / v_peak) <= 2, (shortest, 1 / v_peak)
    assert len(rises) == short

    # v_max and v_approach above the cap: clamped
    await tb.set(v_max=(1 << 32) // 3, v_approach=(1 << 32) - 1, accel=0xFFFF_FFFF)
    mark = len(tb.rises)
    await tb.move(MOT_COUNTS_PER_STEP * 100)
    await tb.wait_state(S.DONE, 10_000)
    widths = pulse_widths(tb)[mark:]
    assert all(h == W and (lo is None or lo >= W) for _, h, lo in widths), widths
    gaps = [b - a for a, b in zip(tb.rises[mark:], tb.rises[mark + 1:])]
    assert min(gaps) == 2 * W == round(2 ** 32 / CAP) and gaps.count(2 * W) > 90
    tb.check_model()


@cocotb.test()
async def ratio_error_corrected_by_approach(dut):
    """The gear is 3 % long: the main move overshoots, the approach reverses (dir change at an
    approach carry) and steps back until within tolerance. Then 3 % short: it undershoots and
    the approach carries on forward. Both end settled on target."""
    tb = MotionTB(dut, position=200, counts_per_step="3.09")
    await tb.start()
    target = tb.plant.position + MOT_COUNTS_PER_STEP * MOT_MOVE_STEPS
    await tb.move(MOT_COUNTS_PER_STEP * MOT_MOVE_STEPS)
    t_app = await tb.wait_state(S.APPROACH, 30_000)
    overshoot = tb.plant.position - target
    assert overshoot == round(MOT_MOVE_STEPS * Fraction("3.09")) - 1200 == 36
    await tb.wait_state(S.DONE, 10_000)
    tb.assert_settled_at(target)
    assert [v for _, v in tb.changes("dir", t_app)] == [0]
    back = tb.read("steps_issued") - MOT_MOVE_STEPS
    assert abs(overshoot - back * Fraction("3.09")) <= MOT_TOLERANCE + 3, back

    tb.plant.set_ratio("2.91")
    target = tb.plant.position - MOT_COUNTS_PER_STEP * MOT_MOVE_STEPS
    t_go = await tb.move(-MOT_COUNTS_PER_STEP * MOT_MOVE_STEPS)
    t_app = await tb.wait_state(S.APPROACH, 30_000)
    assert tb.plant.position - target == 36
    await tb.wait_state(S.DONE, 10_000)
    tb.assert_settled_at(target)
    assert tb.changes("dir", t_go) == [] and tb.read("dir") == 0    # never reversed
    assert tb.read("steps_issued") > MOT_MOVE_STEPS + 10
    tb.check_model()


@cocotb.test()
async def leaving_tolerance_restarts_approach(dut):
    """While SETTLING the encoder is pushed out of tolerance: back to APPROACH (from the third
    cycle after the count changed), steps to correct it, settles again; DONE comes settle_ticks
    after the last entry into SETTLING."""
    tb = MotionTB(dut, position=0)
    await tb.start()
    await tb.move(300)
    await tb.wait_state(S.SETTLING, 30_000)
    t_push = await tb.push(+10, tb.tick_now() + 50)
    t_done = await tb.wait_state(S.DONE, 10_000)
    states = tb.changes("state")
    i = next(k for k, (t, v) in enumerate(states) if t > t_push)
    assert states[i] == (t_push + 3, S.APPROACH), states
    assert [v for _, v in states[i:]] == [S.APPROACH, S.SETTLING, S.DONE]
    assert t_done - states[-2][0] == MOT_SETTLE_TICKS
    assert tb.read("steps_issued") == 100 + 3 and tb.value_at("dir", t_done) == 0
    tb.assert_settled_at(300)
    tb.check_model()


async def expect_fault(tb, cause, t_cause, t_fault):
    """Common checks: FAULT and enable low from ``t_fault``, no step edge after ``t_cause``
    (the cause acted in cycle ``t_cause``), ``step`` low from ``t_cause + 2`` at the
    latest."""
    await tb.until_tick(t_fault + 200)
    assert tb.value_at("state", t_fault - 1) != S.FAULT
    assert tb.value_at("state", t_fault) == S.FAULT
    assert tb.value_at("enable", t_fault - 1) == 1 and tb.value_at("enable", t_fault) == 0
    assert tb.read("fault") == 1 and tb.read("fault_cause") == cause
    assert all(r <= t_cause for r in tb.rises), (t_cause, tb.rises[-3:])
    assert tb.value_at("step", t_cause + 2) == 0 and tb.read("settled") == 0


async def clear_fault(tb):
    t = await tb.command("clear")
    await tb.until_tick(t + 3)
    assert tb.value_at("state", t + 1) == S.IDLE and tb.read("fault") == 0
    assert tb.read("fault_cause") == 0


async def clear_and_finish(tb, target):
    await clear_fault(tb)
    await tb.move(target - tb.plant.position)
    await tb.wait_state(S.DONE, 40_000)
    tb.assert_settled_at(target)


@cocotb.test()
async def stall_not_following_fault(dut):
    """The motor stalls after 150 steps: follow_steps steps after the encoder last changed the
    controller faults (cause bit 1); after clear a new move completes."""
    tb = MotionTB(dut, position=0)
    tb.plant.stall_after = 150
    await tb.start()
    await tb.move(1200)
    await tb.wait_state(S.FAULT, 30_000)
    last_change = max(t for t in tb.events if "position" in tb.events[t])
    counted = [r for r in tb.rises if r - 1 >= last_change]
    assert len(counted) == MOT_FOLLOW_STEPS, (last_change, counted)
    t_fault = counted[-1] + 2         # the comparison is registered
    await expect_fault(tb, MOT_CAUSE_FOLLOW, t_fault - 1, t_fault)
    assert tb.read("steps_issued") == 150 + MOT_FOLLOW_STEPS == tb.plant.pulses
    tb.plant.stall_after = None
    await clear_and_finish(tb, 1200)
    tb.check_model()


@cocotb.test()
async def timeout_fault(dut):
    """timeout_ticks = T shorter than the move: FAULT (cause bit 0) from cycle go + T + 2 (the
    comparison is registered); with the timeout disabled the same move completes; a move whose
    DONE shows at go + T + 1 is in time, one cycle later it faults."""
    T = 3000
    tb = MotionTB(dut, position=0, timeout_ticks=T)
    await tb.start()
    t_go = await tb.move(1200)
    await tb.wait_state(S.FAULT, 2 * T)
    await expect_fault(tb, MOT_CAUSE_TIMEOUT, t_go + T + 1, t_go + T + 2)
    await tb.set(timeout_ticks=0)
    await clear_and_finish(tb, 1200)
    assert tb.changes("state")[-1][0] - tb.go_ticks()[-1] > T
    # the boundary: a move that takes d ticks from go to DONE (the same each way) is in time
    # with T = d - 1, and faults with T = d - 2 in the cycle DONE would have shown
    t_go = await tb.move(300)
    d = await tb.wait_state(S.DONE, 10_000) - t_go
    await tb.set(timeout_ticks=d - 1)
    t_go = await tb.move(-300)
    assert await tb.wait_state(S.DONE, 10_000) - t_go == d
    await tb.until_tick(t_go + d + 100)
    assert tb.read("fault") == 0 and tb.read("state") == S.DONE
    await tb.set(timeout_ticks=d - 2)
    t_go = await tb.move(300)
    assert await tb.wait_state(S.FAULT, 10_000) == t_go + d
    assert tb.read("fault_cause") == MOT_CAUSE_TIMEOUT
    tb.check_model()


async def level_fault(dut, name, cause):
    tb = MotionTB(dut, position=0)
    await tb.start()
    await tb.move(1200)
    await tb.wait_state(S.CRUISE, 5_000)
    await tb.next_step_edge()                     # in the middle of a step pulse
    t_on = await tb.set(**{name: 1})
    await expect_fault(tb, cause, t_on, t_on + 1)
    assert tb.value_at("step", t_on) == 1 and tb.value_at("step", t_on + 1) == 0
    t_clear = await tb.command("clear")          # still asserted: stays in FAULT
    t_go = await tb.command("go", t_clear + 5)   # and go is ignored
    await tb.until_tick(t_go + 300)
    assert tb.read("state") == S.FAULT and tb.read("fault_cause") == cause
    assert tb.read("enable") == 0 and all(r <= t_on for r in tb.rises)
    await tb.set(**{name: 0})
    await clear_fault(tb)
    # asserted while IDLE, then while DONE (motor holding), then go: FAULT, enable low, no step
    for target in (1200, 600):
        enable = tb.read("enable")
        t_on = await tb.set(**{name: 1})
        await tb.command("go", t_on + 5)
        await tb.until_tick(t_on + 300)
        assert tb.value_at("state", t_on) in (S.IDLE, S.DONE)
        assert tb.value_at("state", t_on + 1) == S.FAULT and all(r <= t_on for r in tb.rises)
        assert tb.value_at("enable", t_on) == enable and tb.read("enable") == 0
        assert tb.read("fault_cause") == cause and tb.read("settled") == 0
        await tb.set(**{name: 0})
        await clear_and_finish(tb, target)
    tb.check_model()


@cocotb.test()
async def estop_mid_move(dut):
    """E-stop during cruise, in the middle of a step pulse: step low in the next cycle (within
    2), enable low, FAULT (cause bit 2); clear and go do nothing while it is held; after
    release and clear -> IDLE; an e-stop while IDLE or DONE faults too (enable drops) and blocks
    go; after each, release and clear, a move completes."""
    await level_fault(dut, "estop", MOT_CAUSE_ESTOP)


@cocotb.test()
async def drive_fault_mid_move(dut):
    """As the e-stop test, for the drive-fault input (cause bit 3)."""
    await level_fault(dut, "drive_fault", MOT_CAUSE_DRIVE)


@cocotb.test()
async def stop_command_mid_move(dut):
    """go during a move is ignored (no restart); stop during cruise: IDLE and enable low in the
    next cycle, the pulse in progress completes at full width, no further step; go from IDLE
    then completes the move."""
    tb = MotionTB(dut, position=0)
    await tb.start()
    await tb.move(1200)
    t_cruise = await tb.wait_state(S.CRUISE, 5_000)
    issued = tb.read("steps_issued")
    t_go = await tb.command("go", t_cruise + 10)
    await tb.until_tick(t_go + 100)
    assert tb.changes("state", t_cruise) == [] and tb.read("steps_issued") > issued
    await tb.next_step_edge()
    t_stop = await tb.command("stop")
    await tb.until_tick(t_stop + 300)
    assert tb.value_at("state", t_stop + 1) == S.IDLE and tb.value_at("enable", t_stop + 1) == 0
    assert all(r <= t_stop for r in tb.rises)
    assert pulse_widths(tb)[-1][1] == W and tb.read("fault") == 0 and tb.read("moving") == 0
    await tb.move(1200 - tb.plant.position)
    await tb.wait_state(S.DONE, 30_000)
    tb.assert_settled_at(1200)
    tb.check_model()


@cocotb.test()
async def configuration_changes_near_go_and_mid_move(dut):
    """v_approach changes in the cycle before go: with one configuration stage (or none) the
    ramp starts from the new rate, with two from the old one (step edges against the kinematics of both
    start rates); then accel doubles and v_max drops below the increment while accelerating,
    and v_approach changes back while braking. The move still ends on target with every step,
    and the model of this bench's configuration stages (not the other) gives the RTL's trace."""
    tb = MotionTB(dut, position=0)
    await tb.start()
    v_new = MOT_V_APPROACH * 3 // 2
    t = await tb.set(target=1200, move_steps=400)
    await tb.set(t + 2, v_approach=v_new)
    t_go = await tb.command("go", t + 3)
    t_acc = await tb.set(t_go + 1 + 600, accel=2 * MOT_ACCEL)
    await tb.set(t_acc + 100, v_max=MOT_V_MAX * 3 // 4)
    await tb.wait_state(S.DECEL, 30_000)
    await tb.set(tb.tick_now() + 50, v_approach=MOT_V_APPROACH)
    await tb.wait_state(S.DONE, 30_000)
    tb.assert_settled_at(1200)
    assert tb.read("steps_issued") == 400 == len(tb.rises)
    v0, v_other = (v_new, MOT_V_APPROACH) if STAGES <= 1 else (MOT_V_APPROACH, v_new)
    lo, hi, used = ramp_phase(tb.rises, t_go + 1, v0, MOT_ACCEL, 600)
    assert lo <= 1e-6 and hi >= -1e-6 and used >= 8, (float(lo), float(hi), used)
    lo, hi, _ = ramp_phase(tb.rises, t_go + 1, v_other, MOT_ACCEL, 600)
    assert lo > hi, (float(lo), float(hi))
    tb.check_model()
    end = tb.tick_now()
    other = MotionModel(step_width=W, accel_frac=F, config_stages=2 if STAGES < 2 else 1,
                        **tb.levels0)
    assert sorted(other.run(tb.events, end)) != sorted(t for t in tb.trace if t[0] <= end)
