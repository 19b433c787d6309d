"""The register file, generated from the register map (:mod:`contract.registers`).

Each register becomes a port named after it in lower case: ``ro`` registers are inputs (status
from the gateware), ``rw`` registers outputs holding what the host wrote, ``cmd`` registers outputs
pulsing for one cycle per write. The link reaches them through a word bus. Registers named in
``external`` have no port: they are read from a memory outside (``ext_*``, one whole register
per read, the cycle after the request), e.g. the accumulator's sums in block RAM.
"""

from amaranth import Module, Signal, Cat, Const, Mux, Array
from amaranth.lib import wiring, memory
from amaranth.lib.wiring import In, Out

from contract.registers import REGISTERS, Access

__all__ = ["RegisterFile", "port_name", "READ_LATENCY", "COUNT_CYCLES_MAX", "count_spacing",
           "count_latency", "counter_strobes"]

#: Cycles from ``r_en`` to ``r_data``.
READ_LATENCY = 4
#: With ``counters``: the most cycles one increment takes (two reads, two writes: four cycles,
#: and up to two more for each bus operation in its way, of which there are at most two when
#: operations are seven cycles apart or more, as the link's are).
COUNT_CYCLES_MAX = 8


def count_spacing(strobes):
    """With ``counters`` of ``strobes`` strobes in all: the fewest cycles between two strobes of
    one for which none is lost, and the longest a read may wait to see an increment. The
    strobes are served in turn: a strobe waits for the increment in progress and for one of
    each other strobe (or a cycle to pass it by) before its own increment starts."""
    return COUNT_CYCLES_MAX * (strobes + 1)


def count_latency(strobes):
    """With ``counters`` of ``strobes`` strobes in all, the bus idle and nothing else counted:
    a read whose ``r_en`` comes this many cycles after a strobe or later sees its increment
    (the turn may have to pass the other strobes by, a cycle each, then the two reads and the
    low half's write)."""
    return strobes + 2


def counter_strobes(regs, counters):
    """The strobes of the counter registers ``counters`` (names in ``regs``), in the order of
    their ``<name>_inc`` bits and of their turns: ``(register name, field name)``, the field
    None for a register counted whole."""
    return tuple((name, field.name if field else None) for name in counters
                 for field in (regs[name].fields or (None,)))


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

    With ``rw_ram`` (the iCE40's: logic cells fewer, one block RAM more) the ``rw`` words are
    read back from a copy in a 16-bit memory instead of through the read multiplexer: a write
    puts its low half (masked to the register's width) in the copy in its cycle and its high
    half in the next, in which ``addr`` and ``w_data`` are to hold (hdl.link ``held_bus``); a
    read takes the low half in its second cycle and the high half in its third. A word not
    written since reset reads from the memory's second half, which holds the reset values and is
    never written (a flip-flop per word says which). The ``ro`` registers named in ``constants``
    (name: value; only with ``rw_ram``) have no port: their words are read from that half too
    (a wide one's first word still takes the shadow's ownership). The same words, cycle for
    cycle, provided reads are two cycles apart and writes too (the link's are nine and
    seven).

    Counters in the rw copy (only with ``rw_ram``; the iCE40's link counters)
    -------------------------------------------------------------------------
    The one-word ``ro`` registers named in ``counters`` have no value port but
    ``<name>_inc : In(n)``: one strobe per 16-bit field of the register (``n`` fields, each at
    bit 0 or 16), or one for the whole register (``n`` = 1, carrying from its low half into its
    high half). A cycle with a strobe high counts one, wrapping. A counter is kept in the rw
    copy (an entry per half) and incremented there by a read-modify-write (see
    :meth:`_count`) in the cycles the bus leaves the memory free: a read sees an increment
    within :func:`count_spacing` cycles (:func:`count_latency` while the bus is idle and
    nothing else is counted), whole (never one half old and one new). Until its first increment
    after reset a counter reads its reset value, 0 or ``counters_init[name]`` (from the memory's
    reset half). Besides the rw copy's rules above, bus operations are to be seven cycles apart
    or more and a read not within two cycles of a write (the link's: a command reads or
    writes), and two strobes of one bit :func:`count_spacing` cycles apart or more.
    """

    def __init__(self, *, regs=REGISTERS, external=(), rw_ram=False, constants=None,
                 counters=(), counters_init=None):
        self.regs = regs
        self.external = tuple(external)
        self.rw_ram = rw_ram
        self.constants = dict(constants or {})
        self.counters = tuple(counters)
        self.counters_init = dict(counters_init or {})
        if self.constants and not rw_ram:
            raise ValueError("constants are kept in the rw copy (rw_ram)")
        if self.counters and not rw_ram:
            raise ValueError("counters are kept in the rw copy (rw_ram)")
        for name in self.constants:
            if regs[name].access is not Access.RO or name in self.external:
                raise ValueError(f"constant register {name} is not ro or is external")
        for name in self.counters:
            reg = regs[name]
            if (reg.access is not Access.RO or reg.words != 1 or name in self.external
                    or name in self.constants):
                raise ValueError(f"counter register {name} is not a one-word ro register")
            if any(f.width != 16 or f.offset not in (0, 16) for f in reg.fields):
                raise ValueError(f"counter register {name}: fields are 16-bit halves")
        for name, value in self.counters_init.items():
            if name not in self.counters or not 0 <= value < 1 << regs[name].width:
                raise ValueError(f"counters_init: {name} = {value!r}")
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
            if reg.name in self.external or reg.name in self.constants:
                continue
            if reg.name in self.counters:
                members[f"{port_name(reg)}_inc"] = In(
                    sum(name == reg.name for name, _ in counter_strobes(regs, self.counters)))
            elif reg.access is Access.RO:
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
            if self.rw_ram and (reg.access is Access.RW or reg.name in self.constants
                                or reg.name in self.counters):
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
                    elif reg.name not in self.constants:
                        m.d.sync += shadow.eq(getattr(self, port_name(reg))[32:])
                if reg.name in self.constants:   # its words from the rw copy, always the same
                    continue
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
        r_next = Mux(sh_hit, shadow.word_select(sh_k, 32), Array(groups)[high])
        if self.rw_ram:                          # the rw copy's low half now, its high half next
            rw_half = self._rw_copy(m, r_en, raddr)
            r_next = r_next | rw_half
        m.d.sync += r_int.eq(r_next)
        if self.rw_ram:
            r_int = r_int | Cat(Const(0, 16), rw_half)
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

    def _rw_copy(self, m, r_en, raddr):
        """``rw_ram``: the copy of the ``rw`` words and the counters (see the class doc).
        ``r_en``, ``raddr``: the read request, registered. Returns the memory's read data: the
        low half of the word read in the cycle after ``r_en`` (with the groups, into
        ``r_int``), its high half in the next (into ``r_data``); 0 for a word not kept here."""
        rw_words = [(reg, k) for reg in self.regs if reg.access is Access.RW
                    for k in range(reg.words)]
        count_words = [(self.regs[name], 0) for name in self.counters]
        const_words = [(reg, k) for reg in self.regs if reg.name in self.constants
                       for k in range(reg.words)]
        # an entry: half | index << 1 | from_reset << 7. The written words (rw, then the
        # counters) have an entry per half in both halves of the memory, the reset half holding
        # their reset values; the constants are in the reset half only, after them.
        none = 63                                # the index of no word: a copy of 0s
        written_words = rw_words + count_words
        assert len(written_words) + len(const_words) < none
        init = [0] * 256
        for i, (reg, k) in enumerate(written_words + const_words):
            full = self.constants.get(reg.name, self.counters_init.get(reg.name, reg.reset))
            value = (full >> 32 * k) & ((1 << min(32, reg.width - 32 * k)) - 1)
            init[1 << 7 | i << 1], init[1 << 7 | i << 1 | 1] = value & 0xFFFF, value >> 16
        # named ``storage`` (hdl.toolchain ``YOSYS_AFTER_READ``): no entry is read in the cycle
        # it is written (reads and writes two cycles apart, and the counters' steps below)
        m.submodules.storage = mem = memory.Memory(shape=16, depth=256, init=init)
        wr, rd = mem.write_port(), mem.read_port()
        written = Signal(len(written_words))     # the word has been written since reset

        # host write: the low half now, the high half in the next cycle (any address: a word
        # not rw goes to index ``none`` of the written half, which is never read)
        w_idx, w_mask = Signal(6), Signal(32)
        m.d.comb += [w_idx.eq(none), w_mask.eq(0)]
        with m.Switch(self.addr):
            for i, (reg, k) in enumerate(rw_words):
                with m.Case(reg.address + k):
                    m.d.comb += [w_idx.eq(i), w_mask.eq((1 << min(32, reg.width - 32 * k)) - 1)]
        hi_pend = Signal()                       # addr and w_data still the write's
        m.d.sync += hi_pend.eq(self.w_en)
        with m.If(self.w_en):
            with m.Switch(self.addr):
                for i, (reg, k) in enumerate(rw_words):
                    with m.Case(reg.address + k):
                        m.d.sync += written[i].eq(1)
        masked = self.w_data & w_mask
        host_w = self.w_en | hi_pend

        # host read: the low half's address from the request, the high half's from its registers
        r_idx, r_reset = Signal(6), Signal()
        m.d.comb += [r_idx.eq(none), r_reset.eq(1)]
        with m.Switch(raddr):
            for i, (reg, k) in enumerate(written_words):
                with m.Case(reg.address + k):
                    m.d.comb += [r_idx.eq(i), r_reset.eq(~written[i])]
            for i, (reg, k) in enumerate(const_words, start=len(written_words)):
                with m.Case(reg.address + k):
                    m.d.comb += r_idx.eq(i)
        idx_r, reset_r, r_en_d = Signal(6), Signal(), Signal()
        m.d.sync += r_en_d.eq(r_en)
        with m.If(r_en):
            m.d.sync += [idx_r.eq(r_idx), reset_r.eq(r_reset)]

        # the counters' increments take the ports the host leaves free
        c_rd, c_raddr, c_wr, c_waddr, c_wdata = (Signal(), Signal(8), Signal(), Signal(8),
                                                 Signal(16))
        if self.counters:
            self._count(m, first=len(rw_words), written=written, rd=rd,
                        rd_free=~r_en & ~r_en_d, wr_free=~host_w, read_near=r_en | r_en_d,
                        out=(c_rd, c_raddr, c_wr, c_waddr, c_wdata))

        m.d.comb += [
            wr.en.eq(host_w | c_wr),
            wr.addr.eq(Mux(host_w, Cat(hi_pend, w_idx, 0), c_waddr)),
            wr.data.eq(Mux(host_w, Mux(hi_pend, masked[16:], masked[:16]), c_wdata)),
            rd.addr.eq(Mux(r_en, Cat(0, r_idx, r_reset),
                           Mux(c_rd, c_raddr, Cat(1, idx_r, reset_r)))),
        ]
        # (the groups and the shadow give 0 when a word kept here is read)
        return rd.data

    def _count(self, m, *, first, written, rd, rd_free, wr_free, read_near, out):
        """The counters' increments, one at a time, in four steps: read the low half and the
        high half (each in a cycle ``rd_free``, the host not reading), write them back
        incremented, the low half in a cycle ``wr_free`` and with no host read in its two
        cycles (``read_near``), the high half in the next cycle ``wr_free``. A host read (low
        half in cycle ``t + 1``, high half in ``t + 2`` of its ``r_en`` ``t``) is then never
        of an entry written in its cycle, and sees both halves old or both new: the high half
        follows the low half in the next cycle unless a host write is in the way, and no read
        is near a write. A word not incremented since reset is read from the reset half.
        ``first``: the index of the first counter's word; ``out``: the steps' read strobe and
        address, write strobe, address and data."""
        c_rd, c_raddr, c_wr, c_waddr, c_wdata = out
        # a job per strobe: (word, increments the low half, the high half, carries, strobe);
        # each strobe sets its job pending, and the jobs are looked at in turn
        jobs, bit = [], {}
        for name, field in counter_strobes(self.regs, self.counters):
            reg = self.regs[name]
            strobe = getattr(self, f"{port_name(reg)}_inc")[bit.setdefault(name, 0)]
            bit[name] += 1
            j = self.counters.index(name)
            if field is None:
                jobs.append((j, True, False, reg.width > 16, strobe))
            else:
                offset = reg.field(field).offset
                jobs.append((j, offset == 0, offset == 16, False, strobe))
        pending = Signal(len(jobs))
        job = Signal(range(len(jobs)))           # the job done or looked at: all in turn
        word, inc_lo, inc_hi, carries = Signal(6), Signal(), Signal(), Signal()
        with m.Switch(job):
            for i, (j, lo, hi, carry, _) in enumerate(jobs):
                with m.Case(i):
                    m.d.comb += [word.eq(first + j), inc_lo.eq(lo), inc_hi.eq(hi),
                                 carries.eq(carry)]
        next_job = Mux(job == len(jobs) - 1, 0, job + 1)
        from_reset = Signal()                    # the job's word reads its reset value
        start = Signal()
        m.d.sync += pending.eq((pending & ~Mux(start, Const(1, len(jobs)) << job, 0))
                               | Cat(strobe for *_, strobe in jobs))

        lo, hi, carry = Signal(16), Signal(16), Signal()
        lo_back, hi_back = Signal(), Signal()    # the half read in the last cycle is on rd.data
        m.d.sync += [lo_back.eq(0), hi_back.eq(0)]
        with m.If(lo_back):
            m.d.sync += Cat(lo, carry).eq(rd.data + inc_lo)
        with m.If(hi_back):
            m.d.sync += hi.eq(rd.data + (inc_hi | (carry & carries)))
        with m.FSM(name="count"):
            with m.State("READ_LO"):
                with m.If(~pending.bit_select(job, 1)):
                    m.d.sync += job.eq(next_job)
                with m.Elif(rd_free):
                    m.d.comb += [start.eq(1), c_rd.eq(1),
                                 c_raddr.eq(Cat(0, word, ~written.bit_select(word, 1)))]
                    m.d.sync += [lo_back.eq(1), from_reset.eq(~written.bit_select(word, 1))]
                    m.next = "READ_HI"
            with m.State("READ_HI"):
                with m.If(rd_free):
                    m.d.comb += [c_rd.eq(1), c_raddr.eq(Cat(1, word, from_reset))]
                    m.d.sync += hi_back.eq(1)
                    m.next = "WRITE_LO"
            with m.State("WRITE_LO"):
                with m.If(wr_free & ~read_near):
                    m.d.comb += [c_wr.eq(1), c_waddr.eq(Cat(0, word, 0)), c_wdata.eq(lo)]
                    m.d.sync += written.bit_select(word, 1).eq(1)
                    m.next = "WRITE_HI"
            with m.State("WRITE_HI"):
                with m.If(wr_free):
                    m.d.comb += [c_wr.eq(1), c_waddr.eq(Cat(1, word, 0)), c_wdata.eq(hi)]
                    m.d.sync += job.eq(next_job)
                    m.next = "READ_LO"
