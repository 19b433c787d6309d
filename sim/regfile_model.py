"""Model of the register file (:class:`hdl.regfile.RegisterFile`) with the gateware's semantics:
``rw`` values masked to their width, ``cmd`` writes delivered as pulses, ``ro`` values from a
callback, the one shadow shared by the wide ``ro`` registers latched when a first word is read."""

from contract.registers import REGISTERS, Access

__all__ = ["RegisterFileModel"]


class RegisterFileModel:
    """``read_status(reg)`` gives the current value of a ``ro`` register; ``on_command(reg,
    bits)`` receives each write to a ``cmd`` register; ``on_write(reg)`` is told of rw changes."""

    def __init__(self, read_status, on_command=None, on_write=None, *, regs=REGISTERS):
        self.regs = regs
        self.read_status = read_status
        self.on_command = on_command or (lambda reg, bits: None)
        self.on_write = on_write or (lambda reg: None)
        self.values = {r.name: r.reset for r in regs if r.access is Access.RW}
        self.shadow = 0
        self.owner = None       # the wide ro register whose upper words the shadow holds

    def __getitem__(self, name):
        return self.values[name]

    def __setitem__(self, name, value):
        reg = self.regs[name]
        self.values[name] = value & ((1 << reg.width) - 1)

    def read_word(self, address):
        found = self.regs.at(address)
        if found is None:
            return 0
        reg, k = found
        if reg.access is Access.CMD:
            return 0
        if reg.access is Access.RW:
            return (self.values[reg.name] >> (32 * k)) & 0xFFFF_FFFF
        value = self.read_status(reg) & ((1 << reg.width) - 1)
        if reg.words == 1:
            return value
        if k == 0:
            self.shadow, self.owner = value >> 32, reg.name
            return value & 0xFFFF_FFFF
        if self.owner == reg.name:
            return (self.shadow >> (32 * (k - 1))) & 0xFFFF_FFFF
        return (value >> (32 * k)) & 0xFFFF_FFFF

    def write_word(self, address, word):
        found = self.regs.at(address)
        if found is None:
            return
        reg, k = found
        word &= 0xFFFF_FFFF
        if reg.access is Access.RO:
            return
        if reg.access is Access.CMD:
            self.on_command(reg, word & ((1 << reg.width) - 1))
            return
        lo = 32 * k
        width = min(32, reg.width - lo)
        mask = ((1 << width) - 1) << lo
        self.values[reg.name] = (self.values[reg.name] & ~mask) | ((word << lo) & mask)
        self.on_write(reg)
