"""The link's byte budget: the most the board can send against what the UART, the record FIFO and
the USB bridge's receive buffer can carry (``docs/protocol.md``, "Flow control").

There is no hardware flow control: the board's UART sends whenever it has a byte, and the USB
bridge keeps what the host has not read yet in its receive buffer, dropping the rest when it is
full. So the budget must hold at the worst case the settings allow: the record rate (one record
per crossing of the bias-table mark) at the fastest table and the shortest half cycle, each frame
with every content byte escaped.
"""

import math
from dataclasses import dataclass

from .protocol import MIN_CONTENT
from .record import RECORD_BYTES

__all__ = ["frame_wire_bytes", "RECORD_WIRE_MAX", "FAULT_WIRE_MAX", "record_rate_max",
           "uart_bytes_per_s", "LinkBudget", "link_budget", "BRIDGE_RX_BUFFER"]

#: Receive buffer (UART to USB) of the boards' bridges, bytes (datasheets): ULX3S FT231X,
#: iCE40HX8K-B-EVN FT2232H (per channel).
BRIDGE_RX_BUFFER = {"ft231x": 512, "ft2232h": 4096}


def frame_wire_bytes(body_bytes):
    """Most wire bytes of a frame with a ``body_bytes`` body: every content byte escaped (two
    bytes), and its opening and closing flags."""
    return 2 * (MIN_CONTENT + body_bytes) + 2


#: Most wire bytes of a RECORD frame (48-byte body) and of a FAULT frame (4-byte body).
RECORD_WIRE_MAX = frame_wire_bytes(RECORD_BYTES)
FAULT_WIRE_MAX = frame_wire_bytes(4)


def record_rate_max(*, table_rate, turns, accel):
    """Most records per second: per bias cycle ``2 * (turns + 1)`` mark crossings (``turns``
    revolutions each way and the crossing back after each reversal) in ``2 * turns`` revolutions
    at ``table_rate`` (rad/s) and two reversals of ``2 * table_rate / accel`` s each (``accel``
    rad/s^2)."""
    revolution = 2 * math.pi / table_rate
    cycle = 2 * turns * revolution + 2 * (2 * table_rate / accel)
    return 2 * (turns + 1) / cycle


def uart_bytes_per_s(baud):
    """Bytes per second of an 8N1 UART at ``baud`` bit/s (10 bits a byte)."""
    return baud / 10


@dataclass(frozen=True)
class LinkBudget:
    """The worst case of :func:`link_budget`: rates in records/s and bytes/s, times in s."""
    records_per_s: float        #: most records per second
    bytes_per_s: float          #: their wire bytes per second, every byte escaped
    uart_bytes_per_s: float     #: what the UART carries
    uart_margin: float          #: uart_bytes_per_s / bytes_per_s
    bridge_hold_s: dict         #: per bridge: how long its receive buffer holds the stream

    def bridge_holds(self, bridge, stall):
        """True if ``bridge``'s receive buffer holds ``stall`` s of the worst-case stream."""
        return self.bridge_hold_s[bridge] >= stall


def link_budget(*, table_rate, turns, accel, baud):
    """The worst-case :class:`LinkBudget` at ``table_rate`` (rad/s), ``turns`` per direction,
    reversal ``accel`` (rad/s^2) and ``baud`` (bit/s)."""
    rate = record_rate_max(table_rate=table_rate, turns=turns, accel=accel)
    load = rate * RECORD_WIRE_MAX
    uart = uart_bytes_per_s(baud)
    return LinkBudget(records_per_s=rate, bytes_per_s=load, uart_bytes_per_s=uart,
                      uart_margin=uart / load,
                      bridge_hold_s={k: v / load for k, v in BRIDGE_RX_BUFFER.items()})
