"""Cycle-exact reference model of the bias sequencer (:class:`hdl.sequencer.BiasSequencer`).

The model is a state machine stepped one clock cycle at a time (:meth:`SequencerModel.step`),
with a fast path (:meth:`SequencerModel.advance`) that jumps over quiet cycles, those without a
strobe: then only the mark-timeout counter moves, so a run of ``n`` quiet cycles costs O(1).

Ticks count clock cycles from the release of reset. The inputs given for cycle ``n`` are those
sampled by the edge that ends it; the outputs after :meth:`step` are what the gateware shows from
cycle ``n + 1`` on. :meth:`SequencerModel.run` replays an input event list and returns the
output changes as ``(tick, name, value)`` with the tick from which the new value shows.
"""

from contract.states import SeqState, SEQ_CAUSE_TIMEOUT, SEQ_CAUSE_ESTOP, SEQ_CAUSE_DRIVE
from contract.params import REVERSALS_WIDTH, TURNS_WIDTH

__all__ = ["SequencerModel", "OUTPUTS", "STROBES", "LEVELS"]

#: Output ports, in the order traces list simultaneous changes.
OUTPUTS = ("motor_en", "motor_dir", "state", "turn", "fault", "fault_cause", "reversals")
#: One-cycle inputs (``mark_dir`` travels with ``mark``).
STROBES = ("mark", "start", "stop", "clear")
#: Inputs that hold their value until changed.
LEVELS = ("mark_dir", "turns", "mark_timeout", "estop", "drive_fault")

_REV_MASK = (1 << REVERSALS_WIDTH) - 1
_RUNNING = (SeqState.FORWARD, SeqState.BACKWARD)


class SequencerModel:
    """State of one sequencer; attributes named as the gateware's ports."""

    def __init__(self, *, reversals_init=0, turns=8, mark_timeout=0):
        self.tick = 0                   # the next cycle to be stepped
        self.levels = dict(mark_dir=0, turns=turns, mark_timeout=mark_timeout, estop=0,
                           drive_fault=0)
        self.motor_en = self.motor_dir = 0
        self.state = SeqState.IDLE
        self.turn = 0
        self.fault = self.fault_cause = 0
        self.reversals = reversals_init
        self.timer = 0

    def outputs(self):
        return {name: int(getattr(self, name)) for name in OUTPUTS}

    # --- one cycle -------------------------------------------------------------------------

    def step(self, mark=0, start=0, stop=0, clear=0, **levels):
        """One clock cycle; ``levels`` update the held inputs first (e.g. ``estop=1``)."""
        for name, value in levels.items():
            if name not in self.levels:
                raise KeyError(name)
            self.levels[name] = int(value)
        lv = self.levels
        running = self.state in _RUNNING
        timeout = lv["mark_timeout"]
        timed_out = running and not mark and timeout != 0 and self.timer >= timeout
        level_causes = (SEQ_CAUSE_ESTOP if lv["estop"] else 0) | \
                       (SEQ_CAUSE_DRIVE if lv["drive_fault"] else 0)
        causes = level_causes | (SEQ_CAUSE_TIMEOUT if timed_out else 0)
        turns_eff = lv["turns"] or 1

        if self.state == SeqState.FAULT:
            if clear:
                self.fault_cause = level_causes
                self.fault = int(level_causes != 0)
                if not level_causes:
                    self.state = SeqState.IDLE
            else:
                self.fault_cause |= level_causes
        elif causes:
            self.state, self.motor_en, self.fault = SeqState.FAULT, 0, 1
            self.fault_cause |= causes
        elif running:
            if stop:
                self.state, self.motor_en = SeqState.IDLE, 0
            elif mark:
                self.timer = 1
                if lv["mark_dir"] == self.motor_dir:
                    if self.turn >= turns_eff:
                        self.motor_dir ^= 1
                        self.state = SeqState.FORWARD if self.motor_dir else SeqState.BACKWARD
                        self.turn = 0
                        self.reversals = (self.reversals + 1) & _REV_MASK
                    else:
                        self.turn = (self.turn + 1) & ((1 << TURNS_WIDTH) - 1)
            else:
                self.timer = 1 if timeout == 0 else (self.timer + 1) & 0xFFFF_FFFF
        elif start and not stop:
            self.state, self.motor_en, self.motor_dir = SeqState.FORWARD, 1, 1
            self.turn, self.timer = 0, 1
        self.tick += 1

    # --- quiet cycles ----------------------------------------------------------------------

    def quiet_cycles_before_change(self):
        """How many quiet cycles from now change nothing but the timeout counter (None: any
        number)."""
        lv = self.levels
        if self.state == SeqState.FAULT:
            return None if self.fault_cause | self._level_causes() == self.fault_cause else 0
        if lv["estop"] or lv["drive_fault"]:
            return 0
        if self.state in _RUNNING and lv["mark_timeout"]:
            return max(0, lv["mark_timeout"] - self.timer)
        return None

    def _level_causes(self):
        return (SEQ_CAUSE_ESTOP if self.levels["estop"] else 0) | \
               (SEQ_CAUSE_DRIVE if self.levels["drive_fault"] else 0)

    def advance(self, n):
        """``n`` quiet cycles (no strobes, held inputs unchanged), in O(1) per output change."""
        end = self.tick + n
        while self.tick < end:
            free = self.quiet_cycles_before_change()
            jump = end - self.tick if free is None else min(free, end - self.tick)
            if jump:
                if self.state in _RUNNING:
                    self.timer = 1 if self.levels["mark_timeout"] == 0 else self.timer + jump
                self.tick += jump
            else:
                self.step()

    # --- replay ----------------------------------------------------------------------------

    def run(self, events, end_tick):
        """Replays ``events`` ``{tick: {input: value}}`` (strobes for that cycle only, levels
        held) up to ``end_tick``; returns the output changes ``[(tick, name, value)]``."""
        trace = []
        last = self.outputs()
        for tick in sorted(t for t in events if t < end_tick):
            self._advance_traced(tick - self.tick, trace, last)
            x = events[tick]
            self.step(**{k: v for k, v in x.items() if k in STROBES},
                      **{k: v for k, v in x.items() if k in LEVELS})
            self._record(trace, last)
        self._advance_traced(end_tick - self.tick, trace, last)
        return trace

    def _advance_traced(self, n, trace, last):
        end = self.tick + n
        while self.tick < end:
            free = self.quiet_cycles_before_change()
            if free is None or free >= end - self.tick:
                self.advance(end - self.tick)
                return
            self.advance(free)
            self.step()
            self._record(trace, last)

    def _record(self, trace, last):
        now = self.outputs()
        for name in OUTPUTS:
            if now[name] != last[name]:
                trace.append((self.tick, name, now[name]))
                last[name] = now[name]
