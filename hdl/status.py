"""Status and configuration words built from the register bitfields of :mod:`contract.registers`,
so that the gateware places every field where the host and the twin unpack it."""

from amaranth import Cat, Const, Value

__all__ = ["status_word", "flag_word", "field_of"]


def _placed(parts):
    """Cat of ``(offset, width, value)`` parts: each value zero-extended to ``width`` bits at bit
    ``offset``, zeros in the gaps; the bits above the last part are left to the zero extension
    of the port it drives."""
    out, pos = [], 0
    for offset, width, value in sorted(parts, key=lambda part: part[0]):
        value = Value.cast(value)
        if offset < pos or len(value) > width:
            raise ValueError(f"a {len(value)}-bit value does not fit bits {offset}+{width}")
        if offset > pos:
            out.append(Const(0, offset - pos))
        out.append(value)
        if len(value) < width:
            out.append(Const(0, width - len(value)))
        pos = offset + width
    return Cat(*out)


def status_word(reg, **values):
    """The value of register ``reg`` (:class:`contract.registers.Register`) composed from one
    value per bitfield, named as its fields."""
    names = {f.name for f in reg.fields}
    if set(values) != names:
        raise ValueError(f"{reg.name} has fields {sorted(names)}, given {sorted(values)}")
    return _placed([(f.offset, f.width, values[f.name]) for f in reg.fields])


def flag_word(values):
    """A word of single-bit flags from ``{flag: value}`` (flags of an ``enum.IntFlag``)."""
    return _placed([(flag.bit_length() - 1, 1, value) for flag, value in values.items()])


def field_of(value, reg, name):
    """The bits of bitfield ``name`` of register ``reg`` in ``value``."""
    f = reg.field(name)
    return value[f.offset:f.offset + f.width]
