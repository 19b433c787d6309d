"""Raw record dump: each record as its bytes, for the temporary bring-up link.

This is not the board's protocol: no framing, no registers. A later issue replaces it with the
framed protocol; until then a host finds record boundaries by the byte count alone (reset the
board, then every :data:`~contract.record.RECORD_BYTES` bytes are one record).
"""

from amaranth import Module, Signal, Mux
from amaranth.lib import wiring, stream
from amaranth.lib.wiring import In, Out

from contract.record import RECORD_BYTES
from .record import RECORD_LAYOUT

__all__ = ["RecordDump"]


class RecordDump(wiring.Component):
    """Serialises each record into its :data:`~contract.record.RECORD_BYTES` (48) bytes,
    little-endian.

    Byte 0 is bits 0..7 of the record layout, byte 1 bits 8..15, and so on: the same byte order
    :func:`contract.record.encode_record` produces. A record is consumed from ``records`` in the
    cycle after its last byte (from a register, so that the consumer's ready does not reach the
    FIFO's read logic); its payload is read in place (a stream holds its payload while
    ``valid`` and not ``ready``), so there is no record-wide buffer, only a 48:1 byte mux and
    a one-byte output register. Throughput is one byte per cycle when ``bytes`` is always ready.

    Ports
    -----
    records : In(stream.Signature(RECORD_LAYOUT))
        Records, oldest first.
    bytes : Out(stream.Signature(8))
        The records' bytes.
    """
    records: In(stream.Signature(RECORD_LAYOUT))
    bytes: Out(stream.Signature(8))

    def elaborate(self, platform):
        m = Module()

        index = Signal(range(RECORD_BYTES))  # next byte of the current record to pick
        last = index == RECORD_BYTES - 1

        # One output register (a pipe stage) between the 48:1 byte mux and ``bytes``, so that the
        # mux is not in series with the consumer's ready.
        load = Signal()
        popping = Signal()                   # the record whose last byte was loaded
        m.d.sync += popping.eq(load & last)
        m.d.comb += [
            load.eq(self.records.valid & ~popping & (~self.bytes.valid | self.bytes.ready)),
            self.records.ready.eq(popping),
        ]
        with m.If(load):
            m.d.sync += [
                self.bytes.payload.eq(self.records.payload.as_value().word_select(index, 8)),
                self.bytes.valid.eq(1),
                index.eq(Mux(last, 0, index + 1)),
            ]
        with m.Elif(self.bytes.ready):
            m.d.sync += self.bytes.valid.eq(0)
        return m
