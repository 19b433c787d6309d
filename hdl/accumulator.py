"""Moving-average accumulator: the exact sums of eqs. 9-11 for one dwell, computed as the records
arrive.

Sample ``i = 1..N`` of a dwell spans marks ``i - 1`` and ``i`` (mark 0 is the first record after
``start``). Its input-part increment, in RLG counts times ``2**FRAC_BITS``, and its duration in
ticks are::

    A_i = wrap32(rlg_mark_i - rlg_mark_{i-1}) * 2**FRAC_BITS - s_i * k_fixed
    d_i = (t_mark_i - t_mark_{i-1}) mod 2**64

with ``s_i = sign(bias_delta_i)`` (+1, 0, -1) and ``k_fixed`` the RLG counts per bias-table
revolution, fixed point with ``FRAC_BITS`` fractional bits. With the cumulative sums
``C_k = A_1 + ... + A_k`` (``C_0 = 0``) and ``L = N - M + 1``, the sum of eq. 10's M windows is::

    sum_{j=1..M} (A_j + ... + A_{j+L-1}) = sum_{k=L..N} C_k - sum_{k=0..M-1} C_k
                                         =        end_a       -      start_a

and likewise for the durations. The host divides: the ordinary average (eq. 9) is
``sum_a / 2**FRAC_BITS / sum_d`` counts per tick, the moving average (eq. 11) is
``(end_a - start_a) / 2**FRAC_BITS / (end_d - start_d)`` counts per tick.

Widths (exact, no overflow for N <= N_MAX = 511, 32-bit counts, 48-bit k_fixed, 64-bit ticks:
:mod:`hdl.accumulator_widths`): A signed(49), C and ``sum_a`` signed(58), D and ``sum_d``
unsigned(73), ``start_a``/``end_a`` signed(66), ``start_d``/``end_d`` unsigned(81). The bound of
the window sums is ``N(N+1)/2`` times the largest ``|A|`` (or ``d``), since ``|C_k| <= k max|A|``.
The six sums are kept 96 bits wide (sign-extended), as the ACC_* registers show them. The
interface constants (FRAC_BITS, N_MAX, SUM_NAMES, LATENCY, the flag names, ...) are
:mod:`contract.accumulator`'s.

Implementation: the sums live in one 96-bit-wide memory (block RAM) of 8 words, one word per
sum (:data:`SUM_NAMES` order) and one for the previous mark (``~t_mark``, ``~rlg_mark``). A
sequencer works one sample at a time over a single 96-bit adder, in steps of three cycles each
(read the word, and pick the adder's operand into a register; add, into a result register;
write the result, so the adder has a whole cycle from flip-flops to flip-flops and nothing
follows it; with ``registered_operand`` the add cycle registers the carry-select lanes' sums and
the write cycle selects them): the previous mark
(``d`` and the RLG difference), ``D``, ``start_d``, ``end_d``, then
``C`` (two steps: the RLG term, the table's ``k`` term), ``start_a`` and ``end_a``; steps a
sample does not need are skipped. Samples arrive about every 2 s, so the unit needs no more than
one sample in :data:`LATENCY` cycles: one waits in an entry buffer while the previous one is
worked on; a third that arrives while both are taken is dropped and sets ``overrun``.

The sums are read through ``r_en``/``r_sel``/``r_data`` (96 bits, the cycle after ``r_en``).
How depends on ``registered_operand``:

* ``False`` (the iCE40's; one block RAM, no room for a second copy): the host shares the memory's
  read port and has priority over the sequencer: a read in a step's read cycle delays the
  sequencer by a cycle, and so does a read of the word about to be written in its write cycle
  (the write waits, so a read never sees a half-written word); a read in the add cycle costs
  nothing. A sum still cleared by ``start`` is read from a word that is never written (0). The
  c steps' operand is one register, ``diff * 2**16`` from the prev step, then the k term (``~k``
  or ``k``, set in the c_rlg step's write), in place of a register of the difference and a k
  multiplexer on the adder's operand. Same sums, flags and cycles as with ``True`` without reads.
* ``True`` (the ECP5's, for 100 MHz and more; LUT RAM with asynchronous reads): the host has a
  read port of its own (Yosys gives it its own copy of the LUT RAM) and its own 96-bit read
  register, so reads never delay the sequencer and :data:`LATENCY` is exact. A read of a word in
  the cycle it is written returns the old word, whole (the write is one 96-bit write, seen from the
  next cycle on). The sequencer's read address is a register of its own, written with the step,
  and the zero mask of a word still cleared by ``start`` is decided from registers, so the
  memory's read path is flip-flop -> LUT RAM -> operand register.
"""

from amaranth import Module, Signal, Cat, Const, Mux, signed
from amaranth.lib import data, wiring, memory
from amaranth.lib.wiring import In, Out

from contract.accumulator import (FRAC_BITS, N_WIDTH, K_WIDTH, SUM_NAMES, SUM_WIDTH, LATENCY,
                                  RECORD_FLAG_NAMES, ACC_FLAG_NAMES)
from contract.params import TIMEBASE_WIDTH, COUNT_WIDTH, PHASE_WIDTH
from .record import RECORD_LAYOUT
from .carry_select import two_cycle_carry_select, one_cycle_split_carry
from .accumulator_widths import WIDTHS

__all__ = ["MovingAverageAccumulator", "ACC_FLAGS_LAYOUT", "WIDTHS"]

#: The memory's word never written (always 0): read instead of a sum still cleared by ``start``
#: (``registered_operand=False``).
_ZERO_ADDR = 7
#: Steps of the sequencer, in order (see the module doc).
_STEPS = ("prev", "d", "start_d", "end_d", "c_rlg", "c_k", "start_a", "end_a")
# the contract's LATENCY: the entry buffer, then a read, an add and a write cycle per step
assert LATENCY == 1 + 3 * len(_STEPS)

#: ``flags``: one bit per name of :data:`contract.accumulator.ACC_FLAG_NAMES`.
ACC_FLAGS_LAYOUT = data.StructLayout({name: 1 for name in ACC_FLAG_NAMES})


class MovingAverageAccumulator(wiring.Component):
    """Per-dwell sums of the ordinary and the moving average (eqs. 9-11), exact integers.

    Ports
    -----
    start : In(1)
        Strobe: a new dwell begins. Clears every sum and every sample waiting or being worked
        on, and samples ``n``, ``m``, ``k_fixed`` and ``bias_cpr``. A record strobed in the same
        cycle is dropped; the next one is mark 0.
    n : In(9)
        Samples per dwell N, 1..511 (samples; N + 1 marks).
    m : In(9)
        Window count M of eq. 10, 1..N.
    k_fixed : In(signed(48))
        RLG counts per bias-table revolution, times 2**16.
    bias_cpr : In(24)
        Bias-encoder counts per revolution: a sample's ``bias_delta`` must be 0 or +/- this.
    sample_valid : In(1)
        Strobe: ``record`` holds a record (one per mark crossing). Records after the N-th
        sample are ignored until the next ``start``. At most two can wait (see ``overrun``).
    record : In(RECORD_LAYOUT)
        The record (``t_mark`` ticks, ``rlg_mark`` and ``bias_delta`` counts, flags).
    r_en, r_sel : In(1), In(3)
        Read strobe and the sum to read (index into :data:`SUM_NAMES`, 0..5).
    r_data : Out(96)
        The sum ``r_sel`` named in the previous cycle's ``r_en``, sign-extended to 96 bits:
        ``sum_a`` = C_count = A_1 + ... + A_count (RLG counts x 2**16, eq. 9's numerator),
        ``sum_d`` = D_count (ticks), ``start_a``/``end_a`` = sum_{k=0..M-1} C_k and
        sum_{k=L..N} C_k, ``start_d``/``end_d`` the same sums of D_k. Holds until the next read.
    busy : Out(1)
        A dwell is running: from the cycle after ``start`` until ``done``.
    done : Out(1)
        Sticky until the next ``start``: all N samples are in the sums, or the parameters were
        out of range.
    count : Out(9)
        Samples in the sums so far (samples).
    flags : Out(ACC_FLAGS_LAYOUT)
        Sticky over the dwell, see :data:`ACC_FLAG_NAMES`.

    While a sample is being worked on the sums may disagree with each other (some include it,
    some not yet); all of them, ``count`` and ``flags`` are consistent from LATENCY cycles after
    the latest strobe (with ``registered_operand=False`` plus one per read in between), in
    particular whenever ``done`` is high.
    """

    def __init__(self, *, registered_operand=True):
        #: For fast clocks (the ECP5): add in three 32-bit lanes with carry
        #: select over two cycles (the add cycle registers lane 0 with its carry out and lanes 1
        #: and 2 without and with a carry-in, 166 flip-flops; the write cycle picks each lane by
        #: the carry below it, a few LUT levels before the memory's write data, ``res_r`` and
        #: ``diff_r``), and read the memory asynchronously (LUT RAM; a block RAM would
        #: need its own output register) through two ports: the sequencer's, addressed by a
        #: register written with the step, into the operand register in every cycle, which a
        #: synchronous reset decided from registers clears for a word still cleared by
        #: ``start``; and the host's, into a 96-bit read register of its own (a second copy of
        #: the LUT RAM), so host reads never stall the sequencer (see the module doc). Same
        #: sums and flags; sample timing as without reads. ``False`` (the iCE40): one
        #: synchronous read port (block RAM) shared with the host, which has priority.
        self.registered_operand = registered_operand
        super().__init__({
            "start": In(1), "n": In(N_WIDTH), "m": In(N_WIDTH),
            "k_fixed": In(signed(K_WIDTH)), "bias_cpr": In(PHASE_WIDTH),
            "sample_valid": In(1), "record": In(RECORD_LAYOUT),
            "r_en": In(1), "r_sel": In(range(len(SUM_NAMES))), "r_data": Out(SUM_WIDTH),
            "busy": Out(1), "done": Out(1), "count": Out(N_WIDTH),
            "flags": Out(ACC_FLAGS_LAYOUT),
        })

    def elaborate(self, platform):
        m = Module()
        W = SUM_WIDTH
        fast = self.registered_operand
        rec = self.record
        nflags = len(ACC_FLAG_NAMES)
        bit = {name: i for i, name in enumerate(ACC_FLAG_NAMES)}
        addr_of = {name: i for i, name in enumerate(SUM_NAMES)}
        prev_addr = len(SUM_NAMES)
        assert _ZERO_ADDR not in (*addr_of.values(), prev_addr)
        step_addr = {"prev": prev_addr, "d": addr_of["sum_d"], "start_d": addr_of["start_d"],
                     "end_d": addr_of["end_d"], "c_rlg": addr_of["sum_a"], "c_k": addr_of["sum_a"],
                     "start_a": addr_of["start_a"], "end_a": addr_of["end_a"]}
        S = {name: i for i, name in enumerate(_STEPS)}

        # --- dwell configuration, sampled at start ---
        n_r = Signal(N_WIDTH)
        m_r = Signal(N_WIDTH)
        lm1_r = Signal(N_WIDTH)                            # L - 1 = N - M
        k_r = Signal(signed(K_WIDTH))
        cpr_r = Signal(PHASE_WIDTH)
        n_minus_m = Signal(N_WIDTH + 1)                    # N - M, its top bit: M > N
        m.d.comb += n_minus_m.eq(self.n - self.m)
        params_ok = (self.m != 0) & ~n_minus_m[-1]         # 1 <= M <= N, so N >= 1 too

        # --- entry: which mark this is, into the entry buffer ---
        active = Signal()           # samples still wanted
        have_prev = Signal()        # mark 0 seen
        taken = Signal(N_WIDTH)     # samples accepted
        prev_moving = Signal()      # plat_moving of the previous accepted mark (mark 0 sets it)
        accept = self.sample_valid & active
        k_idx = Signal(N_WIDTH)
        m.d.comb += k_idx.eq(taken + 1)
        # k < M and k >= L by equalities on the way (k counts up by one from 1): start_open is
        # k - 1 < M, end_seen k - 1 >= L
        start_open = Signal()
        end_seen = Signal()
        in_start_now = start_open & (k_idx != m_r)
        in_end_now = end_seen | (taken == lm1_r)

        e_full = Signal()                       # a record waits
        e_first = Signal()                      # it is mark 0 (no sample, only the previous mark)
        e_t = Signal(TIMEBASE_WIDTH)
        e_rlg = Signal(COUNT_WIDTH)
        e_pos = Signal()                        # bias_delta > 0: the k term is -k
        e_neg = Signal()                        # bias_delta < 0: +k
        e_fl = Signal(nflags)
        e_ctl = Signal(3)                       # in the start sums, in the end sums, last sample
        rec_flags = Cat(*(getattr(rec.flags, name) for name in RECORD_FLAG_NAMES))
        moving_mask = 1 << bit["plat_moving"]
        bd = rec.bias_delta
        if not fast:
            # The iCE40 form takes the record in its crossing's cycle, straight from the
            # latch's adders (hdl.core ``sample_record``): bias_delta goes into the entry
            # buffer as it is, and its tests below are made from there (they are read only
            # from the prev step's add cycle on, two cycles after the record at the earliest).
            e_bd = Signal(signed(COUNT_WIDTH))
            e_fl_rec = Signal(len(RECORD_FLAG_NAMES))   # the record flags part of e_fl
            bd = e_bd
        if fast:
            ncpr_r = Signal(signed(PHASE_WIDTH + 1))
            bd_neg = bd == ncpr_r
        else:
            # bd = -cpr (cpr >= 1): its low PHASE_WIDTH bits plus cpr are exactly
            # 2**PHASE_WIDTH, its bits above all ones (no negation of cpr, no register of -cpr)
            bd_neg_sum = Signal(PHASE_WIDTH + 1)
            m.d.comb += bd_neg_sum.eq(bd.as_unsigned()[:PHASE_WIDTH] + cpr_r)
            bd_neg = (bd_neg_sum == 1 << PHASE_WIDTH) & bd.as_unsigned()[PHASE_WIDTH:].all()
        bd_ok = (bd == 0) | (bd == cpr_r) | bd_neg
        e_release = Signal()                    # the sequencer takes the waiting record
        overrun = Signal()                      # a record is dropped: both places taken
        m.d.comb += overrun.eq(accept & e_full & ~e_release)
        with m.If(accept):
            m.d.sync += prev_moving.eq(rec.flags.plat_moving)
            with m.If(~overrun):
                m.d.sync += [
                    e_full.eq(1), e_first.eq(~have_prev),
                    e_t.eq(rec.t_mark), e_rlg.eq(rec.rlg_mark),
                    e_ctl.eq(Cat(in_start_now, in_end_now, k_idx == n_r)),
                ]
                if fast:
                    m.d.sync += [
                        e_pos.eq(~bd[-1] & (bd != 0)), e_neg.eq(bd[-1]),
                        e_fl.eq(Cat(rec_flags | Mux(prev_moving, moving_mask, 0), ~bd_ok)),
                    ]
                else:
                    m.d.sync += [e_bd.eq(rec.bias_delta),
                                 e_fl_rec.eq(rec_flags | Mux(prev_moving, moving_mask, 0))]
                with m.If(~have_prev):
                    m.d.sync += have_prev.eq(1)
                with m.Else():
                    m.d.sync += [taken.eq(k_idx), start_open.eq(in_start_now),
                                 end_seen.eq(in_end_now)]
                    with m.If(k_idx == n_r):
                        m.d.sync += active.eq(0)
        with m.Elif(e_release):
            m.d.sync += e_full.eq(0)
        if not fast:
            m.d.comb += [e_pos.eq(~bd[-1] & (bd != 0)), e_neg.eq(bd[-1]),
                         e_fl.eq(Cat(e_fl_rec, ~bd_ok))]

        # --- the sums' memory and its read ports ---
        m.submodules.storage = mem = memory.Memory(shape=W, depth=8, init=[])
        wr = mem.write_port()
        zeroed = Signal(len(SUM_NAMES))          # sums cleared by start, not written since
        rd_en = Signal()
        rd_zero = Signal()                       # the word read now is to read as 0
        x = Signal(W)
        step = Signal(range(len(_STEPS)))        # the sequencer's step (see below)
        if fast:
            # Two asynchronous read ports (LUT RAM, which Yosys duplicates: one copy each).
            # The sequencer's: its address is a register written with ``step`` (the word of the
            # step being worked on), read into ``x`` in every cycle (only the read cycle's value
            # is used, in the add cycle), and a word still cleared by ``start`` reads as 0 by a
            # synchronous reset of ``x`` decided from registers, so the path into ``x`` is
            # flip-flop -> LUT RAM -> x. The host's: its own port and register, so the sequencer
            # never waits for it. Reads see the memory before this cycle's write: a read of a
            # word in its write cycle returns the old word, whole (the write is one 96-bit write).
            assert len(_STEPS) == 1 << (len(_STEPS) - 1).bit_length()   # step + 1 wraps to prev
            addr = Signal(range(8), init=prev_addr)
            addr_next = Signal(range(8))         # the word of step + 1
            with m.Switch(step):
                for i in range(len(_STEPS)):
                    with m.Case(i):
                        m.d.comb += addr_next.eq(step_addr[_STEPS[(i + 1) % len(_STEPS)]])
            rd = mem.read_port(domain="comb")
            m.d.comb += [rd.addr.eq(addr), rd_zero.eq(zeroed.bit_select(addr, 1))]  # 0: prev
            m.d.sync += x.eq(Mux(rd_zero, 0, rd.data))
            host_rd = mem.read_port(domain="comb")
            host_data = Signal(W)
            m.d.comb += [host_rd.addr.eq(self.r_sel), self.r_data.eq(host_data)]
            with m.If(self.r_en):
                m.d.sync += host_data.eq(Mux(zeroed.bit_select(self.r_sel, 1), 0, host_rd.data))
        else:
            # One synchronous read port (block RAM), shared with the host. A word still cleared
            # by ``start`` is read from word ZERO_ADDR instead, never written, so 0 (no mask on
            # the memory's 96 data bits, only on its address).
            rd = mem.read_port()
            rd_word = Signal(range(8))           # the word to read, unless it reads as 0
            m.d.comb += [rd.en.eq(rd_en), rd.addr.eq(Mux(rd_zero, _ZERO_ADDR, rd_word)),
                         x.eq(rd.data), self.r_data.eq(x)]

        # --- sequencer ---
        adding = Signal()                        # the step's add cycle
        writing = Signal()                       # the step's write cycle (else: its read cycle)
        c_first = Signal()
        c_pos, c_neg = Signal(), Signal()
        c_fl = Signal(nflags)
        c_ctl = Signal(3)
        res_q = Signal(W)                        # the adder's result, from the add cycle (fast
                                                 # path: only the prev step's ~t, ~rlg)
        res_r = Signal(W)                        # last result kept: [d | diff], then D, then C
        if fast:
            diff_r = Signal(COUNT_WIDTH)         # wrapped RLG difference
        else:
            # the c steps' operand, sign-extended: diff * 2**16 (from the prev step), then the
            # k term, ~k (s = +1, with a carry-in) or k (from the c_rlg step's write)
            aux = Signal(signed(K_WIDTH + 1))
        if fast:
            w_mark = Signal()                    # the write cycle writes res_q, not res
        in_start, in_end, last = c_ctl[0], c_ctl[1], c_ctl[2]
        needed = Signal()                        # the present step does something
        with m.Switch(step):
            with m.Case(S["prev"]):
                m.d.comb += needed.eq(e_full)
            with m.Case(S["start_d"], S["start_a"]):
                m.d.comb += needed.eq(in_start)
            with m.Case(S["end_d"], S["end_a"]):
                m.d.comb += needed.eq(in_end)
            with m.Case(S["c_k"]):
                m.d.comb += needed.eq(c_pos | c_neg)
            with m.Default():
                m.d.comb += needed.eq(1)
        if not fast:
            addr = Signal(range(8))
            with m.Switch(step):
                for name, i in S.items():
                    with m.Case(i):
                        m.d.comb += addr.eq(step_addr[name])

        # operand, carry-in and the 96-bit adder, in two lanes (t / ticks: 64, rlg: 32)
        y = Signal(W)
        cin = Signal()
        split = Signal()                         # no carry from the low lane into the high one
        k_ext = Signal(W)
        m.d.comb += k_ext.eq(k_r.as_signed())
        with m.Switch(step):
            with m.Case(S["prev"]):
                m.d.comb += [y.eq(Cat(e_t, e_rlg)), cin.eq(1), split.eq(1)]
            with m.Case(S["d"]):
                m.d.comb += y.eq(res_r[:TIMEBASE_WIDTH])
            if fast:
                with m.Case(S["c_rlg"]):
                    m.d.comb += y.eq(Cat(Const(0, FRAC_BITS), diff_r.as_signed()).as_signed())
                with m.Case(S["c_k"]):
                    # - s * k: s = +1 adds ~k + 1, s = -1 adds k
                    m.d.comb += [y.eq(Mux(c_pos, ~k_ext, k_ext)), cin.eq(c_pos)]
            else:
                with m.Case(S["c_rlg"]):
                    m.d.comb += y.eq(aux)
                with m.Case(S["c_k"]):
                    m.d.comb += [y.eq(aux), cin.eq(c_pos)]
            with m.Default():
                m.d.comb += y.eq(res_r)
        # The operand is registered in both forms: y, cin and split depend on the step and on
        # registers that hold from a step's read cycle to its write cycle, so last cycle's
        # values are this cycle's (the add cycle's). The adder then starts from flip-flops (on
        # the iCE40 its 96-bit carry chain alone takes about half of a 48 MHz cycle; there the
        # register sits in the multiplexer's logic cells, at almost no cost).
        y_r, cin_r, split_r = Signal(W), Signal(), Signal()
        m.d.sync += [y_r.eq(y), cin_r.eq(cin), split_r.eq(split)]
        y, cin, split = y_r, cin_r, split_r
        res = Signal(W)
        if self.registered_operand:
            two_cycle_carry_select(m, res, x, y, cin, split, split_at=TIMEBASE_WIDTH)
        else:
            one_cycle_split_carry(m, res, x, y, cin, split, split_at=TIMEBASE_WIDTH)

        if not fast:
            host = self.r_en
            blocked = host & (self.r_sel == addr)    # the host reads the word about to be written
            with m.If(host):
                m.d.comb += [rd_word.eq(self.r_sel), rd_en.eq(1),
                             rd_zero.eq(zeroed.bit_select(self.r_sel, 1))]
            with m.Elif(~writing & ~adding & needed):
                m.d.comb += [rd_word.eq(addr), rd_en.eq(1),
                             rd_zero.eq(Mux(addr == prev_addr, 0, zeroed.bit_select(addr, 1)))]

        def to_next_step():
            """step <- step + 1 (the last wraps to prev); on the fast path its word with it."""
            m.d.sync += step.eq(step + 1)
            if fast:
                m.d.sync += addr.eq(addr_next)

        def to_prev_step():
            """step <- prev; on the fast path its word (the previous mark) with it."""
            m.d.sync += step.eq(S["prev"])
            if fast:
                m.d.sync += addr.eq(prev_addr)

        last_step = step == len(_STEPS) - 1
        finish = Signal()                         # the sample is complete in this cycle
        m.d.comb += wr.addr.eq(addr)
        with m.If(adding):
            m.d.sync += [adding.eq(0), writing.eq(1)]
            if fast:                              # res is the lanes' registers, resolved next
                m.d.sync += w_mark.eq(step == S["prev"])
            else:
                m.d.sync += res_q.eq(res)
            with m.If(step == S["prev"]):
                # the entry buffer is free from here on (a record can come 2 cycles after the
                # one waiting): take what the sample needs now; keep ~t, ~rlg, so that the next
                # prev step's adder gives t - t_prev, rlg - rlg_prev
                m.d.comb += e_release.eq(1)
                m.d.sync += [c_first.eq(e_first), c_pos.eq(e_pos), c_neg.eq(e_neg),
                             c_fl.eq(e_fl), c_ctl.eq(e_ctl)]
                if not fast:
                    m.d.sync += [res_r.eq(res),
                                 aux.eq(Cat(Const(0, FRAC_BITS), res[TIMEBASE_WIDTH:], res[-1]))]
                m.d.sync += res_q.eq(~Cat(e_t, e_rlg))
        with m.Elif(~writing):
            with m.If(~needed):
                with m.If(step != S["prev"]):
                    to_next_step()
                    m.d.comb += finish.eq(last_step)
            if fast:                              # the host has its own port: never wait
                with m.Else():
                    m.d.sync += adding.eq(1)
            else:
                with m.Elif(~host):
                    m.d.sync += adding.eq(1)
        if not fast:
            with m.Elif(blocked):
                pass                              # write after the host's read (res_q holds)
        with m.Else():
            m.d.sync += writing.eq(0)
            to_next_step()
            m.d.comb += [wr.en.eq(1), wr.data.eq(Mux(w_mark, res_q, res) if fast else res_q)]
            with m.If(step == S["prev"]):
                if fast:                          # d and the RLG difference, resolved now
                    m.d.sync += [res_r.eq(res), diff_r.eq(res[TIMEBASE_WIDTH:])]
                with m.If(c_first):
                    to_prev_step()                # mark 0: no sample
            with m.Else():
                m.d.sync += zeroed.bit_select(addr, 1).eq(0)
                with m.If((step == S["d"]) | (step == S["c_rlg"]) | (step == S["c_k"])):
                    m.d.sync += res_r.eq(res if fast else res_q)
                if not fast:
                    with m.If(step == S["c_rlg"]):
                        # - s * k: s = +1 adds ~k + 1, s = -1 adds k
                        m.d.sync += aux.eq(Mux(c_pos, ~k_r.as_signed(), k_r.as_signed()))
                m.d.comb += finish.eq(last_step)
        # the sample's flags (record flags and bias_delta) by ``finish``, overrun by its own
        # strobe: each with an enable of its own
        n_sample = bit["bias_delta"] + 1
        with m.If(finish):
            m.d.sync += self.flags.as_value()[:n_sample].eq(self.flags.as_value()[:n_sample]
                                                             | c_fl[:n_sample])
        with m.If(overrun):
            m.d.sync += self.flags.overrun.eq(1)
        with m.If(finish):
            m.d.sync += self.count.eq(self.count + 1)
            with m.If(last):
                m.d.sync += [self.done.eq(1), self.busy.eq(0)]

        # --- start: last, so that it overrides everything above ---
        with m.If(self.start):
            m.d.sync += [
                n_r.eq(self.n), m_r.eq(self.m), lm1_r.eq(n_minus_m[:N_WIDTH]),
                start_open.eq(1), end_seen.eq(0),
                k_r.eq(self.k_fixed), cpr_r.eq(self.bias_cpr),
                active.eq(params_ok), have_prev.eq(0), taken.eq(0), e_full.eq(0),
                adding.eq(0), writing.eq(0), zeroed.eq(-1),
                self.busy.eq(params_ok), self.done.eq(~params_ok), self.count.eq(0),
                self.flags.eq(Mux(params_ok, 0, 1 << bit["params"])),
            ]
            if fast:
                m.d.sync += ncpr_r.eq(-self.bias_cpr)
            to_prev_step()
        return m
