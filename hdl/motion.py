"""Platform motion: stepper step/dir/enable with a trapezoidal move, closed on the platform encoder.

A move (``go``) has two parts:

1. **Main move**, open loop: ``|move_steps|`` steps from a numerically controlled oscillator
   (NCO: a 32-bit phase accumulator, one step per carry). Its increment starts at
   ``v_approach``, grows by ``accel`` every tick up to ``v_max`` (ACCEL, then CRUISE) and shrinks
   by ``accel`` every tick back to ``v_approach`` (DECEL). Braking starts when the steps still to
   go are no more than the steps taken while accelerating: the ramp down mirrors the ramp up, so
   it reaches ``v_approach`` at about the last step, with one down counter of their difference
   (no multiplier, no wide comparator). A short move brakes before reaching ``v_max`` (triangular profile).
   What an NCO carry asks for is decided in the cycle of the carry, into flip-flops, and done
   in the next cycle (so that nothing but a flip-flop follows the 32-bit phase adder): a step
   edge shows two cycles after the carry.
2. **Final approach**, closed loop: single steps at ``v_approach`` toward ``target`` while
   ``|target - position| > tolerance``; then SETTLING: after ``settle_ticks`` ticks in a row
   within tolerance the move is DONE (``settled``); leaving the tolerance restarts the approach.

Units: velocities are NCO increments (steps per tick x 2**32). ``accel`` is added to a
``32 + accel_frac``-bit increment register whose top 32 bits feed the NCO, i.e. ``accel`` is in
steps per tick squared x 2**(32 + accel_frac); with 16 fractional bits at 100 MHz it spans
35 .. 1.5e11 steps/s**2 (a plain 32-bit increment could not express a real stepper's ramp).
Both velocities are clamped to ``2**32 // (2 * step_width)``, so a step pulse (``step_width``
ticks high) is always followed by at least ``step_width`` ticks low.

Direction: ``dir = 1`` is the step direction in which the encoder counts up, unless
``dir_invert`` (then it counts up for ``dir = 0``). The sign of ``move_steps`` is the direction
of encoder motion, as is that of the error. ``dir`` changes only at ``go`` (if ``move_steps`` !=
0) or at an approach NCO carry that issues no step (the NCO is then restarted), so the next
step edge comes at least ``2 * step_width`` ticks after a ``dir`` change, and an approach
reversal at least ``step_width`` ticks after the previous pulse ended. (A ``go`` within
``step_width`` ticks of the last step edge of the previous move could change ``dir`` while that
pulse is still high; the host's command latency rules that out.)

Faults (sticky until ``clear``, which returns to IDLE unless a level cause persists): timeout
(``timeout_ticks`` = T != 0 and DONE not shown by cycle ``go + T + 1``: FAULT then shows from
``go + T + 2``), not following (``follow_steps`` != 0 and that many steps issued since the
encoder last changed: FAULT shows from the second cycle after the last one's rising edge),
e-stop, drive fault. The two counter comparisons are registered (one cycle of latency, so no wide
comparator feeds the fault priority logic); e-stop and drive fault act in the cycle they are
sampled, in every state, IDLE included. On a fault ``step`` and ``enable`` are low from
the next cycle (a pulse in progress is cut).

Cycle conventions: inputs of cycle ``n`` are sampled by the edge that ends it. ``error`` is
``target - position`` of the previous cycle, and the tolerance test is one cycle later still.
The configuration (``v_max``, ``v_approach``, ``accel``) passes two register stages, or one with
``config_stages=1`` (the ramp limits derived from it two either way). Stable from two cycles
before ``go`` to the end of the move, both forms move alike; a change closer to ``go`` or
during a move acts in each form's own cycles (both modelled).
Priority: fault > ``stop`` (any state but IDLE/FAULT -> IDLE, motor released; a pulse in
progress completes) > ``go`` (from IDLE or DONE; ignored while moving, or with ``stop``).
``enable`` is high from ``go`` through DONE (holding torque) until ``stop`` or a fault.
``settled`` is set on reaching DONE and cleared by ``go`` or a fault.
"""

from amaranth import Module, Signal, Cat, Const, Mux, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from contract.params import velocity_cap
from contract.states import MotionState

__all__ = ["PlatformMotion", "gt_const"]


def gt_const(value, const):
    """``value > const`` (unsigned, ``const`` an int) as a sum of products of ``value``'s bits,
    so that synthesis builds a small LUT tree instead of a carry chain: ``value`` exceeds
    ``const`` where, above its first bit that differs, both agree and that bit is set in
    ``value``."""
    width = len(value)
    if const < 0:
        return Const(1)
    if const >= (1 << width) - 1:
        return Const(0)
    terms, prefix = [], Const(1)
    for i in reversed(range(width)):
        if (const >> i) & 1:
            prefix = prefix & value[i]
        else:
            terms.append(prefix & value[i])
            prefix = prefix & ~value[i]
    result = terms[0]
    for term in terms[1:]:
        result = result | term
    return result


class PlatformMotion(wiring.Component):
    """Step/dir/enable generator for the platform turntable.

    Parameters
    ----------
    step_width : int
        Step pulse width, ticks (e.g. 100 = 1 us at 100 MHz); also the minimum low time.
    accel_frac : int
        Fractional bits of the increment register below the NCO's 32 (``accel``'s scale).
    registered_ramp : bool
        For fast clocks: keep the increment as two candidate registers and a registered choice
        between them (97 flip-flops instead of 48, and a multiplexer), so that the ramp's
        comparators end in one flip-flop instead of selecting 48; each candidate has its own
        comparators and the choice selects their results. Same values, same cycles.
    config_stages : int
        Register stages of ``v_max``, ``v_approach`` and ``accel`` before the ramp uses them:
        2, or 1 for small devices (96 flip-flops fewer), or 0 (the iCE40's: the ramp takes the
        register file's values themselves, clamped; 96 flip-flops fewer again). The ramp's
        limits derived from them pass two stages (one with 0). The forms differ only when the
        configuration changes less than two cycles before ``go`` or during a move (with fewer
        stages a new value acts on the increment a cycle earlier per stage, and with 1 before
        the limits follow it).

    Ports
    -----
    position, target : In(signed(32))
        Platform encoder count; target count.
    move_steps : In(signed(32))
        Steps of the open-loop main move (host: from the gear ratio); sign = encoder direction.
    v_max, v_approach : In(32)
        Cruise and approach/start velocities, steps/tick x 2**32.
    accel : In(32)
        Increment change per tick while ramping, steps/tick**2 x 2**(32 + accel_frac).
    tolerance : In(16)
        Counts: the move is within tolerance when ``|target - position| <= tolerance``.
    settle_ticks : In(32)
        Ticks within tolerance before DONE (0 acts as 1).
    timeout_ticks : In(32)
        Ticks from ``go`` to DONE before a timeout fault; 0 disables.
    follow_steps : In(16)
        Steps without an encoder change before a not-following fault; 0 disables.
    dir_invert : In(1)
        The encoder counts up when ``dir`` = 0.
    go, stop, clear : In(1)
        One-cycle commands.
    estop, drive_fault : In(1)
        Levels, already synchronised.
    step, dir, enable : Out(1)
        To the stepper driver (registers).
    moving : Out(1)
        A move is in progress (ACCEL .. SETTLING).
    settled : Out(1)
        The last move reached DONE; cleared by ``go`` and by a fault.
    state : Out(MotionState)
        :class:`contract.states.MotionState` (3 bits: the enum's shape).
    error : Out(signed(32))
        ``target - position``, counts (wrapping).
    steps_issued : Out(32)
        Step pulses since the last ``go`` (a pulse counts from the cycle after its rising edge).
    fault : Out(1)
        Sticky until a successful ``clear``.
    fault_cause : Out(4)
        Sticky causes: bit 0 timeout, 1 not following, 2 e-stop, 3 drive fault.
    """

    def __init__(self, *, step_width=100, accel_frac=16, registered_ramp=True, config_stages=2):
        if step_width < 1:
            raise ValueError(f"step_width must be >= 1 tick, not {step_width}")
        if not 0 <= accel_frac <= 32:
            raise ValueError(f"accel_frac must be 0..32, not {accel_frac}")
        if config_stages not in (0, 1, 2):
            raise ValueError(f"config_stages must be 0, 1 or 2, not {config_stages}")
        self.step_width = step_width
        self.accel_frac = accel_frac
        self.registered_ramp = registered_ramp
        self.config_stages = config_stages
        self.v_cap = velocity_cap(step_width)
        super().__init__({
            "position": In(signed(32)), "target": In(signed(32)), "move_steps": In(signed(32)),
            "v_max": In(32), "v_approach": In(32), "accel": In(32),
            "tolerance": In(16), "settle_ticks": In(32), "timeout_ticks": In(32),
            "follow_steps": In(16), "dir_invert": In(1),
            "go": In(1), "stop": In(1), "clear": In(1),
            "estop": In(1), "drive_fault": In(1),
            "step": Out(1), "dir": Out(1), "enable": Out(1),
            "moving": Out(1), "settled": Out(1), "state": Out(MotionState),
            "error": Out(signed(32)), "steps_issued": Out(32),
            "fault": Out(1), "fault_cause": Out(4),
        })

    def elaborate(self, platform):
        m = Module()
        F, W, cap = self.accel_frac, 32 + self.accel_frac, self.v_cap
        S = MotionState
        state = self.state

        # --- configuration, two register stages (velocities clamped, ramp limits derived);
        # with ``config_stages`` = 1 the second stage's copies (vmax2, vapp2, acc2) are the
        # first stage's registers themselves, only the derived limits hi2, lo2 are registered ---
        # (with ``config_stages`` = 0 the first stage is combinational too: hi2, lo2 are then
        # the configuration's only registers)
        vmax1, vapp1, acc1 = Signal(32), Signal(32), Signal(32)
        first = m.d.sync if self.config_stages >= 1 else m.d.comb
        first += [
            vmax1.eq(Mux(gt_const(self.v_max, cap), cap, self.v_max)),
            vapp1.eq(Mux(gt_const(self.v_approach, cap), cap, self.v_approach)),
            acc1.eq(self.accel),
        ]
        vmax_w, vapp_w = Signal(signed(W + 1)), Signal(W + 1)
        m.d.comb += [vmax_w.eq(vmax1 << F), vapp_w.eq(vapp1 << F)]
        vmax2, vapp2, acc2 = Signal(W), Signal(W), Signal(32)
        hi2 = Signal(signed(W + 2))      # ACCEL: inc >= hi2  <=>  inc + accel >= v_max
        lo2 = Signal(W + 1)              # DECEL: inc <= lo2  <=>  inc - accel <= v_approach
        copy = m.d.sync if self.config_stages == 2 else m.d.comb
        copy += [vmax2.eq(vmax_w), vapp2.eq(vapp_w), acc2.eq(acc1)]
        m.d.sync += [hi2.eq(vmax_w - acc1), lo2.eq(vapp_w + acc1)]

        # --- error pipeline ---
        err = self.error
        within, up = Signal(), Signal()
        pos_prev = Signal(signed(32))
        moved = Signal()
        # |err| <= tolerance (< 2**16) on 16 bits: err = e + 2**16 * h (e = bits 0..15, h the
        # signed rest) is within for h = 0 and e <= tolerance, or for h = -1 and
        # e + tolerance >= 2**16 (the carry out of a 16-bit sum), and never otherwise
        e_lo, e_hi = err[:16], err[16:]
        e_sum = Signal(17)
        m.d.comb += e_sum.eq(e_lo + self.tolerance)
        m.d.sync += [
            err.eq(self.target - self.position),
            within.eq(((e_hi == 0) & (e_lo <= self.tolerance))
                      | ((e_hi == 0xFFFF) & e_sum[16])),
            up.eq(~err[31]),
            pos_prev.eq(self.position),
        ]
        m.d.comb += moved.eq(self.position != pos_prev)

        # --- NCO and step decisions ---
        # ``main`` and ``in_approach`` are decodes of ``state`` kept in registers of their own
        # (written with every state change, see ``goto``): the NCO adder and the step decision
        # then start from a flip-flop beside them, not from the state register, which also feeds
        # the status read-back.
        main, in_approach, moving = Signal(), Signal(), Signal()
        in_accel, in_decel = Signal(), Signal()
        can_start = Signal(init=1)   # IDLE or DONE
        if not self.registered_ramp:
            # in_accel as it will be in the next cycle (for the direct ramp's limit register):
            # every change of in_accel goes through goto, called where its statements apply
            in_accel_nxt = Signal()
            m.d.comb += in_accel_nxt.eq(in_accel)

        def goto(new):
            if not self.registered_ramp:
                m.d.comb += in_accel_nxt.eq(new == S.ACCEL)
            return [state.eq(new), main.eq(new in (S.ACCEL, S.CRUISE, S.DECEL)),
                    in_approach.eq(new == S.APPROACH), in_accel.eq(new == S.ACCEL),
                    in_decel.eq(new == S.DECEL), can_start.eq(new in (S.IDLE, S.DONE))]

        m.d.comb += [
            moving.eq(main | in_approach | (state == S.SETTLING)),
            self.moving.eq(moving),
        ]
        inc, phase = Signal(W), Signal(32)
        clamped = Signal()           # ACCEL reached v_max in the previous cycle: -> CRUISE
        remaining = Signal(32)
        rem_nz = Signal()            # remaining != 0, kept in a register of its own
        want = Signal()
        m.d.comb += want.eq(up ^ self.dir_invert)
        # The NCO adds the top of ``inc`` in every state: outside ACCEL, CRUISE and DECEL
        # ``inc`` holds the approach rate (see the ramp below).
        nco_sum = Signal(33)
        m.d.comb += nco_sum.eq(phase + inc[F:])
        carry = nco_sum[32]
        # What a carry asks for is decided in the cycle of the carry, into flip-flops, and done
        # in the next cycle (unless a fault or ``stop`` comes then, or the state has changed):
        # a main-move step, an approach step, or an approach turn (a carry that issues no
        # step: ``dir`` changes and the NCO restarts). Only a flip-flop follows the NCO adder.
        main_q, app_step_q, app_turn_q = Signal(), Signal(), Signal()
        app_live = Signal()          # an approach cycle whose phase sum is kept
        m.d.comb += app_live.eq(in_approach & ~within & ~app_turn_q)
        m.d.sync += [
            main_q.eq(main & rem_nz & carry),
            app_step_q.eq(app_live & carry & (want == self.dir)),
            app_turn_q.eq(app_live & carry & (want != self.dir)),
        ]
        with m.If((main & rem_nz) | app_live):
            m.d.sync += phase.eq(nco_sum[:32])
        with m.Else():
            m.d.sync += phase.eq(0)

        # --- faults ---
        timer = Signal(32)
        follow_cnt = Signal(16)
        # The counter comparisons are registered (they act one cycle later) so that no wide
        # comparator lies in front of the fault priority logic; the levels act at once.
        timed_out_r, not_following_r = Signal(), Signal()
        m.d.sync += [
            timed_out_r.eq(moving & (self.timeout_ticks != 0) & (timer >= self.timeout_ticks)),
            not_following_r.eq(moving & (self.follow_steps != 0)
                               & (follow_cnt >= self.follow_steps)),
        ]
        level_causes, causes = Signal(4), Signal(4)
        m.d.comb += [
            level_causes.eq(Cat(0, 0, self.estop, self.drive_fault)),
            causes.eq(level_causes | Cat(timed_out_r & moving, not_following_r & moving)),
        ]
        fire_ok, fire_main, fire, start_move = Signal(), Signal(), Signal(), Signal()
        m.d.comb += [
            fire_ok.eq((causes == 0) & ~self.stop),
            fire_main.eq(main_q & main & fire_ok),
            fire.eq(fire_main | (app_step_q & in_approach & fire_ok)),
            # the state machine's ``go`` branch (in IDLE and DONE the causes are the levels)
            start_move.eq(self.go & can_start & (level_causes == 0) & ~self.stop),
        ]

        # --- step pulse generator (``steps_issued`` counts a pulse in the cycle after its
        # rising edge, from a register: it shows two cycles after the edge) ---
        step_cnt = Signal(range(max(self.step_width, 2)))
        pulse_started = Signal()
        m.d.sync += pulse_started.eq(0)
        with m.If(pulse_started):
            m.d.sync += self.steps_issued.eq(self.steps_issued + 1)
        with m.If((state == S.FAULT) | (causes != 0)):
            m.d.sync += [self.step.eq(0), step_cnt.eq(0)]
        with m.Elif(fire):
            m.d.sync += [self.step.eq(1), step_cnt.eq(self.step_width - 1),
                         pulse_started.eq(1)]
        with m.Elif(step_cnt != 0):
            m.d.sync += step_cnt.eq(step_cnt - 1)
        with m.Else():
            m.d.sync += self.step.eq(0)

        # --- the counters, kept apart from the state machine's priorities: the steps still to
        # go (loaded by ``go``, counted by the main move's steps) and ``brake_d``, the steps
        # still to go less those taken while accelerating (a main-move step in ACCEL takes 2
        # off it, any other 1), the ticks of the move (read only while moving: 1 in every
        # other state). ``brake`` (remaining <= steps accelerated, i.e. brake_d <= 0) is kept in
        # a register of its own, worked out from ``brake_d`` before each update against a
        # constant, so that neither an adder nor a comparator feeds the state machine.
        # ``go`` loads both with |move_steps| - neg, neg = (move_steps < 0) kept beside them
        # (for a negative count ~move_steps is |move_steps| - 1: no negation adder); the
        # decodes add it back: remaining + neg != 1, brake_d + neg <= 2 (ACCEL) or 1.
        brake = Signal(init=1)
        brake_d = Signal(signed(33))
        neg = Signal()
        load = Signal(32)
        m.d.comb += load.eq(self.move_steps ^ self.move_steps[31].replicate(32))
        # brake_d <= 2 - neg in ACCEL, 1 - neg otherwise, as decodes (no carry chain):
        # negative, or bits 2.. zero and bits 1, 0 at most the threshold
        b1, b0 = brake_d[1], brake_d[0]
        brake_le, low_le = Signal(), Signal()
        m.d.comb += [
            low_le.eq(Mux(in_accel, Mux(neg, ~b1, ~(b1 & b0)), Mux(neg, ~b1 & ~b0, ~b1))),
            brake_le.eq(brake_d[32] | ((brake_d[2:] == 0) & low_le)),
        ]
        with m.If(start_move):
            m.d.sync += [remaining.eq(load), brake_d.eq(load), neg.eq(self.move_steps[31]),
                         rem_nz.eq(self.move_steps != 0), brake.eq(self.move_steps == 0)]
        with m.Elif(fire_main):
            m.d.sync += [remaining.eq(remaining - 1),
                         rem_nz.eq(Mux(neg, remaining != 0, remaining != 1))]
            # brake_d - 2 in ACCEL, else brake_d - 1: one adder (-2, -1 differ in bit 0 only)
            m.d.sync += [brake_d.eq(brake_d + Cat(~in_accel, Const(-1, 32))),
                         brake.eq(brake_le)]
        with m.If(~moving):
            m.d.sync += timer.eq(1)
        with m.Else():
            m.d.sync += timer.eq(Mux(self.timeout_ticks == 0, 1, timer + 1))

        # --- the ramp, kept apart from the state machine's priorities: outside ACCEL,
        # CRUISE and DECEL ``inc`` is loaded with the approach rate (the rate of APPROACH and
        # the one a move starts from), in ACCEL and DECEL it ramps (also in a cycle in which a
        # fault or stop leaves them: it is loaded again from the next one). In the first
        # cycle of APPROACH it still holds the last main-move rate. ``clamped`` is read in
        # ACCEL only.
        ge_hi, le_lo = Signal(), Signal()
        m.d.sync += clamped.eq(in_accel & ge_hi)
        if self.registered_ramp:
            # inc = the limit (inc_lim) or the ramped value (inc_ramp), by a registered choice;
            # each candidate is compared and the choice selects the results (not the operand)
            inc_lim, inc_ramp, at_lim = Signal(W), Signal(W), Signal(init=1)
            m.d.comb += [
                inc.eq(Mux(at_lim, inc_lim, inc_ramp)),
                ge_hi.eq(Mux(at_lim, inc_lim >= hi2, inc_ramp >= hi2)),
                le_lo.eq(Mux(at_lim, inc_lim <= lo2, inc_ramp <= lo2)),
            ]
            with m.If(~main):
                m.d.sync += [inc_lim.eq(vapp2), at_lim.eq(1)]
            with m.Elif(in_accel):
                m.d.sync += [inc_lim.eq(vmax2), at_lim.eq(ge_hi), inc_ramp.eq(inc + acc2)]
            with m.Elif(in_decel):
                m.d.sync += [inc_lim.eq(vapp2), at_lim.eq(le_lo), inc_ramp.eq(inc - acc2)]
        else:
            # one adder for both ramps (inc + acc2; inc - acc2 = inc + ~acc2 + 1, the 1 a carry
            # from a bit below both operands) and one comparator, against the present ramp's
            # limit: ACCEL inc >= hi2; DECEL inc <= lo2, i.e. not inc >= lo2 + 1 (lo2p1). The
            # limit is one register, written with the one of them the next cycle's in_accel
            # asks for (vmax_w - acc1 or vapp_w + acc1 + 1, both as opa + opb + 1 from one
            # adder): the same values in the same cycles as registers of both and a multiplexer.
            lim = Signal(signed(W + 2))
            s = in_accel_nxt
            opa = Signal(W + 2)
            opb = Signal(W + 2)
            m.d.comb += [opa.eq(Mux(s, vmax_w.as_unsigned(), vapp_w)),
                         opb.eq(Cat(acc1 ^ s.replicate(32), s.replicate(W + 2 - 32)))]
            m.d.sync += lim.eq((Cat(1, opa) + Cat(1, opb))[1:])
            addend, ramped = Signal(W), Signal(W)
            ge_lim, ramping = Signal(), Signal()
            m.d.comb += [
                addend.eq(acc2 ^ in_decel.replicate(W)),
                ramped.eq((Cat(in_decel, inc) + Cat(in_decel, addend))[1:]),
                ge_lim.eq(inc >= lim),
                ge_hi.eq(ge_lim), le_lo.eq(~ge_lim),
                ramping.eq(in_accel | in_decel),
            ]
            with m.If(~main | (ramping & (ge_lim ^ in_decel))):    # ~main: not in_accel
                m.d.sync += inc.eq(Mux(in_accel, vmax2, vapp2))
            with m.Elif(ramping):
                m.d.sync += inc.eq(ramped)

        # --- steps since the encoder last moved: read (registered, by ``not_following_r``)
        # only while moving, cleared when a move starts, so kept apart from the state
        # machine's priorities (in a cycle that leaves the moving states it may count once
        # more).
        with m.If(~moving):
            m.d.sync += follow_cnt.eq(0)
        with m.Elif(moved | (self.follow_steps == 0)):
            m.d.sync += follow_cnt.eq(fire)
        with m.Elif(fire):
            m.d.sync += follow_cnt.eq(follow_cnt + 1)

        # --- state machine ---
        settle_rem = Signal(32)
        settle_last = Signal(init=1)     # settle_rem <= 1, kept beside it
        with m.If(state == S.FAULT):
            with m.If(self.clear):
                m.d.sync += [self.fault_cause.eq(level_causes), self.fault.eq(level_causes != 0)]
                with m.If(level_causes == 0):
                    m.d.sync += goto(S.IDLE)
            with m.Else():
                m.d.sync += self.fault_cause.eq(self.fault_cause | level_causes)
        with m.Elif(causes != 0):
            m.d.sync += [*goto(S.FAULT), self.fault.eq(1), self.enable.eq(0),
                         self.settled.eq(0), self.fault_cause.eq(self.fault_cause | causes)]
        with m.Elif(self.stop):
            with m.If(state != S.IDLE):
                m.d.sync += [*goto(S.IDLE), self.enable.eq(0)]
        with m.Elif(start_move):
            m.d.sync += [*goto(S.ACCEL), self.enable.eq(1), self.settled.eq(0),
                         self.steps_issued.eq(0)]
            with m.If(self.move_steps != 0):
                m.d.sync += self.dir.eq((self.move_steps > 0) ^ self.dir_invert)
        with m.Else():
            with m.Switch(state):
                with m.Case(S.ACCEL, S.CRUISE, S.DECEL):
                    with m.If(~rem_nz):
                        m.d.sync += goto(S.APPROACH)
                    with m.Elif((state != S.DECEL) & brake):
                        m.d.sync += goto(S.DECEL)
                    with m.Elif((state == S.ACCEL) & clamped):
                        m.d.sync += goto(S.CRUISE)
                with m.Case(S.APPROACH):
                    with m.If(within):
                        m.d.sync += [*goto(S.SETTLING), settle_rem.eq(self.settle_ticks),
                                     settle_last.eq(~gt_const(self.settle_ticks, 1))]
                    with m.Elif(app_turn_q):
                        m.d.sync += self.dir.eq(~self.dir)
                with m.Case(S.SETTLING):
                    with m.If(~within):
                        m.d.sync += goto(S.APPROACH)
                    with m.Elif(settle_last):
                        m.d.sync += [*goto(S.DONE), self.settled.eq(1)]
                    with m.Else():
                        m.d.sync += [settle_rem.eq(settle_rem - 1),
                                     settle_last.eq(~gt_const(settle_rem, 2))]
        return m
