"""The register file, generated from the register map (:mod:`contract.registers`).

Each register becomes a port named after it in lower case: ``ro`` registers are inputs (status
from the gateware), ``rw`` registers outputs holding what the host wrote, ``cmd`` registers outputs
pulsing for one cycle per write. The link reaches them through a word bus. Registers named in
``external`` have no port: they are read from a memory outside (``ext_*``, one whole register
per read, the cycle after the request), e.g. the accumulator's sums in block RAM.
"""

from amaranth import Module, Signal, Cat, Mux, Array
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from contract.registers import REGISTERS, Access

__all__ = ["RegisterFile", "port_name", "READ_LATENCY"]

#: Cycles from ``r_en`` to ``r_data``.
READ_LATENCY = 4


def port_name(reg):
    """The register file's port for register ``reg``."""
    return reg.name.lower()


class RegisterFile(wiring.Component):
    """Registers of ``regs`` on a 32-bit word bus.

    Bus ports
    ---------
    addr : In(range(regs.size))
        Word address.
    r_en : In(1)
        Read strobe: ``r_data`` holds the word four cycles later (:data:`READ_LATENCY`). Reading the first word of a wide
        ``ro`` register latches its other words in the (single, shared) shadow, which later reads
        of that register return until the first word of another wide register is read.
    r_data : Out(32)
        Read data, :data:`READ_LATENCY` cycles after ``r_en``.
    w_en, w_data : In(1), In(32)
        Write strobe and data: ``rw`` words take the data (bits beyond the width are dropped),
        ``cmd`` registers pulse the written bits in the next cycle, ``ro`` words ignore it.

    External read (only with ``external``, a tuple of ``ro`` register names)
    ------------------------------------------------------------------------
    ext_r_en, ext_r_sel : Out(1), Out(range(len(external)))
        A word of ``external[ext_r_sel]`` is read (registered: two cycles after ``r_en``).
    ext_r_data : In(32 * words)
        That register's whole value, the cycle after ``ext_r_en``. The shadow takes its other
        words then, so a later word of it is to be read at least two cycles after the first
        (the link reads one word in nine cycles).
    """

    def __init__(self, *, regs=REGISTERS, external=()):
        self.regs = regs
        self.external = tuple(external)
        for name in self.external:
            if regs[name].access is not Access.RO:
                raise ValueError(f"external register {name} is not ro")
        members = {
            "addr": In(range(regs.size)), "r_en": In(1), "r_data": Out(32),
            "w_en": In(1), "w_data": In(32),
        }
        if self.external:
            members.update({
                "ext_r_en": Out(1), "ext_r_sel": Out(range(len(self.external))),
                "ext_r_data": In(32 * max(regs[name].words for name in self.external)),
            })
        for reg in regs:
            if reg.name in self.external:
                continue
            if reg.access is Access.RO:
                members[port_name(reg)] = In(reg.width)
            elif reg.access is Access.RW:
                members[port_name(reg)] = Out(reg.width, init=reg.reset)
            else:
                members[port_name(reg)] = Out(reg.width)
        super().__init__(members)

    def elaborate(self, platform):
        m = Module()
        for reg in self.regs:
            if reg.access is Access.CMD:
                m.d.sync += getattr(self, port_name(reg)).eq(0)

        # One shadow for all wide ro registers: reading the first word of one latches its other
        # words and makes it the shadow's owner; reading a later word of the owner returns the
        # shadow, of any other register the live value. Whether a read is the shadow's is
        # decided with the address and picked after the group multiplexers.
        wide = [reg for reg in self.regs if reg.access is Access.RO and reg.words > 1]
        shadow_words = max((reg.words - 1 for reg in wide), default=1)
        shadow = Signal(32 * shadow_words)
        owner = Signal(range(len(wide) + 1), init=len(wide))
        ext = [self.regs[name] for name in self.external]

        # Reads in two stages after the request register: a 16-word group's mux, then the group.
        words = {}
        for reg in self.regs:
            if reg.access is Access.CMD or reg in ext:
                continue
            port = getattr(self, port_name(reg))
            padded = Cat(port, Signal(reg.words * 32 - reg.width))
            for k in range(reg.words):
                words[reg.address + k] = padded[32 * k:32 * (k + 1)]
        n_groups = (self.regs.size + 15) // 16
        groups = [Signal(32, name=f"group{g}") for g in range(n_groups)]
        high = Signal(range(n_groups))
        sh_hit = Signal()                       # the word read is the shadow's word sh_k
        sh_k = Signal(range(shadow_words))
        ext_req = Signal()                      # read word ext_k of external[ext_sel]
        ext_sel = Signal(range(max(len(ext), 1)))
        ext_k = Signal(range(max((reg.words for reg in ext), default=1)))
        ext_first = Signal()                    # ... its first word: latch the others
        # The read request passes a register first (its decode then starts from flip-flops).
        r_en, raddr = Signal(), Signal.like(self.addr)
        m.d.sync += [r_en.eq(self.r_en), raddr.eq(self.addr)]
        with m.If(r_en):
            m.d.sync += [high.eq(raddr[4:]), sh_hit.eq(0), ext_req.eq(0), ext_first.eq(0)]
            for g, group in enumerate(groups):
                with m.Switch(raddr[:4]):
                    for i in range(16):
                        if 16 * g + i in words:
                            with m.Case(i):
                                m.d.sync += group.eq(words[16 * g + i])
                    with m.Default():
                        m.d.sync += group.eq(0)
            for index, reg in enumerate(wide):
                with m.If(raddr == reg.address):
                    m.d.sync += owner.eq(index)
                    if reg in ext:
                        m.d.sync += ext_first.eq(1)
                    else:
                        m.d.sync += shadow.eq(getattr(self, port_name(reg))[32:])
                for k in range(1, reg.words):
                    with m.If((raddr == reg.address + k) & (owner == index)):
                        m.d.sync += [sh_hit.eq(1), sh_k.eq(k - 1)]
            for index, reg in enumerate(ext):
                owner_index = wide.index(reg)
                for k in range(reg.words):
                    with m.If((raddr == reg.address + k)
                              & ((k == 0) | (owner != owner_index))):
                        m.d.sync += [ext_req.eq(1), ext_sel.eq(index), ext_k.eq(k)]
        with m.Elif(ext_req):
            m.d.sync += [ext_req.eq(0), ext_first.eq(0)]
        # stage 2: internal words (and the shadow's), and the external read
        r_int = Signal(32)
        m.d.sync += r_int.eq(Mux(sh_hit, shadow.word_select(sh_k, 32), Array(groups)[high]))
        if ext:
            ext_words = max(reg.words for reg in ext)
            ext_hit, ext_first2 = Signal(ext_words), Signal()      # ext_hit: one-hot word read
            m.d.comb += [self.ext_r_en.eq(ext_req), self.ext_r_sel.eq(ext_sel)]
            m.d.sync += [ext_hit.eq(Mux(ext_req, 1 << ext_k, 0)),
                         ext_first2.eq(ext_req & ext_first)]
            # stage 3: the external register's word; its other words into the shadow (unless
            # the first word of an internal wide register is read now: the later read wins)
            with m.If(ext_first2 & ~(r_en & Cat(raddr == reg.address
                                                     for reg in wide if reg not in ext).any())):
                m.d.sync += shadow.eq(self.ext_r_data[32:32 * (1 + shadow_words)])
            # (r_int is 0 when an external word is read: its group holds 0 for it, no shadow hit)
            r_ext = [self.ext_r_data.word_select(k, 32) & ext_hit[k].replicate(32)
                     for k in range(ext_words)]
            r_data = r_int
            for word in r_ext:
                r_data = r_data | word
            m.d.sync += self.r_data.eq(r_data)
        else:
            m.d.sync += self.r_data.eq(r_int)

        with m.If(self.w_en):
            with m.Switch(self.addr):
                for reg in self.regs:
                    if reg.access is Access.RO:
                        continue
                    port = getattr(self, port_name(reg))
                    for k in range(reg.words):
                        lo, hi = 32 * k, min(32 * (k + 1), reg.width)
                        with m.Case(reg.address + k):
                            m.d.sync += port[lo:hi].eq(self.w_data[:hi - lo])
        return m
