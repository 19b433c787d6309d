"""The revolution record as Amaranth layouts: :data:`RECORD_LAYOUT`, the struct the gateware
latches, built from the fields of :mod:`contract.record` (the single definition of the record,
with the codecs the host and the twin use)."""

from amaranth import unsigned, signed
from amaranth.lib import data

from contract.record import FLAG_FIELDS, RECORD_FIELDS, RECORD_BYTES

__all__ = ["FLAGS_LAYOUT", "RECORD_LAYOUT"]


def _shape(field):
    return signed(field.width) if field.signed else unsigned(field.width)


FLAGS_LAYOUT = data.StructLayout({f.name: _shape(f) for f in FLAG_FIELDS})
RECORD_LAYOUT = data.StructLayout({f.name: (FLAGS_LAYOUT if f.name == "flags" else _shape(f))
                                   for f in RECORD_FIELDS})
assert RECORD_LAYOUT.size == 8 * RECORD_BYTES
