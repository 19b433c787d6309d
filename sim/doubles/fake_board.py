"""A protocol-speaking stand-in for the board, for the host's tests: the real register map, link
engine and register-file semantics (:mod:`sim.link_model`, :mod:`sim.regfile_model`) over a
simple event clock, with no physics.

It is a byte device (``docs/twin.md`` §3): ``write(data)`` acts at once, ``read(size)`` returns
pending output, and when there is none runs its clock forward (to the next event) until output
appears or ``idle_limit`` seconds of simulated time pass. Behaviour, simplified from the gateware:

* identification registers from the constructor (so tests can give a wrong protocol version,
  magic or build hash);
* ``BIAS_START``: one record per ``rev_time`` seconds, ``BIAS_TURNS`` revolutions each way, a
  0-delta sample at each reversal; the RLG count gains ``rlg_cpr`` counts per revolution in the
  table's direction plus ``input_counts`` (the "input" part) plus small integer noise;
* ``PLAT_GO``: the platform is moving for ``move_time`` seconds, then sits at ``PLAT_TARGET``
  (settled); ``plat_stuck`` makes it fault with a timeout instead; ``dir`` is set at ``PLAT_GO``
  as the gateware sets it (the sign of the move, PLAT_CONFIG ``dir_invert``);
* ``ACC_START``: the accumulator's sums from the next ``ACC_N + 1`` records, by
  :func:`sim.accumulator_model.accumulate`;
* records go out as RECORD frames while the stream is on, else into a FIFO of ``fifo_depth``;
  a full FIFO loses records (counted, flagged, and a FAULT frame with RECORD_LOST);
* faults (``set_estop``, ``set_drive_fault``, ``inject_fault``) raise FAULT_STATUS bits and send a
  FAULT frame for each new bit.

Test hooks: ``inject_record``, ``inject_bytes`` (raw bytes on the wire), ``drop_responses`` and
``corrupt_responses`` (the next n command responses are lost / get a bad CRC).
"""

import collections

import numpy as np

from contract.accumulator import FRAC_BITS, N_MAX
from contract.protocol import PROTOCOL_VERSION, Deframer, crc16, stuff
from contract.record import record_from_int, record_to_int
from contract.registers import REGISTERS, MAGIC, GATEWARE_VERSION, Command, FaultBit, BoardFlag
from contract.states import (SeqState, SEQ_CAUSE_ESTOP, SEQ_CAUSE_DRIVE, MotionState,
                             MOT_CAUSE_TIMEOUT, MOT_CAUSE_ESTOP, MOT_CAUSE_DRIVE)
from sim.accumulator_model import accumulate
from sim.link_model import LinkModel
from sim.regfile_model import RegisterFileModel

__all__ = ["FakeBoard", "counts_to_k_fixed"]

_MASK32 = 0xFFFF_FFFF
_R = REGISTERS


class FakeBoard:
    """The stand-in board. Times are in seconds of simulated time; the clock counts ticks of
    ``clock_hz``."""

    def __init__(self, *, clock_hz=100_000_000, build_hash=0x0123_4567_89AB_CDEF, magic=MAGIC,
                 protocol_version=PROTOCOL_VERSION, gateware_version=GATEWARE_VERSION,
                 board_flags=BoardFlag.SIMULATED, rev_time=2.0, rlg_cpr=2_160_000,
                 input_counts=22, noise_counts=3, move_time=1.0, idle_limit=0.05,
                 fifo_depth=16, seed=1):
        self.clock_hz = int(clock_hz)
        self.ident = {"MAGIC": magic, "PROTOCOL_VERSION": protocol_version,
                      "GATEWARE_VERSION": gateware_version, "BUILD_HASH": build_hash,
                      "CLOCK_HZ": self.clock_hz, "BOARD_FLAGS": int(board_flags)}
        self.rev_ticks = round(rev_time * self.clock_hz)
        self.move_ticks = round(move_time * self.clock_hz)
        self.idle_ticks = max(1, round(idle_limit * self.clock_hz))
        self.rlg_cpr, self.input_counts, self.noise_counts = rlg_cpr, input_counts, noise_counts
        self.fifo_depth = fifo_depth
        self.rng = np.random.default_rng(seed)

        self.regfile = RegisterFileModel(self._status, self._command, self._written)
        self.link = LinkModel(self.regfile)
        self.now = 0
        self.out = bytearray()
        self.fifo = collections.deque()
        self.records_made = []               # every record latched, as dicts (for tests)
        # test hooks
        self.drop_responses = 0
        self.corrupt_responses = 0
        self.plat_stuck = False
        # state
        self.seq = 0
        self.lost_total = 0
        self.lost_pending = 0
        self.rlg = 0
        self.bias_state = SeqState.IDLE
        self.bias_dir = 1
        self.bias_turn = 0
        self.bias_cause = 0
        self.reversals = 0
        self.next_mark = None
        self.first_mark = True
        self.plat_pos = 0
        self.plat_state = MotionState.IDLE
        self.plat_cause = 0
        self.plat_done_at = None
        self.plat_settled = False
        self.plat_en = False
        self.plat_dir = 0
        self.levels = 0                      # ESTOP / PLAT_DRIVE / BIAS_DRIVE input levels
        self.fault_sent = 0                  # fault bits already announced by a FAULT frame
        self.record_lost_flag = False
        self.acc_records = None
        self.acc_out = None
        self.acc_first_seq = 0
        self._stream_flush = False

    # --- byte device -----------------------------------------------------------------------

    def write(self, data):
        """Host to board bytes, acted on at once."""
        responses = self.link.feed(bytes(data))
        for frame in Deframer().feed(responses):
            if self.drop_responses:
                self.drop_responses -= 1
                continue
            content = bytes([frame.version, int(frame.type), frame.tag]) + frame.body
            crc = crc16(content)
            if self.corrupt_responses:
                self.corrupt_responses -= 1
                crc ^= 0x0001
            self.out += stuff(content + bytes([crc >> 8, crc & 0xFF]))
        self._announce_faults()
        if self._stream_flush:
            self._stream_flush = False
            while self.fifo:
                self.out += LinkModel.record_frame(self.fifo.popleft())

    def read(self, size):
        """Up to ``size`` bytes of output; runs the clock forward while there is none."""
        deadline = self.now + self.idle_ticks
        while not self.out and self.now < deadline:
            self._advance(deadline)
        data = bytes(self.out[:size])
        del self.out[:size]
        return data

    # --- test hooks --------------------------------------------------------------------------

    def inject_record(self, **fields):
        """Latch a record with the given leaf fields (seq and t_mark filled in if absent)."""
        fields.setdefault("seq", self.seq)
        fields.setdefault("t_mark", self.now)
        self.seq = (fields["seq"] + 1) & _MASK32
        self._latch(fields)

    def inject_bytes(self, data):
        """Put raw bytes on the board-to-host wire (garbage, partial frames)."""
        self.out += bytes(data)

    def inject_fault(self, bits):
        """Announce a FAULT frame with ``bits`` (FaultBit) on top of the current status."""
        self.out += LinkModel.fault_frame(self._fault_status() | int(bits))

    def set_estop(self, active=True):
        self._set_level(FaultBit.ESTOP, active)

    def set_drive_fault(self, *, bias=None, platform=None):
        if bias is not None:
            self._set_level(FaultBit.BIAS_DRIVE, bias)
        if platform is not None:
            self._set_level(FaultBit.PLAT_DRIVE, platform)

    # --- registers ---------------------------------------------------------------------------

    def _status(self, reg):
        name = reg.name
        if name in self.ident:
            return self.ident[name]
        fifo = min(len(self.fifo), 255)
        values = {
            "TIMEBASE": self.now, "RLG_COUNT": self.rlg, "BIAS_COUNT": 0,
            "PLAT_COUNT": self.plat_pos,
            "CORE_STATUS": _R["CORE_STATUS"].pack(index_seen=1, plat_homed=1, fifo_level=fifo),
            "SEQ": self.seq, "LOST_TOTAL": self.lost_total,
            # the sequencer drives the motor exactly while it runs
            "BIAS_STATUS": _R["BIAS_STATUS"].pack(
                state=int(self.bias_state), turn=self.bias_turn,
                fault=int(self.bias_state == SeqState.FAULT), fault_cause=self.bias_cause,
                motor_en=int(self._bias_running()), motor_dir=self.bias_dir),
            "BIAS_REVERSALS": self.reversals,
            "PLAT_STATUS": _R["PLAT_STATUS"].pack(
                state=int(self.plat_state), moving=int(self._plat_moving()),
                settled=int(self.plat_settled), fault=int(self.plat_state == MotionState.FAULT),
                fault_cause=self.plat_cause, enable=int(self.plat_en), dir=self.plat_dir),
            "PLAT_ERROR": self.regfile["PLAT_TARGET"] - self.plat_pos,
            "FAULT_STATUS": self._fault_status(),
            "LINK_FRAMES_OK": self.link.frames_ok, "LINK_CRC_ERRORS": self.link.crc_errors,
            "LINK_FRAMING_ERRORS": self.link.framing_errors,
            "LINK_ERROR_RESPONSES": self.link.error_responses, "LINK_RESENDS": self.link.resends,
            "ACC_FIRST_SEQ": self.acc_first_seq,
        }
        if self.acc_out is not None:
            acc = self.acc_out
            values["ACC_STATUS"] = _R["ACC_STATUS"].pack(
                busy=int(acc["busy"]), done=int(acc["done"]), count=acc["count"], flags=acc["flags"])
            for key in ("sum_a", "sum_d", "start_a", "end_a", "start_d", "end_d"):
                values["ACC_" + key.upper()] = acc[key]
        return values.get(name, 0)

    def _written(self, reg):
        if reg.name == "STREAM_CTRL" and self._streaming():
            self._stream_flush = True

    def _command(self, reg, bits):
        bits = Command(bits & 0x7F)
        if bits & Command.CLEAR_FAULTS:
            if self.bias_state == SeqState.FAULT and not self._bias_level_causes():
                self.bias_state, self.bias_cause = SeqState.IDLE, 0
            if self.plat_state == MotionState.FAULT and not self._plat_level_causes():
                self.plat_state, self.plat_cause = MotionState.IDLE, 0
            self.fault_sent &= self.levels
        if bits & Command.BIAS_STOP:
            if self._bias_running():
                self.bias_state, self.next_mark = SeqState.IDLE, None
        elif bits & Command.BIAS_START and self.bias_state == SeqState.IDLE:
            self.bias_state, self.bias_dir, self.bias_turn = SeqState.FORWARD, 1, 0
            self.next_mark = self.now + self.rev_ticks // 4
            self.first_mark = True
        if bits & Command.PLAT_STOP:
            if self.plat_state not in (MotionState.IDLE, MotionState.FAULT):
                self.plat_state, self.plat_en, self.plat_done_at = MotionState.IDLE, False, None
        elif bits & Command.PLAT_GO and self.plat_state in (MotionState.IDLE, MotionState.DONE):
            if self._plat_level_causes():
                self._plat_fault(self._plat_level_causes())
            else:
                self.plat_state, self.plat_en, self.plat_settled = MotionState.CRUISE, True, False
                self.plat_done_at = self.now + self.move_ticks
                self.plat_dir = self._go_dir()
        if bits & Command.ACC_START:
            self.acc_records = []
            self.acc_out = self._accumulate()

    # --- the clock ---------------------------------------------------------------------------

    def _advance(self, deadline):
        events = [t for t in (self.next_mark, self.plat_done_at) if t is not None and t <= deadline]
        if not events:
            self.now = deadline
            return
        self.now = max(self.now, min(events))
        if self.plat_done_at is not None and self.now >= self.plat_done_at:
            self.plat_done_at = None
            if self.plat_stuck:
                self._plat_fault(MOT_CAUSE_TIMEOUT)
            else:
                self.plat_pos = self.regfile["PLAT_TARGET"]
                self.plat_state, self.plat_settled = MotionState.DONE, True
        if self.next_mark is not None and self.now >= self.next_mark:
            self.next_mark += self.rev_ticks
            self._mark()
        self._announce_faults()

    def _mark(self):
        """One mark crossing of the running bias table."""
        cpr = self.regfile["BIAS_CPR"]
        if self.first_mark:
            delta, sign = 0, 0
            self.first_mark = False
        elif self.bias_turn >= max(1, self.regfile["BIAS_TURNS"]):
            delta, sign = 0, 0                       # the sample across a reversal
            self.bias_dir ^= 1
            self.bias_turn = 0
            self.reversals = (self.reversals + 1) & 0xFFFF
            self.bias_state = SeqState.FORWARD if self.bias_dir else SeqState.BACKWARD
        else:
            sign = 1 if self.bias_dir else -1
            delta = sign * cpr
            self.bias_turn += 1
        noise = int(self.rng.integers(-self.noise_counts, self.noise_counts + 1))
        self.rlg = _wrap32(self.rlg + sign * self.rlg_cpr + self.input_counts + noise)
        jitter = int(self.rng.integers(-50, 51))
        fields = {"seq": self.seq, "t_mark": self.now + jitter, "rlg_mark": self.rlg,
                  "rlg_ref": self.rlg, "t_ref0": self.now - 200, "t_ref1": self.now - 100,
                  "bias_delta": delta, "plat_pos": self.plat_pos, "dir": self.bias_dir,
                  "first": int(not self.records_made),
                  "plat_moving": int(self._plat_moving()), "plat_homed": 1,
                  "seq_state": int(self.bias_state)}
        self.seq = (self.seq + 1) & _MASK32
        self._latch(fields)

    def _latch(self, fields):
        if self.lost_pending:
            fields = {**fields, "lost": 1, "lost_count": min(self.lost_pending, 255)}
            self.lost_pending = 0
        self.records_made.append(fields)
        if self.acc_records is not None and len(self.acc_records) <= self.regfile["ACC_N"]:
            if not self.acc_records:
                self.acc_first_seq = fields["seq"]
            self.acc_records.append(_full_record(fields))
            self.acc_out = self._accumulate()
        if self._streaming() and not self.fifo:
            self.out += LinkModel.record_frame(fields)
        elif len(self.fifo) < self.fifo_depth:
            self.fifo.append(fields)
        else:
            self.lost_total = (self.lost_total + 1) & _MASK32
            self.lost_pending += 1
            self.record_lost_flag = True

    def _accumulate(self):
        k = self.regfile["ACC_K"]
        k -= (1 << 48) if k >> 47 else 0
        n, m = min(self.regfile["ACC_N"], N_MAX), min(self.regfile["ACC_M"], N_MAX)
        return accumulate(self.acc_records, n=n, m=m, k_fixed=k, bias_cpr=self.regfile["BIAS_CPR"])

    def _streaming(self):
        return _R["STREAM_CTRL"].unpack(self.regfile["STREAM_CTRL"])["enable"]

    def _go_dir(self):
        """``dir`` after PLAT_GO, as the gateware sets it (simplified): toward the main move
        (PLAT_MOVE_STEPS) if it has steps, else toward the target (the final approach); unchanged
        at the target. 1 = the encoder counting up, unless PLAT_CONFIG ``dir_invert``."""
        steps = _wrap32(self.regfile["PLAT_MOVE_STEPS"])
        error = _wrap32(self.regfile["PLAT_TARGET"]) - self.plat_pos
        up = steps > 0 if steps else error > 0 if error else None
        if up is None:
            return self.plat_dir
        invert = _R["PLAT_CONFIG"].unpack(self.regfile["PLAT_CONFIG"])["dir_invert"]
        return int(up) ^ invert

    # --- faults ------------------------------------------------------------------------------

    def _bias_running(self):
        return self.bias_state in (SeqState.FORWARD, SeqState.BACKWARD)

    def _plat_moving(self):
        return self.plat_state in (MotionState.ACCEL, MotionState.CRUISE, MotionState.DECEL,
                                   MotionState.APPROACH, MotionState.SETTLING)

    def _bias_level_causes(self):
        return ((SEQ_CAUSE_ESTOP if self.levels & FaultBit.ESTOP else 0)
                | (SEQ_CAUSE_DRIVE if self.levels & FaultBit.BIAS_DRIVE else 0))

    def _plat_level_causes(self):
        return ((MOT_CAUSE_ESTOP if self.levels & FaultBit.ESTOP else 0)
                | (MOT_CAUSE_DRIVE if self.levels & FaultBit.PLAT_DRIVE else 0))

    def _plat_fault(self, cause):
        self.plat_state, self.plat_cause = MotionState.FAULT, self.plat_cause | cause
        self.plat_en, self.plat_settled, self.plat_done_at = False, False, None

    def _set_level(self, bit, active):
        self.levels = (self.levels | bit) if active else (self.levels & ~bit)
        if active and self._bias_running() and self._bias_level_causes():
            self.bias_state, self.next_mark = SeqState.FAULT, None
            self.bias_cause |= self._bias_level_causes()
        if active and self._plat_level_causes():
            self._plat_fault(self._plat_level_causes())
        self._announce_faults()

    def _fault_status(self):
        return (int(self.bias_state == SeqState.FAULT) | (int(self.plat_state == MotionState.FAULT) << 1)
                | int(self.levels) | (int(self.record_lost_flag) << 5))

    def _announce_faults(self):
        status = self._fault_status()
        if status & ~self.fault_sent:
            self.out += LinkModel.fault_frame(status)
            self.record_lost_flag = False
            self.fault_sent = status & ~FaultBit.RECORD_LOST
        self.fault_sent &= status


def _wrap32(v):
    v &= _MASK32
    return v - (1 << 32) if v >> 31 else v


def _full_record(fields):
    """A record dict with every leaf field (absent ones 0), as the accumulator model reads."""
    return record_from_int(record_to_int(fields))


def counts_to_k_fixed(counts_per_rev):
    """ACC_K value for ``counts_per_rev`` RLG counts per table revolution."""
    return round(counts_per_rev * (1 << FRAC_BITS))

