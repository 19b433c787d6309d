"""Cycle-exact reference model of the platform motion controller (hdl.motion.PlatformMotion).

:meth:`MotionModel.step` is one clock cycle, register for register; :meth:`MotionModel.quiet_cycles`
says how many of the coming cycles, with unchanged inputs and no strobe, change nothing but the
NCO phase, the ramping increment, the timers and the step-pulse countdown; :meth:`MotionModel.jump`
crosses them in O(1) (the NCO phase over a linear ramp is a floor sum). Between two steps a move
therefore costs a few Python operations, whatever the clock rate, which is what a board model
running whole 8-s platform moves at 100 MHz needs.

Ticks count clock cycles from the release of reset; the inputs given for cycle ``n`` are those
sampled by the edge that ends it, and the outputs after that :meth:`~MotionModel.step` are what
the gateware shows from cycle ``n + 1``. :meth:`MotionModel.run` replays an input event list and
returns the output changes ``(tick, name, value)``.

In a closed loop (a board model with platform physics)::

    while model.tick < end:
        q = model.quiet_cycles(ticks_to_next_input_change)
        if q:
            model.jump(q)                 # no step edge can start in these cycles
        else:
            rose = not model.step_out
            model.step(**changed_inputs)  # position, commands ...
            if rose and model.step_out:   # a step edge from cycle model.tick, direction model.dir
                ...
"""

from contract.states import (MotionState as S, MOT_CAUSE_TIMEOUT, MOT_CAUSE_FOLLOW, MOT_CAUSE_ESTOP,
                             MOT_CAUSE_DRIVE)
from contract.params import velocity_cap

__all__ = ["MotionModel", "OUTPUTS", "STROBES", "LEVELS", "floor_sum"]

M32 = (1 << 32) - 1
#: Output ports, as traced.
OUTPUTS = ("step", "dir", "enable", "moving", "settled", "state", "error", "steps_issued",
           "fault", "fault_cause")
STROBES = ("go", "stop", "clear")
LEVELS = ("position", "target", "move_steps", "v_max", "v_approach", "accel", "tolerance",
          "settle_ticks", "timeout_ticks", "follow_steps", "dir_invert", "estop", "drive_fault")
_MAIN = (S.ACCEL, S.CRUISE, S.DECEL)
_MOVING = _MAIN + (S.APPROACH, S.SETTLING)
_INF = float("inf")


def floor_sum(n, m, a, b):
    """``sum(floor((a*i + b) / m) for i in range(n))`` for ``a, b >= 0``, in O(log m)."""
    total = 0
    while True:
        if a >= m:
            total += (n - 1) * n // 2 * (a // m)
            a %= m
        if b >= m:
            total += n * (b // m)
            b %= m
        y_max = a * n + b
        if y_max < m:
            return total
        n, b = divmod(y_max, m)
        m, a = a, m


def _wrap32(v):
    v &= M32
    return v - (1 << 32) if v >> 31 else v


class MotionModel:
    """State of one controller; attributes named as the gateware's ports and registers.
    ``step_width``, ``accel_frac``, ``config_stages``: as :class:`hdl.motion.PlatformMotion`'s
    (``registered_ramp`` changes nothing visible)."""

    def __init__(self, *, step_width=100, accel_frac=16, config_stages=2, **levels):
        if config_stages not in (0, 1, 2):
            raise ValueError(f"config_stages must be 0, 1 or 2, not {config_stages}")
        self.w, self.F, self.cap = step_width, accel_frac, velocity_cap(step_width)
        self.config_stages = config_stages
        self.x = dict.fromkeys(LEVELS, 0)
        self.x.update(levels)
        self.tick = 0
        # configuration pipeline, error pipeline
        self.vmax1 = self.vapp1 = self.acc1 = 0
        self.vmax2 = self.vapp2 = self.acc2 = self.hi2 = self.lo2 = 0
        self.error = self.within = self.up = self.pos_prev = 0
        # controller
        self.state = S.IDLE
        self.step_out = self.dir = self.enable = self.settled = 0
        self.step_cnt = self.steps_issued = self.fault = self.fault_cause = 0
        self.inc = self.phase = self.remaining = self.clamped = 0
        self.brake_d = 0            # remaining less the steps taken in ACCEL; brake: <= 0
        # a carry's decisions, done in the next cycle: main step, approach step, approach turn
        self.main_q = self.app_step_q = self.app_turn_q = 0
        self.pulse_started = 0      # a step pulse rose: counted in the next cycle
        self.timer = self.follow_cnt = self.settle_rem = 0
        self.timed_out_r = self.not_following_r = 0
        self._unsettled = 2         # cycles until the pipelines follow the inputs

    def outputs(self):
        return {"step": self.step_out, "dir": self.dir, "enable": self.enable,
                "moving": int(self.state in _MOVING), "settled": self.settled,
                "state": int(self.state), "error": self.error, "steps_issued": self.steps_issued,
                "fault": self.fault, "fault_cause": self.fault_cause}

    def set(self, **levels):
        for name, value in levels.items():
            if name not in self.x:
                raise KeyError(name)
            if self.x[name] != int(value):
                self.x[name] = int(value)
                self._unsettled = 2

    # --- one cycle -------------------------------------------------------------------------

    def _causes(self):
        x = self.x
        c = (MOT_CAUSE_ESTOP if x["estop"] else 0) | (MOT_CAUSE_DRIVE if x["drive_fault"] else 0)
        if self.state in _MOVING:
            c |= (MOT_CAUSE_TIMEOUT if self.timed_out_r else 0) | \
                 (MOT_CAUSE_FOLLOW if self.not_following_r else 0)
        return c

    def _flags_next(self):
        """The registered counter comparisons as they will be after this cycle."""
        x, moving = self.x, self.state in _MOVING
        return (int(moving and x["timeout_ticks"] != 0 and self.timer >= x["timeout_ticks"]),
                int(moving and x["follow_steps"] != 0 and self.follow_cnt >= x["follow_steps"]))

    def step(self, go=0, stop=0, clear=0, **levels):
        """One clock cycle with these strobes; ``levels`` update the held inputs first."""
        self.set(**levels)
        x, st, F = self.x, self.state, self.F
        if self.config_stages == 0:        # no stage: the ramp sees this cycle's inputs
            self._config_now()
        main, appr, moving = st in _MAIN, st == S.APPROACH, st in _MOVING
        nco = self.phase + (self.inc >> F)
        carry, nco = nco >> 32, nco & M32
        want = self.up ^ x["dir_invert"]
        rem_nz = self.remaining != 0
        app_live = appr and not self.within and not self.app_turn_q
        level_causes = (MOT_CAUSE_ESTOP if x["estop"] else 0) | \
                       (MOT_CAUSE_DRIVE if x["drive_fault"] else 0)
        causes = self._causes()
        flags = self._flags_next()
        fire_ok = not causes and not stop
        fire_main = bool(self.main_q and main and fire_ok)
        fire = bool(fire_main or (self.app_step_q and appr and fire_ok))
        start_move = bool(go and st in (S.IDLE, S.DONE) and not causes and not stop)
        moved = x["position"] != self.pos_prev
        inc_ge_hi, inc_le_lo = self.inc >= self.hi2, self.inc <= self.lo2
        rem0, brake0, clamped0, turn0 = self.remaining, self.brake_d <= 0, self.clamped, self.app_turn_q

        # the carry's decisions and the NCO phase
        self.main_q = int(main and rem_nz and carry)
        self.app_step_q = int(app_live and carry and want == self.dir)
        self.app_turn_q = int(app_live and carry and want != self.dir)
        self.phase = nco if (main and rem_nz) or app_live else 0

        # step pulse generator; a pulse is counted in the cycle after its rising edge
        if self.pulse_started:
            self.steps_issued = (self.steps_issued + 1) & M32
        self.pulse_started = 0
        if st == S.FAULT or causes:
            self.step_out, self.step_cnt = 0, 0
        elif fire:
            self.step_out, self.step_cnt, self.pulse_started = 1, self.w - 1, 1
        elif self.step_cnt:
            self.step_cnt -= 1
        else:
            self.step_out = 0

        # counters, ramp, follow counter (outside the state machine's priorities)
        if start_move:
            self.remaining = self.brake_d = abs(x["move_steps"]) & M32
        elif fire_main:
            self.remaining -= 1
            self.brake_d -= 2 if st == S.ACCEL else 1
        self.timer = 1 if not moving or x["timeout_ticks"] == 0 else (self.timer + 1) & M32
        self.clamped = int(st == S.ACCEL and inc_ge_hi)
        if not main:
            self.inc = self.vapp2
        elif st == S.ACCEL:
            self.inc = self.vmax2 if inc_ge_hi else self.inc + self.acc2
        elif st == S.DECEL:
            self.inc = self.vapp2 if inc_le_lo else self.inc - self.acc2
        if not moving:
            self.follow_cnt = 0
        elif moved or x["follow_steps"] == 0:
            self.follow_cnt = int(fire)
        elif fire:
            self.follow_cnt = (self.follow_cnt + 1) & 0xFFFF

        # state machine
        if st == S.FAULT:
            if clear:
                self.fault_cause, self.fault = level_causes, int(level_causes != 0)
                if not level_causes:
                    self.state = S.IDLE
            else:
                self.fault_cause |= level_causes
        elif causes:
            self.state, self.fault, self.enable, self.settled = S.FAULT, 1, 0, 0
            self.fault_cause |= causes
        elif stop:
            if st != S.IDLE:
                self.state, self.enable = S.IDLE, 0
        elif start_move:
            ms = x["move_steps"]
            self.state, self.enable, self.settled, self.steps_issued = S.ACCEL, 1, 0, 0
            if ms:
                self.dir = int(ms > 0) ^ x["dir_invert"]
        elif main:
            if rem0 == 0:
                self.state = S.APPROACH
            elif st != S.DECEL and brake0:
                self.state = S.DECEL
            elif st == S.ACCEL and clamped0:
                self.state = S.CRUISE
        elif appr:
            if self.within:
                self.state, self.settle_rem = S.SETTLING, x["settle_ticks"]
            elif turn0:
                self.dir ^= 1
        elif st == S.SETTLING:
            if not self.within:
                self.state = S.APPROACH
            elif self.settle_rem <= 1:
                self.state, self.settled = S.DONE, 1
            else:
                self.settle_rem -= 1

        # pipelines (from the values before this edge)
        self.timed_out_r, self.not_following_r = flags
        tol = x["tolerance"]
        self.within, self.up = int(-tol <= self.error <= tol), int(self.error >= 0)
        self.error, self.pos_prev = _wrap32(x["target"] - x["position"]), x["position"]
        F_ = self.F
        self.vmax2, self.vapp2 = self.vmax1 << F_, self.vapp1 << F_
        self.acc2 = self.acc1
        self.hi2, self.lo2 = (self.vmax1 << F_) - self.acc1, (self.vapp1 << F_) + self.acc1
        self.vmax1, self.vapp1 = min(x["v_max"], self.cap), min(x["v_approach"], self.cap)
        self.acc1 = x["accel"]
        if self.config_stages <= 1:        # the second stage is the first one itself
            self.vmax2, self.vapp2, self.acc2 = self.vmax1 << F_, self.vapp1 << F_, self.acc1
        self.tick += 1
        if self._unsettled:
            self._unsettled -= 1

    def _config_now(self):
        """``config_stages`` = 0: both stages are combinational, the inputs of this cycle."""
        x, F = self.x, self.F
        self.vmax1, self.vapp1 = min(x["v_max"], self.cap), min(x["v_approach"], self.cap)
        self.acc1 = x["accel"]
        self.vmax2, self.vapp2, self.acc2 = self.vmax1 << F, self.vapp1 << F, self.acc1

    # --- quiet cycles ----------------------------------------------------------------------

    def _settled_pipelines(self):
        """The pipeline registers equal what the held inputs give (a check of the
        ``_unsettled`` bookkeeping, used by the tests)."""
        x, F = self.x, self.F
        vmax1, vapp1 = min(x["v_max"], self.cap), min(x["v_approach"], self.cap)
        err = _wrap32(x["target"] - x["position"])
        tol = x["tolerance"]
        return (self.vmax1 == vmax1 and self.vapp1 == vapp1 and self.acc1 == x["accel"]
                and self.vmax2 == vmax1 << F and self.vapp2 == vapp1 << F
                and self.acc2 == x["accel"]
                and self.hi2 == (vmax1 << F) - x["accel"] and self.lo2 == (vapp1 << F) + x["accel"]
                and self.error == err and self.within == int(-tol <= err <= tol)
                and self.up == int(err >= 0) and self.pos_prev == x["position"])

    def _ramp_sum(self, n):
        """NCO phase added over the next ``n`` cycles of the present (main-move) state."""
        F, acc = self.F, self.acc2
        if self.state == S.ACCEL and acc:
            return floor_sum(n, 1 << F, acc, self.inc)
        if self.state == S.DECEL and acc:
            return floor_sum(n, 1 << F, acc, self.inc - (n - 1) * acc)
        return n * (self.inc >> F)

    def _first_carry(self, limit):
        """Index (0-based) of the first of the next ``limit`` cycles with an NCO carry, or None."""
        need = (1 << 32) - self.phase
        if self.state not in _MAIN:
            top = self.inc >> self.F
            n = -(-need // top) if top else None
            return n - 1 if n is not None and n <= limit else None
        if limit <= 0 or self._ramp_sum(limit) < need:
            return None
        lo, hi = 0, limit                  # S(lo) < need <= S(hi)
        F = self.F
        top0 = self.inc >> F
        guess = min(max(1, -(-need // max(top0, 1))), limit)   # constant-rate estimate
        if self.state == S.ACCEL and self.acc2:                 # refine for a rising ramp
            a = self.acc2 / (1 << F) / 2          # S(n) ~ a*n**2 + (top0 - a)*n
            b = top0 - a
            guess = min(max(1, round((-b + (b * b + 4 * a * need) ** 0.5) / (2 * a))), limit)
        for probe in (guess - 1, guess, guess + 1):
            if lo < probe < hi:
                if self._ramp_sum(probe) >= need:
                    hi = probe
                else:
                    lo = probe
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if self._ramp_sum(mid) >= need:
                hi = mid
            else:
                lo = mid
        return hi - 1

    def quiet_cycles(self, limit):
        """How many of the next ``limit`` cycles (inputs held, no strobe) can be crossed with
        :meth:`jump`: 0 if the next cycle must be stepped."""
        st, x = self.state, self.x
        if self._unsettled:
            return 0
        if st == S.FAULT:
            return limit if self.fault_cause | self._causes() == self.fault_cause else 0
        if self._causes() or any(self._flags_next()) or self.pulse_started or \
                self.main_q or self.app_step_q or self.app_turn_q:
            return 0
        if st not in _MAIN and self.inc != self.vapp2:
            return 0                      # the increment is loaded in the next cycle
        if st not in _MOVING:
            return limit
        if x["timeout_ticks"]:
            limit = min(limit, max(0, x["timeout_ticks"] - self.timer))
        if st == S.SETTLING:
            return min(limit, self.settle_rem - 1) if self.within and self.settle_rem > 1 else 0
        if st == S.APPROACH and self.within:
            return 0
        if st in _MAIN:
            if self.remaining == 0 or (st != S.DECEL and self.brake_d <= 0):
                return 0
            if st == S.ACCEL and (self.clamped or self.inc >= self.hi2):
                return 0
            if st == S.ACCEL and self.acc2:
                limit = min(limit, -(-(self.hi2 - self.inc) // self.acc2))
            if st == S.DECEL and self.acc2:
                if self.inc <= self.lo2:
                    return 0
                limit = min(limit, -(-(self.inc - self.lo2) // self.acc2))
        carry = self._first_carry(limit)
        return limit if carry is None else carry

    def jump(self, n):
        """Crosses ``n`` quiet cycles (``n <= quiet_cycles(...)``). Returns the tick from which
        ``step`` shows low if a step pulse ended in them, else None."""
        if n <= 0:
            return None
        st, x = self.state, self.x
        fell = None
        self.timed_out_r = self.not_following_r = 0
        if self.step_out:
            if n > self.step_cnt:
                fell = self.tick + self.step_cnt + 1
                self.step_out = self.step_cnt = 0
            else:
                self.step_cnt -= n
        self.clamped = 0                  # quiet ACCEL cycles stay below v_max
        if st not in _MAIN:
            self.inc = self.vapp2
        if st not in _MAIN and st != S.APPROACH:
            self.phase = 0
        if st not in _MOVING:
            self.timer, self.follow_cnt = 1, 0
        else:
            self.timer = 1 if x["timeout_ticks"] == 0 else self.timer + n
            if x["follow_steps"] == 0:
                self.follow_cnt = 0
            if st in _MAIN:
                self.phase += self._ramp_sum(n)
                if st == S.ACCEL:
                    self.inc += n * self.acc2
                elif st == S.DECEL:
                    self.inc -= n * self.acc2
            elif st == S.APPROACH:
                self.phase += n * (self.inc >> self.F)
            elif st == S.SETTLING:
                self.settle_rem -= n
        self.tick += n
        return fell

    def advance(self, n):
        """``n`` cycles with the held inputs and no strobe."""
        end = self.tick + n
        while self.tick < end:
            q = self.quiet_cycles(end - self.tick)
            if q:
                self.jump(q)
            else:
                self.step()

    # --- replay ----------------------------------------------------------------------------

    def run(self, events, end_tick):
        """Replays ``events`` ``{tick: {input: value}}`` (strobes for that cycle only, levels
        held) up to ``end_tick``; returns the output changes ``[(tick, name, value)]``."""
        trace, last = [], self.outputs()

        def record():
            now = self.outputs()
            for name in OUTPUTS:
                if now[name] != last[name]:
                    trace.append((self.tick, name, now[name]))
                    last[name] = now[name]

        for tick in sorted(t for t in events if t < end_tick) + [end_tick]:
            while self.tick < tick:
                q = self.quiet_cycles(tick - self.tick)
                if q:
                    fell = self.jump(q)
                    if fell is not None:
                        trace.append((fell, "step", 0))
                        last["step"] = 0
                else:
                    self.step()
                    record()
            if tick < end_tick:
                ev = events[tick]
                self.step(**ev)
                record()
        return trace
