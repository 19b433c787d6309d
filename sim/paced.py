"""A simulated board paced by the wall clock (``nf-host sim-board --realtime``, ``docs/twin.md`` §3).

:class:`sim.board.SimBoard` runs its model forward inside ``read()`` as fast as it can compute.
:class:`PacedBoard` wraps such a board so that its board time never runs ahead of the wall time
since the session started (its first ``read`` or ``write``), times ``speed``: records arrive at
the pace a board sends them, a platform move takes its seconds, and the host's wall-clock
timeouts (``host/link.py``) meet a board as slow as a real one. A ``read`` with nothing pending
runs the model forward only up to that limit; less than ``poll`` s of wall time short of it, it
first sleeps until ``poll`` s are there to run (so a board with nothing to say costs no CPU), and
returns ``b""`` if nothing came of it.

The model may fall behind the limit (a loaded machine, a speed it cannot keep up with): it then
catches up as fast as it computes, never past the limit. A board that restarts
(:meth:`sim.board.SimBoard.reset`: a fresh model, its time base from 0) is paced from the restart.
Everything else (``model``, fault injection, ``pending``) is the wrapped board's.
"""

import math
import time

__all__ = ["PacedBoard", "paced_factory", "check_speed"]


def check_speed(value):
    """The pace ``value`` as a float: finite and > 0, else ValueError."""
    try:
        speed = float(value)
    except (TypeError, ValueError):
        speed = math.nan
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"the pace must be a finite speed > 0, not {value!r}")
    return speed


class PacedBoard:
    """``device`` (a :class:`sim.board.SimBoard`) whose board time follows ``clock()`` (s) times
    ``speed``, from the first ``read`` or ``write``; ``poll`` (s of wall time) is the least a ``read``
    runs the model, sleeping first as needed."""

    def __init__(self, device, *, speed=1.0, poll=0.002, clock=time.monotonic, sleep=time.sleep):
        self.device = device
        self.speed = check_speed(speed)
        self.poll = poll
        self._clock, self._sleep = clock, sleep
        self._model = None          # the model the pace was started on
        self._t0 = None             # wall time of the session's start (or the board's restart)
        self._tick0 = 0             # the model's tick then

    def __getattr__(self, name):    # model, pending, set_inputs, stall_table, reset, ...
        try:
            device = self.__dict__["device"]
        except KeyError:
            raise AttributeError(name) from None
        return getattr(device, name)

    # --- the pace --------------------------------------------------------------------------

    def _start(self):
        """Starts the pace at the first byte, and again when the board restarted."""
        model = self.device.model
        if model is not self._model:
            self._model, self._t0, self._tick0 = model, self._clock(), model.tick

    def limit_tick(self):
        """The last tick the board may have reached now."""
        self._start()
        elapsed = max(0.0, self._clock() - self._t0)
        return self._tick0 + int(elapsed * self.speed * self._model.clock_hz)

    @property
    def board_time(self):
        """The board's time since the pace started, s."""
        self._start()
        return (self._model.tick - self._tick0) / self._model.clock_hz

    @property
    def wall_time(self):
        """Wall time since the pace started, s."""
        self._start()
        return self._clock() - self._t0

    # --- byte device -----------------------------------------------------------------------

    def write(self, data):
        self._start()
        return self.device.write(data)

    def read(self, size=65536):
        """Board-to-host bytes (at most ``size``): what is pending, else what the board sends
        until it reaches the wall clock's limit (sleeping first while less than
        ``poll`` s are there to run)."""
        dev = self.device
        if dev.closed or dev.pending:
            return dev.read(size)
        limit = self.limit_tick()
        model = self._model
        rate = model.clock_hz * self.speed                 # ticks to the wall-clock second
        if limit - model.tick < self.poll * rate:          # less than poll s to run: wait for it
            self._sleep(self.poll - max(0, limit - model.tick) / rate)
            limit = self.limit_tick()
        room = limit - model.tick
        if room > 0:
            dev.run_for(min(dev.idle_ticks, room), stop_on_output=True)
        return dev.read(size) if dev.pending else b""

    def close(self):
        self.device.close()


def paced_factory(device_factory, speed=1.0):
    """A device factory whose boards are ``device_factory()``'s, paced at ``speed``."""
    def factory():
        return PacedBoard(device_factory(), speed=speed)
    return factory
