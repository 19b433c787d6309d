"""Cocotb bench of the bias sequencer (:class:`hdl.sequencer.BiasSequencer`).

A bias-table model (integer kinematics, one update per tick) turns the table while the motor is
enabled, accelerating toward full speed in the commanded direction, coasting down when the motor
is off, and strobes ``mark`` at every crossing of a revolution boundary, in either direction, so
after a reversal it produces the turnaround crossing the sequencer counts. It is event driven:
it previews its motion in Python up to the next crossing and sleeps until then or until the
motor command changes, so no Python runs per clock cycle.

Every test records all the inputs it applied, with their ticks, and every output change of the
RTL; the inputs are then replayed through :class:`sim.sequencer_model.SequencerModel` and the
output traces must be identical. The tests' own assertions are checked against the table's
physics (which marks the reversals happen at) and against ticks read off the stimulus.
"""

import math

import cocotb
from cocotb.triggers import First, Timer

from contract.states import SeqState, SEQ_CAUSE_TIMEOUT, SEQ_CAUSE_ESTOP, SEQ_CAUSE_DRIVE
from sim.sequencer_model import SequencerModel, OUTPUTS
from tb_common import ClockedTB, PERIOD_NS, bench_config
from control_params import (TABLE_REV_TICKS, TABLE_RAMP_TICKS, TABLE_COAST_TICKS,
                            TABLE_START_PHASE, TABLE_UNITS, SEQ_TURNS, SEQ_MARK_TIMEOUT,
                            SEQ_CYCLES)

CFG = bench_config()
REV_INIT = CFG["reversals_init"]


class BiasTable:
    """Table kinematics in integer position units (``TABLE_UNITS`` per revolution).

    The command of cycle ``t`` acts on tick ``t``: ``pos += vel``, then ``vel`` moves toward the
    commanded velocity (``acc`` per tick under power, ``fric`` when coasting). A crossing of
    ``k * TABLE_UNITS`` during tick ``t`` is strobed as a mark in cycle ``t + 1``; mark ``k`` is
    the same place whichever way it is crossed.
    """

    def __init__(self, *, rev_ticks=TABLE_REV_TICKS, ramp_ticks=TABLE_RAMP_TICKS,
                 coast_ticks=TABLE_COAST_TICKS, phase=TABLE_START_PHASE):
        self.vmax = TABLE_UNITS // rev_ticks
        self.acc = -(-self.vmax // ramp_ticks)
        self.fric = -(-self.vmax // coast_ticks)
        self.pos, self.vel, self.tick = int(phase * TABLE_UNITS), 0, 0
        self.jam_from = None          # from this tick on the table is stuck (vel 0)
        self.crossings = []           # (cycle, direction, mark index)

    def _one(self, state, en, fwd):
        pos, vel, tick = state
        new = pos + vel
        if self.jam_from is not None and tick >= self.jam_from:
            vel = 0
        else:
            target = (self.vmax if fwd else -self.vmax) if en else 0
            rate = self.acc if en else self.fric
            vel = min(vel + rate, target) if vel < target else max(vel - rate, target)
        crossing = None
        k_old, k_new = pos // TABLE_UNITS, new // TABLE_UNITS
        if k_new != k_old:
            crossing = (tick + 1, int(k_new > k_old), max(k_new, k_old))
        return (new, vel, tick + 1), crossing

    def preview(self, en, fwd, horizon=20 * TABLE_REV_TICKS):
        """Ticks from now until the next crossing shows, with the command held, or None."""
        state = (self.pos, self.vel, self.tick)
        for n in range(1, horizon + 1):
            state, crossing = self._one(state, en, fwd)
            if crossing:
                return n
            if state[1] == 0 and not en:
                return None
        return None

    def advance(self, n, en, fwd):
        """Applies the command to the next ``n`` ticks; returns the last crossing, if any."""
        state, last = (self.pos, self.vel, self.tick), None
        for _ in range(n):
            state, crossing = self._one(state, en, fwd)
            if crossing:
                self.crossings.append(crossing)
                last = crossing
        self.pos, self.vel, self.tick = state
        return last


class SeqTB(ClockedTB):
    """Drives the sequencer, logs its inputs as model events and its output changes."""

    def __init__(self, dut, *, turns=SEQ_TURNS, mark_timeout=SEQ_MARK_TIMEOUT, table=True):
        super().__init__(dut)
        self.levels0 = dict(turns=turns, mark_timeout=mark_timeout)
        for name in ("mark", "mark_dir", "start", "stop", "clear", "estop", "drive_fault"):
            getattr(dut, name).value = 0
        dut.turns.value, dut.mark_timeout.value = turns, mark_timeout
        self.events, self.trace = {}, []
        self.table = BiasTable() if table else None

    async def start(self, reset_cycles=4):
        await super().start(reset_cycles)
        for name in OUTPUTS:
            cocotb.start_soon(self._watch(name))
        if self.table:
            cocotb.start_soon(self._run_table())

    def edge_tick(self):
        """The cycle that the rising edge now being processed begins."""
        return math.ceil((cocotb.utils.get_sim_time("ns") - self.t0_ns) / PERIOD_NS)

    def out(self, name):
        return int(getattr(self.dut, name).value)

    async def _watch(self, name):
        sig = getattr(self.dut, name)
        while True:
            await sig.value_change
            self.trace.append((self.edge_tick(), name, int(sig.value)))

    def log(self, tick, **inputs):
        self.events.setdefault(tick, {}).update(inputs)

    async def _pulse(self, tick, names, **with_levels):
        await self.until_tick(tick)
        for level, value in with_levels.items():
            getattr(self.dut, level).value = value
        for name in names:
            getattr(self.dut, name).value = 1
        self.log(tick, **dict.fromkeys(names, 1), **with_levels)
        await Timer(PERIOD_NS, unit="ns")
        for name in names:
            getattr(self.dut, name).value = 0

    async def command(self, name, tick=None, *, also=()):
        """A one-cycle ``start``/``stop``/``clear`` (with the strobes ``also``) in cycle
        ``tick`` (default: the next)."""
        tick = self.tick_now() + 1 if tick is None else tick
        await self._pulse(tick, (name,) + tuple(also))
        return tick

    async def mark(self, tick, direction):
        await self._pulse(tick, ("mark",), mark_dir=direction)

    async def level(self, name, value, tick=None):
        tick = self.tick_now() + 1 if tick is None else tick
        await self.until_tick(tick)
        getattr(self.dut, name).value = value
        self.log(tick, **{name: value})
        return tick

    async def _run_table(self):
        dut, table = self.dut, self.table
        en_sig, dir_sig = dut.motor_en, dut.motor_dir
        while True:
            en, fwd = int(en_sig.value), int(dir_sig.value)
            n = table.preview(en, fwd)
            waits = [en_sig.value_change, dir_sig.value_change]
            timer = None
            if n is not None:
                timer = Timer(self.t0_ns + (table.tick + n) * PERIOD_NS
                              - cocotb.utils.get_sim_time("ns"), unit="ns")
                waits.append(timer)
            fired = await First(*waits)
            k = table.tick + n if fired is timer else self.edge_tick()
            crossing = table.advance(k - table.tick, en, fwd)
            if crossing and crossing[0] == k:
                cocotb.start_soon(self.mark(k, crossing[1]))

    async def run_until(self, tick):
        await self.until_tick(tick)

    def check_model(self, end_tick=None):
        """Replays the logged inputs through the model: its output trace must be the RTL's."""
        end = self.tick_now() if end_tick is None else end_tick
        model = SequencerModel(reversals_init=REV_INIT, **self.levels0)
        expected = model.run(self.events, end)
        got = sorted(t for t in self.trace if t[0] <= end)
        expected.sort()
        assert got == expected, first_difference(got, expected)
        return model

    def changes(self, name):
        return [(t, v) for t, n, v in sorted(self.trace) if n == name]

    def value_at(self, name, tick, initial=0):
        value = initial
        for t, v in self.changes(name):
            if t > tick:
                break
            value = v
        return value


def first_difference(got, expected):
    for i, (a, b) in enumerate(zip(got, expected)):
        if a != b:
            return f"RTL and model traces differ at entry {i}: RTL {a}, model {b}"
    return f"traces differ in length: RTL {len(got)}, model {len(expected)}"


def reversal_marks(tb):
    """Mark index and cycle of every crossing after which ``motor_dir`` changed."""
    dir_changes = {t for t, _ in tb.changes("motor_dir")[1:]}     # [0] is the start
    return [(k, c, d) for c, d, k in tb.table.crossings if c + 1 in dir_changes]


async def run_reversals(dut, turns, cycles=SEQ_CYCLES):
    """Start, run ``cycles`` bias cycles, stop; returns the bench."""
    tb = SeqTB(dut, turns=turns)
    await tb.start()
    t_start = await tb.command("start", 10)
    eff = turns or 1
    per_cycle = 2 * (eff + 1) * TABLE_REV_TICKS
    await tb.run_until(t_start + cycles * per_cycle + 2 * TABLE_REV_TICKS)
    t_stop = await tb.command("stop")
    await tb.run_until(t_stop + 2 * TABLE_COAST_TICKS)

    # the motor came on forward in the cycle after start and went off after stop
    assert tb.changes("motor_en") == [(t_start + 1, 1), (t_stop + 1, 0)]
    assert tb.changes("motor_dir")[0] == (t_start + 1, 1)
    # physics: the table turns back and forth between two marks exactly `eff` revolutions
    # apart, and every reversal is commanded in the cycle after a crossing of one of them
    revs = reversal_marks(tb)
    assert len(revs) >= 2 * cycles, revs
    first_fwd = next(k for c, d, k in tb.table.crossings if d == 1 and c > t_start)
    for i, (k, cycle, direction) in enumerate(revs):
        assert direction == (1 if i % 2 == 0 else 0), revs
        assert k == first_fwd + eff - (0 if i % 2 == 0 else eff), (i, revs, first_fwd)
    # between the turnaround crossing and the next reversal crossing: `eff` whole revolutions
    for (k0, c0, _), (k1, c1, _) in zip(revs, revs[1:]):
        turnaround = next(x for x in tb.table.crossings if x[0] > c0)
        assert turnaround[2] == k0 and abs(k1 - k0) == eff, (turnaround, k0, k1)
    n_rev = len(tb.changes("motor_dir")) - 1
    assert tb.out("reversals") == (REV_INIT + n_rev) % (1 << 16) and n_rev == len(revs)
    assert tb.out("state") == SeqState.IDLE and not tb.out("fault")
    tb.check_model()
    return tb


@cocotb.test()
async def start_and_reversals(dut):
    """Start forward; the table then turns exactly `turns` whole revolutions between each
    turnaround crossing and the reversal crossing, reversing at the same two marks every bias
    cycle; `turn` counts the crossings in the commanded direction; `reversals` wraps; stop
    turns the motor off. The RTL's output trace equals the model's."""
    tb = await run_reversals(dut, SEQ_TURNS)
    turns = [v for _, v in tb.changes("turn")]
    pattern = list(range(1, SEQ_TURNS + 1)) + [0]
    assert turns[:3 * len(pattern)] == pattern * 3, turns
    states = [v for _, v in tb.changes("state")]
    assert states[:4] == [SeqState.FORWARD, SeqState.BACKWARD, SeqState.FORWARD,
                          SeqState.BACKWARD]
    assert REV_INIT + len(reversal_marks(tb)) > 1 << 16       # the counter did wrap


@cocotb.test()
async def turns_one(dut):
    """turns = 1: one whole revolution per direction, reversing at two adjacent marks."""
    await run_reversals(dut, 1, cycles=4)


@cocotb.test()
async def turns_zero_is_one(dut):
    """turns = 0 is taken as 1."""
    await run_reversals(dut, 0, cycles=4)


@cocotb.test()
async def stop_and_restart(dut):
    """stop just before a mark: motor off and IDLE in the next cycle; the crossings of the
    coasting table change nothing; start again counts from zero (reversal at the turns+1-th
    forward crossing after the restart)."""
    tb = SeqTB(dut)
    await tb.start()
    await tb.command("start", 10)
    await tb.run_until(10 + 2 * TABLE_REV_TICKS)
    while True:                     # stop 3 cycles before a forward crossing
        crossing = tb.table.tick + tb.table.preview(1, 1)
        if crossing - 3 > tb.tick_now():
            break
        await tb.run_until(crossing + 2)
    t_stop = await tb.command("stop", crossing - 3)
    await tb.run_until(t_stop + 2 * TABLE_COAST_TICKS)
    assert tb.value_at("motor_en", t_stop) == 1 and tb.value_at("motor_en", t_stop + 1) == 0
    assert tb.value_at("state", t_stop + 1) == SeqState.IDLE
    coast = [x for x in tb.table.crossings if x[0] > t_stop]
    assert coast, "the table should cross a mark while coasting"
    quiet = [t for t, *_ in tb.trace if t > t_stop + 1]
    assert not quiet, tb.trace
    t_restart = await tb.command("start")
    await tb.run_until(t_restart + (SEQ_TURNS + 3) * TABLE_REV_TICKS)
    fwd = [x for x in tb.table.crossings if x[0] > t_restart and x[1] == 1]
    dir_change = next(t for t, v in tb.changes("motor_dir") if t > t_restart + 1)
    assert dir_change == fwd[SEQ_TURNS][0] + 1, (dir_change, fwd)
    assert tb.value_at("turn", t_restart + 1) == 0
    tb.check_model()


async def start_running(tb, t=10):
    await tb.start()
    await tb.command("start", t)
    await tb.run_until(t + 3 * TABLE_REV_TICKS)


@cocotb.test()
async def mark_timeout_fault(dut):
    """The table jams: exactly mark_timeout cycles after the last mark the sequencer faults
    (cause bit 0) and the motor is off in that same cycle; clear returns to IDLE."""
    tb = SeqTB(dut)
    await start_running(tb)
    tb.table.jam_from = tb.tick_now() + 5
    await tb.run_until(tb.tick_now() + 3 * SEQ_MARK_TIMEOUT)
    last_mark = max(t for t in tb.events if tb.events[t].get("mark"))
    t_fault = last_mark + SEQ_MARK_TIMEOUT + 1
    assert tb.changes("fault") == [(t_fault, 1)]
    assert tb.value_at("motor_en", t_fault - 1) == 1 and tb.value_at("motor_en", t_fault) == 0
    assert tb.value_at("state", t_fault) == SeqState.FAULT and tb.out("motor_en") == 0
    assert tb.out("fault_cause") == SEQ_CAUSE_TIMEOUT
    t_clear = await tb.command("clear")
    await tb.run_until(t_clear + 5)
    assert tb.value_at("state", t_clear + 1) == SeqState.IDLE
    assert tb.out("fault") == 0 and tb.out("fault_cause") == 0
    tb.check_model()


@cocotb.test()
async def mark_timeout_boundary(dut):
    """Hand-made marks: a mark in the T-th cycle after start is in time, as is one in the T-th
    cycle after the previous mark, in either direction; T cycles with none fault in the next;
    with mark_timeout = 0 nothing faults."""
    T = 50
    tb = SeqTB(dut, mark_timeout=T, table=False)
    await tb.start()
    s = await tb.command("start", 5)
    await tb.mark(s + T, 0)                 # against the commanded direction: still in time
    await tb.mark(s + 2 * T, 1)
    await tb.run_until(s + 4 * T)
    assert tb.changes("fault") == [(s + 3 * T + 1, 1)]
    assert tb.value_at("turn", s + 3 * T) == 1
    await tb.command("clear", s + 4 * T)
    await tb.level("mark_timeout", 0, s + 4 * T + 5)
    s2 = await tb.command("start", s + 4 * T + 10)
    await tb.run_until(s2 + 10 * T)
    assert tb.value_at("state", s2 + 10 * T - 1) == SeqState.FORWARD
    assert len(tb.changes("fault")) == 2
    await tb.level("mark_timeout", T, s2 + 10 * T)
    await tb.run_until(s2 + 12 * T)
    # the count was held at 1 while disabled, as if a mark arrived in the last disabled cycle
    assert tb.changes("fault")[-1] == (s2 + 11 * T, 1)
    tb.check_model()


async def level_fault(dut, name, cause):
    """Shared by the e-stop and drive-fault tests."""
    tb = SeqTB(dut)
    await start_running(tb)
    t_on = await tb.level(name, 1)
    await tb.run_until(t_on + 20)
    assert tb.value_at("motor_en", t_on) == 1 and tb.value_at("motor_en", t_on + 1) == 0
    assert tb.value_at("state", t_on + 1) == SeqState.FAULT
    assert tb.out("fault") == 1 and tb.out("fault_cause") == cause
    t_clear = await tb.command("clear")               # still asserted: the fault stays
    await tb.run_until(t_clear + 5)
    assert tb.out("state") == SeqState.FAULT and tb.out("fault_cause") == cause
    t_start = await tb.command("start")               # start is ignored in FAULT
    await tb.run_until(t_start + 5)
    assert tb.out("motor_en") == 0
    t_off = await tb.level(name, 0)
    t_clear = await tb.command("clear", t_off + 5)
    await tb.run_until(t_clear + 5)
    assert tb.value_at("state", t_clear + 1) == SeqState.IDLE and tb.out("fault") == 0
    # asserted while IDLE also latches a fault
    t_idle = await tb.level(name, 1, t_clear + 10)
    await tb.run_until(t_idle + 5)
    assert tb.value_at("state", t_idle + 1) == SeqState.FAULT and tb.out("fault_cause") == cause
    await tb.level(name, 0)
    t_clear = await tb.command("clear", t_idle + 10)
    t_start = await tb.command("start", t_clear + 5)
    await tb.run_until(t_start + 2 * TABLE_REV_TICKS)
    assert tb.value_at("motor_en", t_start + 1) == 1 and tb.out("state") == SeqState.FORWARD
    tb.check_model()
    return tb


@cocotb.test()
async def estop_fault_and_clear(dut):
    """E-stop while running: motor off and FAULT (cause bit 1) in the next cycle; clear does
    not leave FAULT while the e-stop is held; start is ignored; after release, clear -> IDLE;
    an e-stop while IDLE faults too; after clearing, start runs again."""
    await level_fault(dut, "estop", SEQ_CAUSE_ESTOP)


@cocotb.test()
async def drive_fault_and_clear(dut):
    """As the e-stop test, for the drive-fault input (cause bit 2); then both causes at once
    accumulate in fault_cause."""
    tb = await level_fault(dut, "drive_fault", SEQ_CAUSE_DRIVE)
    t = await tb.level("drive_fault", 1)
    await tb.level("estop", 1, t + 10)
    await tb.run_until(t + 20)
    assert tb.value_at("fault_cause", t + 1) == SEQ_CAUSE_DRIVE
    assert tb.out("fault_cause") == SEQ_CAUSE_DRIVE | SEQ_CAUSE_ESTOP
    tb.check_model()


@cocotb.test()
async def crossings_against_direction_not_counted(dut):
    """Hand-made marks: crossings against the commanded direction do not count; the reversal
    comes at the turns+1-th crossing in the commanded direction, then counting restarts in the
    new direction; start with stop in the same cycle is ignored."""
    tb = SeqTB(dut, turns=2, mark_timeout=0, table=False)
    await tb.start()
    await tb.command("start", 5, also=("stop",))
    await tb.run_until(15)
    assert tb.out("state") == SeqState.IDLE and not tb.trace
    s = await tb.command("start", 20)
    dirs = [1, 0, 1, 0, 0, 1, 1, 0, 1, 0, 0, 1, 0]
    ticks = [s + 10 * (i + 1) for i in range(len(dirs))]
    for t, d in zip(ticks, dirs):
        await tb.mark(t, d)
    await tb.run_until(ticks[-1] + 10)
    assert tb.changes("motor_en")[0] == (s + 1, 1)
    # forward crossings: #1 at i=0, #2 at i=2, #3 at i=5 -> reverse; backward: i=7, 9, 10 -> reverse
    assert [t for t, _ in tb.changes("motor_dir")] == [s + 1, ticks[5] + 1, ticks[10] + 1]
    assert [v for _, v in tb.changes("turn")] == [1, 2, 0, 1, 2, 0, 1]
    tb.check_model()
