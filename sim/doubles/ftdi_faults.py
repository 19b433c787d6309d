"""Faults of the FTDI path, for the emulated bridges of :mod:`sim.doubles.usb_ftdi`: byte errors on
the UART line and a stall of the chip's USB side, between the chip and the board.

:class:`FaultyLine` wraps the board's byte device (``docs/twin.md`` §3) and is given to
``ft231x()`` / ``ft2232h()`` in its place:

* byte errors: each byte, in each direction, is corrupted with probability ``byte_error_rate``
  (XOR with a random nonzero value), from a generator seeded with ``seed`` (the same faults on
  every run of the same exchange);
* a stall: from ``stall_at`` for ``stall_time`` seconds of *board* time (``clock()``, s; the
  twin runs only while the host reads, so wall time says nothing of what the board sent), the
  chip passes no bytes. The board keeps sending: the chip's receive buffer keeps the first
  ``rx_buffer`` bytes (:data:`contract.link_budget.BRIDGE_RX_BUFFER`: FT231X 512, FT2232H 4096) and drops the
  rest (``rx_dropped``), as a chip without flow control does; it gives them to the host when the
  stall ends. Bytes the host writes meanwhile are lost (``tx_dropped``): no OUT transfer
  reaches the chip either.

Counters: ``corrupted_to_board``, ``corrupted_to_host`` (bytes), ``rx_dropped``,
``tx_dropped`` (bytes), ``stalls`` (stalls begun).
"""

import numpy as np

from contract.link_budget import BRIDGE_RX_BUFFER

__all__ = ["FaultyLine", "board_clock"]
#: Bytes asked of the board per read during a stall (all it has pending).
_DRAIN = 1 << 16


def board_clock(device):
    """A function giving ``device``'s board time, s: a :class:`sim.board.SimBoard` (its model's
    tick) or a :class:`sim.doubles.fake_board.FakeBoard` (its ``now``)."""
    if hasattr(device, "model"):
        return lambda: device.model.tick / device.model.clock_hz
    return lambda: device.now / device.clock_hz


class FaultyLine:
    """``device`` behind a faulty line and chip (see the module doc). ``clock``: board time, s
    (default :func:`board_clock` of ``device``)."""

    def __init__(self, device, *, byte_error_rate=0.0, seed=0, stall_at=None, stall_time=1.0,
                 rx_buffer=BRIDGE_RX_BUFFER["ft231x"], clock=None):
        if not 0.0 <= byte_error_rate <= 1.0:
            raise ValueError(f"byte_error_rate {byte_error_rate} is not a probability")
        self.device = device
        self.byte_error_rate = byte_error_rate
        self.rng = np.random.default_rng(seed)
        self.stall_at, self.stall_time = stall_at, stall_time
        self.rx_buffer = rx_buffer
        self.clock = clock or board_clock(device)
        self.held = bytearray()            # the chip's receive buffer during and after a stall
        self.corrupted_to_board = self.corrupted_to_host = 0
        self.rx_dropped = self.tx_dropped = 0
        self.stalls = 0
        self._stalled = False

    def __getattr__(self, name):           # model, pending, set_inputs, ... of the board
        try:
            device = self.__dict__["device"]
        except KeyError:
            raise AttributeError(name) from None
        return getattr(device, name)

    def _corrupt(self, data):
        """``data`` with each byte corrupted with the error rate; (bytes, count)."""
        if not data or self.byte_error_rate == 0.0:
            return bytes(data), 0
        hit = self.rng.random(len(data)) < self.byte_error_rate
        n = int(np.count_nonzero(hit))
        if not n:
            return bytes(data), 0
        out = np.frombuffer(bytes(data), dtype=np.uint8).copy()
        out[hit] ^= self.rng.integers(1, 256, n, dtype=np.uint8)
        return out.tobytes(), n

    def stalled(self):
        """True while the stall lasts (board time); starts and ends it."""
        if self.stall_at is None:
            return False
        now = self.clock()
        inside = self.stall_at <= now < self.stall_at + self.stall_time
        if inside and not self._stalled:
            self.stalls += 1
        self._stalled = inside
        return inside

    # --- byte device -----------------------------------------------------------------------

    def write(self, data):
        """Host-to-board bytes: lost in a stall, else through the line's errors."""
        if self.stalled():
            self.tx_dropped += len(data)
            return len(data)
        data, n = self._corrupt(data)
        self.corrupted_to_board += n
        self.device.write(data)
        return len(data)

    def read(self, size):
        """Board-to-host bytes (at most ``size``): none in a stall (the board runs on, into the
        chip's buffer); the buffered bytes first after it."""
        if self.stalled():
            data, n = self._corrupt(self.device.read(_DRAIN))
            self.corrupted_to_host += n
            room = max(0, self.rx_buffer - len(self.held))
            self.rx_dropped += max(0, len(data) - room)
            self.held += data[:room]
            return b""
        if self.held:
            out = bytes(self.held[:size])
            del self.held[:size]
            return out
        data, n = self._corrupt(self.device.read(size))
        self.corrupted_to_host += n
        return data

    def close(self):
        self.device.close()
