"""The twin's instrument: the board's gateware models closed over the emulator's kinematics and the
physics, advanced event by event (marks, step edges, encoder changes, timeouts), never tick by tick.

Composition (all with the gateware's cycle semantics):

* the emulator's table, RLG and platform trajectories (:mod:`sim.trajectory`), the closed-form
  state of :class:`hdl.emulator.InstrumentEmulator`;
* the acquisition core's records from those trajectories (:mod:`sim.fast_core`);
* the bias sequencer (:class:`sim.sequencer_model.SequencerModel`) whose motor outputs drive the
  table, and the platform controller (:class:`sim.motion_model.MotionModel`) whose steps drive the
  platform and which is closed on the platform encoder count;
* the moving-average accumulator (:func:`sim.accumulator_model.accumulate`) over the records
  since the last ``ACC_START``;
* the RLG input-rate schedule: the physics (:mod:`sim.physics`) gives the extra RLG angle of each
  physics step, turned into the emulator's per-tick rate ``r``; or, when the setup has a
  ``schedule`` (:class:`sim.twin.RateSchedule`, e.g. recorded from an RTL bench), the rates it
  lists, at their ticks.

``tick`` is the next cycle not yet simulated. Commands act in cycle ``tick``.
"""

import math
from bisect import bisect_left, bisect_right

import numpy as np

from contract.accumulator import LATENCY as ACC_LATENCY
from contract.registers import REGISTERS, Command, FaultBit
from contract.states import SeqState, MotionState as S
from .accumulator_model import accumulate
from .motion_model import MotionModel
from .platform_moves import move_step_ticks
from .sequencer_model import SequencerModel

__all__ = ["InstrumentModel"]

_TWO64 = 1 << 64
_MOVING_STATES = (1, 2, 3, 4, 5)


class InstrumentModel:
    """The simulated instrument.

    ``twin`` is a :class:`sim.twin.TwinSetup` (emulator parameters, core parameters, physics
    models, clock); see :func:`sim.twin.build_setup`.
    """

    def __init__(self, twin):
        self.twin = twin
        self.clock_hz = twin.clock_hz
        self.fifo_depth = twin.core.fifo_depth
        self.tick = 0
        self.table, self.rlg, self.plat, self.fast = twin.make_trajectories()
        self.seq = SequencerModel()
        self.motion = MotionModel(step_width=twin.step_width)
        self.config = {}
        self._drive = (0, 0)
        self._pos_queue = []              # (tick, count) changes of the core's platform count
        self._plat_count = 0
        self._sched_end = 0               # RLG rate schedule is defined for ticks < this
        self._strobe = None               # (cycle, record) of the pending mark strobe
        self._phi_carry = 0
        self._vmove = None                # (end tick, final count) of a fast platform move
        self._acc_armed = False
        self._acc_records = []
        self._acc_first_seq = 0
        self.records_latched = 0

    # --- host side -------------------------------------------------------------------------

    def configure(self, name, value):
        """A register-file RW value changed (register name, its raw value)."""
        self.config[name] = value
        c = self.config
        if name == "BIAS_TURNS":
            self.seq.levels["turns"] = value
        elif name == "BIAS_MARK_TIMEOUT":
            self.seq.levels["mark_timeout"] = value
        elif name in ("BIAS_CPR", "MARK_POS"):
            self.fast.bias_cpr = max(1, c.get("BIAS_CPR", 16384))
            self.fast.mark_pos = c.get("MARK_POS", 0) % self.fast.bias_cpr
        elif name.startswith("PLAT_"):
            level = {"PLAT_TARGET": "target", "PLAT_MOVE_STEPS": "move_steps",
                     "PLAT_V_MAX": "v_max", "PLAT_V_APPROACH": "v_approach",
                     "PLAT_ACCEL": "accel", "PLAT_TOLERANCE": "tolerance",
                     "PLAT_SETTLE": "settle_ticks", "PLAT_TIMEOUT": "timeout_ticks",
                     "PLAT_FOLLOW_STEPS": "follow_steps", "PLAT_CONFIG": "dir_invert"}[name]
            if level in ("target", "move_steps"):
                value = value - (1 << 32) if value >> 31 else value
            self.motion.set(**{level: value & 1 if level == "dir_invert" else value})

    def command(self, bits):
        """COMMAND register bits, pulsed in cycle ``tick``."""
        if self._vmove is not None and bits & Command.PLAT_STOP:
            self._abort_fast_move()
        if self.twin.fast_moves and bits & Command.PLAT_GO and self._vmove is None \
                and self.motion.state in (S.IDLE, S.DONE) and not self.motion.fault \
                and not bits & Command.PLAT_STOP:
            self._start_fast_move()
            bits &= ~Command.PLAT_GO
        self._cycle(self.tick, seq={"start": int(bool(bits & Command.BIAS_START)),
                                    "stop": int(bool(bits & Command.BIAS_STOP)),
                                    "clear": int(bool(bits & Command.CLEAR_FAULTS))},
                    motion={"go": int(bool(bits & Command.PLAT_GO)),
                            "stop": int(bool(bits & Command.PLAT_STOP)),
                            "clear": int(bool(bits & Command.CLEAR_FAULTS))},
                    acc_start=bool(bits & Command.ACC_START),
                    clear_errors=bool(bits & Command.CLEAR_ERRORS))

    def set_inputs(self, *, estop=None, plat_fault=None, bias_fault=None):
        """Levels of the e-stop and drive-fault inputs (fault injection), from cycle ``tick``."""
        if self._vmove is not None and (estop or plat_fault):
            self._abort_fast_move()
        if estop is not None:
            self.seq.levels["estop"] = int(estop)
            self.motion.set(estop=int(estop))
        if bias_fault is not None:
            self.seq.levels["drive_fault"] = int(bias_fault)
        if plat_fault is not None:
            self.motion.set(drive_fault=int(plat_fault))

    def fault_status(self):
        """FAULT_STATUS bits other than RECORD_LOST."""
        s = 0
        if self.seq.fault:
            s |= FaultBit.BIAS_FAULT
        if self.motion.fault:
            s |= FaultBit.PLAT_FAULT
        if self.seq.levels["estop"]:
            s |= FaultBit.ESTOP
        if self.motion.x["drive_fault"]:
            s |= FaultBit.PLAT_DRIVE
        if self.seq.levels["drive_fault"]:
            s |= FaultBit.BIAS_DRIVE
        return int(s)

    # --- time ------------------------------------------------------------------------------

    def advance(self, end, *, stop_after_record=False):
        """Simulates cycles ``tick .. end - 1``; returns the records latched in them (dicts of
        leaf record fields). With ``stop_after_record`` it returns after the first record."""
        out = []
        while self.tick < end:
            t = self._next_event(end)
            if t > self.tick:
                self._quiet_until(t)
            if self.tick >= end:
                break
            rec = self._cycle(self.tick)
            if rec is not None:
                out.append(rec)
                if stop_after_record:
                    break
        return out

    def _next_event(self, end):
        """The first cycle in ``tick .. end`` in which some model must be stepped."""
        t = end
        if self._strobe is not None:
            t = min(t, self._strobe[0])
        if self._pos_queue:
            t = min(t, self._pos_queue[0][0])
        free = self.seq.quiet_cycles_before_change()
        if free is not None:
            t = min(t, self.tick + free)
        if self._vmove is not None:
            t = min(t, self._vmove[0])
        else:
            t = self.tick + self.motion.quiet_cycles(t - self.tick)
        mark = self._peek_mark(t + 1)
        return t if mark is None else min(t, mark)

    def _quiet_until(self, t):
        n = t - self.tick
        self.seq.advance(n)
        if self._vmove is not None:
            self.motion.tick += n
        else:
            self.motion.jump(n)
        self.tick = t

    def _cycle(self, t, *, seq=None, motion=None, acc_start=False, clear_errors=False):
        """Steps every model through cycle ``t`` (= ``tick``); returns the record latched in it."""
        assert t == self.tick
        rec = None
        if self._peek_mark(t + 1) == t:
            rec = self._latch(t)
        # the core's mark strobe (the cycle after the latch) reaches sequencer and accumulator
        s_kw = dict(seq or {})
        strobe = self._strobe
        if strobe is not None and strobe[0] == t:
            self._strobe = None
            s_kw.update(mark=1, mark_dir=strobe[1]["dir"])
            if self._acc_armed:
                if not self._acc_records:
                    self._acc_first_seq = strobe[1]["seq"]
                self._acc_records.append(strobe[1])
        if rec is not None:
            self._strobe = (t + 1, rec)
        self.seq.step(**s_kw)
        # platform controller, on the core's platform count of this cycle
        while self._pos_queue and self._pos_queue[0][0] <= t:
            self._plat_count = self._pos_queue.pop(0)[1]
        if self._vmove is not None and t == self._vmove[0]:
            self._end_fast_move()
        if self._vmove is not None:
            self.motion.tick += 1
        else:
            rose = not self.motion.step_out
            self.motion.step(position=self._plat_count, **dict(motion or {}))
            if rose and self.motion.step_out and self.motion.enable:
                self._platform_step(t + 1, self.motion.dir)
        if acc_start:
            self._acc_armed, self._acc_records = True, []
        self.tick = t + 1
        drive = (self.seq.motor_en, self.seq.motor_dir)
        if drive != self._drive:
            self._drive = drive
            self._extend_schedule(self.tick)
            self.table.set_drive(self.tick, *drive)
        return rec

    # --- marks and records -----------------------------------------------------------------

    def _peek_mark(self, until):
        """The cycle of the next mark latch if it comes before ``until``, else None (without
        taking the mark: :meth:`sim.fast_core.FastCore.peek_cycle`)."""
        fc = self.fast
        if not fc._started and until > fc._quiet() + fc.lat["bias"]:
            self._extend_schedule(fc._quiet() + 2)          # the start-up check reads the RLG
        return fc.peek_cycle(self.table, self.rlg, self.plat, until=until)

    def _latch(self, t):
        self._extend_schedule(t + 1)
        controls = (int(self.motion.state in _MOVING_STATES), int(self.seq.state))
        mark = self.fast.next_mark(self.table, self.rlg, self.plat, until=t,
                                   controls=lambda cycle: controls)
        assert mark is not None and mark.cycle == t, (mark, t)
        self.records_latched += 1
        return mark.record

    # --- platform --------------------------------------------------------------------------

    def _platform_step(self, tick, up):
        """A counted step edge in cycle ``tick``: queue the core's platform-count change."""
        self.plat.add_step(tick, up)
        when = tick + 1 + self.fast.lat["plat"]
        count = self._core_plat_count(when)
        if count != (self._pos_queue[-1][1] if self._pos_queue else self._plat_count):
            self._pos_queue.append((when, count))

    def _start_fast_move(self):
        """A platform move computed as a whole (``twin.fast_moves``): the trapezoidal step train
        the controller would issue, from the position now to the middle of the target count,
        then DONE after the settle time. Faults during the move are not modelled."""
        m, x = self.motion, self.motion.x
        pi = self.plat.pi(self.tick + 2)
        inc = self.twin.emulator.plat_step_inc
        ref = self.plat.position(self.tick) - self._core_plat_count(self.tick + self.fast.lat["plat"])
        target_pi = ((x["target"] + ref) << 32) + (1 << 31)
        n = round((target_pi - pi) / inc)
        ticks = move_step_ticks(abs(n), v_max=min(x["v_max"], m.cap), v_approach=x["v_approach"],
                                accel=x["accel"], accel_frac=m.F, start=self.tick + 2,
                                spacing=2 * m.w)
        if len(ticks):
            self.plat.add_steps(ticks.tolist(), [int(n > 0)] * len(ticks))
        end = (int(ticks[-1]) if len(ticks) else self.tick + 2) + 2 + self.fast.lat["plat"]
        end += max(1, x["settle_ticks"])
        self.twin.move_ends.append(end / self.clock_hz)
        m.state, m.enable, m.settled, m.dir = S.CRUISE, 1, 0, int(n > 0) ^ x["dir_invert"]
        m.steps_issued = abs(n) & 0xFFFF_FFFF
        self._vmove = (end, n)

    def _abort_fast_move(self):
        """Cuts a fast move short in cycle ``tick`` (e-stop, drive fault, stop): the step edges
        not yet issued are taken back and the controller resumes its own stepping in a main-move
        state, so the fault or stop acts on it as in the gateware."""
        plat = self.plat
        removed = plat.truncate(self.tick)
        if self.fast._plat_index is not None and self.fast._plat_index > self.tick + 1:
            self.fast._plat_index = None        # an index the cut move no longer reaches
        issued = abs(self._vmove[1]) - removed
        if self.twin.move_ends:
            self.twin.move_ends[-1] = self.tick / self.clock_hz
        self._vmove = None
        self._pos_queue.clear()
        self._plat_count = self._core_plat_count(self.tick)
        m = self.motion
        m.x["position"] = self._plat_count
        m.steps_issued = max(0, issued) & 0xFFFF_FFFF
        m.step_out = m.step_cnt = 0
        m.remaining, m.brake_d = 0, 0
        m.main_q = m.app_step_q = m.app_turn_q = m.pulse_started = 0
        m._unsettled = 2

    def _end_fast_move(self):
        end, n = self._vmove
        self._vmove = None
        self._plat_count = self._core_plat_count(end)
        self._pos_queue.clear()
        m = self.motion
        m.state, m.settled, m.step_out, m.step_cnt = S.DONE, 1, 0, 0
        m.x["position"] = self._plat_count
        m._unsettled = 2

    def _plat_index_before(self, x):
        """The pin tick of the platform's first index if it is before pin tick ``x``, else None
        (the fast core may hold an entry still to come: a record latched during a fast move)."""
        e = self.fast._plat_index
        if e is None:
            e = self.plat.first_index_entry(self.fast.t_en["plat"])
        if e is None or e >= x:
            return None
        self.fast._plat_index = e
        return e

    def _core_plat_count(self, cycle):
        """The core's platform count in ``cycle`` (relative to the first index once homed)."""
        x = cycle - self.fast.lat["plat"]
        pos = self.plat.position(x)
        e = self._plat_index_before(x)
        if e is not None:
            return _signed(pos - self.plat.position(e), 32)
        return _signed(self.fast.params.plat_init + pos - self.plat.position(0), 32)

    # --- RLG input schedule ----------------------------------------------------------------

    def _extend_schedule(self, to):
        """Defines the RLG input rate for all ticks < ``to`` from the physics, or from the
        setup's recorded ``schedule`` when it has one."""
        start = self._sched_end
        if to <= start:
            return
        tw = self.twin
        if tw.schedule is not None:
            for tick, r in tw.schedule.rates(start, to):
                self.rlg.set_rate(tick, r)
            self._sched_end = to
            return
        step = tw.physics_ticks
        grid = np.arange((start // step + 1) * step, to, step, dtype=np.int64)
        self.table.plan(to)
        ts = self.table.knots             # drive changes and ramp ends, not ripple sectors
        lo = bisect_right(ts, start)
        hi = bisect_left(ts, to)
        bounds = np.union1d(grid, np.array(ts[lo:hi], dtype=np.int64))
        ticks = np.concatenate([[start], bounds[bounds > start], [to]]).astype(np.int64)
        t0, t1 = ticks[:-1], ticks[1:]
        n = t1 - t0
        w = 2 * math.pi * self.clock_hz / _TWO64                 # omega unit -> rad/s
        tab = self.table
        o0 = [tab.omega(a) for a in t0.tolist()]
        o1 = [tab.omega(b - 1) for b in t1.tolist()]
        omega0 = np.array(o0, dtype=np.float64)
        omega1 = np.array(o1, dtype=np.float64)
        if any(tw.emulator.ripple):
            # The physics takes the table rate as linear over a step; under ripple it is not
            # (sector steps), so both ends are shifted to make the step's table angle exact:
            # the lock-in model's fringe phase then follows the table's true angle.
            shift = np.array([(2 * (tab.theta(b) - tab.theta(a)) - (v0 + v1) * (b - a))
                              / (2 * (b - a)) for a, b, v0, v1
                              in zip(t0.tolist(), t1.tolist(), o0, o1)], dtype=np.float64)
            omega0, omega1 = omega0 + shift, omega1 + shift
        input_rate = tw.input_rate(self.plat, t0, self.clock_hz)
        extra = tw.gyro.extra_angle(n / self.clock_hz, omega0 * w, omega1 * w, input_rate)
        phi_steps = np.rint(extra / tw.q_rad * 2.0**32)           # 2^-32 count per step
        carry = self._phi_carry
        for a, k, dphi in zip(t0.tolist(), n.tolist(), phi_steps.tolist()):
            total = (int(dphi) << 32) + carry
            r = total // k
            carry = total - r * k
            self.rlg.set_rate(a, r)
        self._phi_carry = carry
        self._sched_end = to

    # --- status registers ------------------------------------------------------------------

    def status(self, name):
        """Live value of a RO register."""
        tw = self.twin
        if name in tw.ident:
            return tw.ident[name]
        if name == "TIMEBASE":
            return self.tick
        if name in ("RLG_COUNT", "BIAS_COUNT", "PLAT_COUNT", "BIAS_PHASE", "SEQ", "CORE_STATUS"):
            return self._core_status(name)
        if name == "BIAS_STATUS":
            s = self.seq
            return REGISTERS["BIAS_STATUS"].pack(
                state=int(s.state), turn=s.turn, fault=s.fault, fault_cause=s.fault_cause,
                motor_en=s.motor_en, motor_dir=s.motor_dir)
        if name == "BIAS_REVERSALS":
            return self.seq.reversals
        if name == "PLAT_STATUS":
            o = self.motion.outputs()
            return REGISTERS["PLAT_STATUS"].pack(
                state=o["state"], moving=o["moving"], settled=o["settled"], fault=o["fault"],
                fault_cause=o["fault_cause"], enable=o["enable"], dir=o["dir"])
        if name == "PLAT_ERROR":
            return self.motion.error & 0xFFFF_FFFF
        if name == "PLAT_STEPS":
            return self.motion.steps_issued
        if name.startswith("ACC_"):
            return self._acc_status(name)
        return 0

    def _core_status(self, name):
        fc, t = self.fast, self.tick
        if name == "PLAT_COUNT":
            return self._plat_count & 0xFFFF_FFFF
        if name == "SEQ":
            return fc.marks & 0xFFFF_FFFF
        if name == "CORE_STATUS":           # no decoder errors in the twin; the FIFO is sim.board's
            homed = self._plat_index_before(t - fc.lat["plat"]) is not None
            return REGISTERS["CORE_STATUS"].pack(index_seen=int(fc.index_tick is not None),
                                                 plat_homed=int(homed))
        if not fc._started or t <= fc._quiet():
            return 0
        if name == "RLG_COUNT":
            self._extend_schedule(t)
            x = t - fc.lat["rlg"]
            return (fc.params.rlg_init + self.rlg.position(x) - fc.base["rlg"]) & 0xFFFF_FFFF
        pos = self.table.bias_position(t - fc.lat["bias"])
        if name == "BIAS_COUNT":
            return (fc.params.bias_init + pos - fc.base["bias"]) & 0xFFFF_FFFF
        if fc.index_tick is None:
            return 0
        return (pos - fc.index_position) % max(1, fc.bias_cpr)

    def _acc_status(self, name):
        c = self.config
        if name == "ACC_FIRST_SEQ":
            return self._acc_first_seq
        out = accumulate(self._acc_records, n=c.get("ACC_N", 48), m=c.get("ACC_M", 16),
                         k_fixed=_signed(c.get("ACC_K", 0), 48), bias_cpr=c.get("BIAS_CPR", 16384))
        if not self._acc_armed:
            out = dict(out, busy=False, done=False)
        if name == "ACC_STATUS":
            return REGISTERS["ACC_STATUS"].pack(busy=int(out["busy"]), done=int(out["done"]),
                                                count=out["count"], flags=out["flags"])
        key = {"ACC_SUM_A": "sum_a", "ACC_SUM_D": "sum_d", "ACC_START_A": "start_a",
               "ACC_END_A": "end_a", "ACC_START_D": "start_d", "ACC_END_D": "end_d"}[name]
        return out[key] % (1 << 96)


def _signed(value, width):
    value &= (1 << width) - 1
    return value - (1 << width) if value >> (width - 1) else value
