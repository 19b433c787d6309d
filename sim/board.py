"""The simulated board: the twin's instrument model behind the board's real protocol.

:class:`SimBoard` is a byte device (docs/twin.md §3). Bytes written to it are deframed and executed
at once by the protocol model (:class:`sim.link_model.LinkModel`) on the register file model, with
the gateware's register semantics; commands act on the instrument model at the current simulated
tick. Reading returns the pending response, record and fault frames; when none is pending the
simulation runs forward (as fast as it can, never in real time; :class:`sim.paced.PacedBoard`
paces it by the wall clock) until a frame appears or an idle limit of simulated time has passed.

Records latched while the record stream is off wait in a FIFO of the gateware's depth; one that
finds it full is lost, counted in ``LOST_TOTAL`` and flagged in the next record written, as in
the gateware.

Fault injection (tests, ``docs/faults.md``): :meth:`SimBoard.set_inputs` (e-stop and drive-fault
input levels), :meth:`SimBoard.stall_table` (the bias motor stops without the sequencer knowing),
:meth:`SimBoard.stall_platform` (steps go out, the platform stays),
:meth:`SimBoard.lose_platform_index` (the platform encoder's index line Z stays low),
:meth:`SimBoard.reset` (the board restarts: gateware state back to its reset values), and
``bridge_buffer`` (a USB bridge that holds only so many bytes the host has not read; more are
dropped, as a real bridge does when the host stops reading).
"""

from collections import deque

from contract.params import LOST_COUNT_WIDTH, LOST_TOTAL_WIDTH
from contract.registers import REGISTERS, Command, FaultBit
from .link_model import LinkModel
from .regfile_model import RegisterFileModel

__all__ = ["SimBoard"]

_CORE_STATUS = REGISTERS["CORE_STATUS"]
#: The platform settings that pass the motion controller's register stages (hdl/motion.py), and
#: how many cycles before a PLAT_GO they must have been written.
_STAGED = ("PLAT_V_MAX", "PLAT_V_APPROACH", "PLAT_ACCEL")
_PROFILE_STAGES = 2
_STREAM_CTRL = REGISTERS["STREAM_CTRL"]


class SimBoard:
    """A board speaking :mod:`contract.protocol`, backed by ``model`` (an
    :class:`sim.instrument_model.InstrumentModel`).

    ``idle_limit`` is the simulated time, in seconds, that one :meth:`read` runs forward at most
    when nothing is pending. ``bridge_buffer`` (bytes, None: unlimited) is what the USB bridge
    holds for a host that does not read; bytes beyond it are dropped and counted
    (``bridge_drops``).
    """

    def __init__(self, model, *, idle_limit=0.25, bridge_buffer=None):
        self.model = model
        self.idle_ticks = max(1, int(idle_limit * model.clock_hz))
        self.bridge_buffer = bridge_buffer
        self.bridge_drops = 0
        self.resets = 0
        self._power_on()

    def _power_on(self):
        self.regfile = RegisterFileModel(self._read_status, self._on_command, self._on_write)
        self.link = LinkModel(self.regfile)
        self._out = bytearray()
        self._fifo = deque()
        self._pend_lost = 0
        self.lost_total = 0
        self._fault_prev = 0
        self._lost_at_fault = 0
        self.closed = False
        self._profile_tick = -_PROFILE_STAGES       # tick of the last staged platform setting
        self._push_config()

    # --- fault injection -------------------------------------------------------------------

    def set_inputs(self, *, estop=None, plat_fault=None, bias_fault=None):
        """Levels of the e-stop and drive-fault inputs from now on (1 = active); a new fault
        sends its FAULT frame at once, as the gateware does."""
        self.model.set_inputs(estop=estop, plat_fault=plat_fault, bias_fault=bias_fault)
        self._faults()

    def stall_table(self):
        """The bias motor stops (a stall, a broken coupling) while the sequencer still drives it:
        the table decelerates at the emulator's acceleration and stands; marks stop arriving."""
        m = self.model
        m._extend_schedule(m.tick)
        m.table.set_drive(m.tick, 0, m.seq.motor_dir)

    def stall_platform(self):
        """The platform motor stalls: step pulses go out, the platform (and its encoder) stays
        (the emulator's ``plat_stall``). Needs the model's stepped moves (``fast_moves`` off)."""
        if self.model.twin.fast_moves:
            raise ValueError("stall_platform needs a twin with fast_moves=False")
        self.model._platform_step = lambda tick, up: None

    def lose_platform_index(self):
        """The platform encoder's index line Z stays low from now on (a broken wire, an encoder
        without its index): a core not yet homed never homes. Works with fast and stepped
        moves; a :meth:`reset` wires the index again."""
        m = self.model
        m.plat.lose_index(m.tick)
        if m.fast._plat_index is not None and m.fast._plat_index > m.tick:
            m.fast._plat_index = None       # an index a fast move was still to reach

    def reset(self):
        """The board restarts (reset button, power glitch): a fresh instrument model of the same
        twin (time base, counters, sequencer, motion from their reset values), register file,
        link and FIFO; bytes not yet read are gone."""
        from .instrument_model import InstrumentModel
        self.model = InstrumentModel(self.model.twin)
        self.resets += 1
        self._power_on()

    def _emit(self, data):
        """Board-to-host bytes into the bridge (at most ``bridge_buffer`` unread)."""
        if self.bridge_buffer is not None:
            room = max(0, self.bridge_buffer - len(self._out))
            self.bridge_drops += max(0, len(data) - room)
            data = data[:room]
        self._out += data

    # --- byte device -----------------------------------------------------------------------

    def write(self, data):
        """Host-to-board bytes, acted on at once."""
        if self.closed:
            raise ConnectionError("simulated board is closed")
        self._emit(self.link.feed(bytes(data)))
        return len(data)

    def read(self, size=65536):
        """Board-to-host bytes (at most ``size``); runs the simulation forward while nothing is
        pending, up to the idle limit."""
        if self.closed:
            raise ConnectionError("simulated board is closed")
        if not self._out:
            self.run_for(self.idle_ticks, stop_on_output=True)
        out = bytes(self._out[:size])
        del self._out[:size]
        return out

    def close(self):
        self.closed = True

    @property
    def pending(self):
        """Bytes waiting to be read."""
        return len(self._out)

    # --- simulation ------------------------------------------------------------------------

    def run_for(self, ticks, *, stop_on_output=False):
        """Runs the instrument model ``ticks`` forward (or until output appears)."""
        end = self.model.tick + ticks
        while self.model.tick < end:
            records = self.model.advance(end, stop_after_record=stop_on_output)
            for rec in records:
                self._latched(rec)
            self._faults()
            if stop_on_output and self._out:
                break

    def _latched(self, rec):
        depth = self.model.fifo_depth
        streaming = _STREAM_CTRL.unpack(self.regfile["STREAM_CTRL"])["enable"]
        if not streaming and len(self._fifo) >= depth:
            self.lost_total = (self.lost_total + 1) % (1 << LOST_TOTAL_WIDTH)
            self._pend_lost = min(self._pend_lost + 1, (1 << LOST_COUNT_WIDTH) - 1)
            return
        if self._pend_lost:
            rec = dict(rec, lost=1, lost_count=self._pend_lost)
            self._pend_lost = 0
        self._fifo.append(rec)
        self._drain()

    def _drain(self):
        if _STREAM_CTRL.unpack(self.regfile["STREAM_CTRL"])["enable"]:
            while self._fifo:
                self._emit(self.link.record_frame(self._fifo.popleft()))

    def _fault_status(self):
        status = self.model.fault_status()
        if self.lost_total != self._lost_at_fault:
            status |= FaultBit.RECORD_LOST
        return int(status)

    def _faults(self):
        status = self._fault_status()
        new = status & ~self._fault_prev & 0x3F
        self._fault_prev = status & 0x3F
        if new:
            self._lost_at_fault = self.lost_total
            self._emit(self.link.fault_frame(status))

    # --- register file ---------------------------------------------------------------------

    def _read_status(self, reg):
        name = reg.name
        if name == "CORE_STATUS":
            core = _CORE_STATUS.unpack(self.model.status(name))
            return _CORE_STATUS.pack(**{**core, "fifo_level": len(self._fifo)})
        if name == "LOST_TOTAL":
            return self.lost_total
        if name == "FAULT_STATUS":
            return self._fault_status()
        if name in ("LINK_FRAMES_OK", "LINK_CRC_ERRORS", "LINK_FRAMING_ERRORS"):
            return getattr(self.link, name[5:].lower())
        if name == "LINK_ERROR_RESPONSES":
            return self.link.error_responses
        if name == "LINK_RESENDS":
            return self.link.resends
        if name in ("LINK_UART_ERRORS", "LINK_BUSY_DROPS"):
            return 0
        return self.model.status(name)

    def _on_command(self, reg, bits):
        if bits & Command.PLAT_GO and self.model.tick - self._profile_tick < _PROFILE_STAGES:
            # The motion controller's velocity settings pass two register stages and must be
            # stable from two cycles before PLAT_GO; a host's next request always comes later
            # on a board's link, but here the requests are executed in the same cycle.
            self.run_for(_PROFILE_STAGES - (self.model.tick - self._profile_tick))
        self.model.command(Command(bits & sum(Command)))
        self._faults()

    def _on_write(self, reg):
        if reg.name == "STREAM_CTRL":
            self._drain()
        else:
            if reg.name in _STAGED:
                self._profile_tick = self.model.tick
            self.model.configure(reg.name, self.regfile[reg.name])

    def _push_config(self):
        for reg in REGISTERS:
            if reg.access.value == "rw" and reg.name != "STREAM_CTRL":
                self.model.configure(reg.name, self.regfile[reg.name])

