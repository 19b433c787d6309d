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

Widths (exact, no overflow for N <= N_MAX = 511, 32-bit counts, 48-bit k_fixed, 64-bit ticks;
derived in :func:`_widths`): A signed(49), C and ``sum_a`` signed(58), D and ``sum_d``
unsigned(73), ``start_a``/``end_a`` signed(66), ``start_d``/``end_d`` unsigned(81). The bound of
the window sums is ``N(N+1)/2`` times the largest ``|A|`` (or ``d``), since ``|C_k| <= k max|A|``.

Pipeline (one register stage per arrow; no stage has more than one add, the widest the 64-bit
duration difference):
entry registers -> differences (32/64-bit), bias check, k term -> A (49-bit add) -> low 40 bits
of C and D -> high bits of C and D, low 40 bits of the four window sums -> their high bits,
``count``, ``flags``, ``done``. The low and high halves of every wide accumulator are updated in
successive cycles with a registered carry, so the pipeline takes one sample per cycle.
"""

from amaranth import Module, Signal, Cat, Mux, signed, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from .params import TIMEBASE_WIDTH, COUNT_WIDTH, PHASE_WIDTH
from .record import RECORD_LAYOUT

__all__ = ["MovingAverageAccumulator", "ACC_FLAGS_LAYOUT", "ACC_FLAG_NAMES", "RECORD_FLAG_NAMES",
           "FRAC_BITS", "N_WIDTH", "N_MAX", "K_WIDTH", "WIDTHS", "LATENCY"]

#: Fractional bits of ``k_fixed`` and of every ``*_a`` sum.
FRAC_BITS = 16
#: Width of ``n``, ``m`` and ``count``; N (and M) can be 1..N_MAX.
N_WIDTH = 9
N_MAX = (1 << N_WIDTH) - 1
#: Width of ``k_fixed`` (signed), RLG counts per bias revolution times 2**FRAC_BITS.
K_WIDTH = 48
#: Bits in the low half of every split accumulator.
LO_BITS = 40
#: Cycles from a record's ``sample_valid`` strobe (cycle t) to the cycle (t + LATENCY) from which
#: ``count``, the sums, ``flags`` and ``done`` include it.
LATENCY = 6

#: Record flags that make the sample a record closes suspect (``plat_moving`` also from the
#: record that opens it).
RECORD_FLAG_NAMES = ("lost", "rlg_err", "bias_err", "plat_err", "rlg_stale", "plat_moving", "first")
#: Bits of ``flags``: the record flags above, ORed over the dwell's samples, then
#: ``bias_delta`` (a sample's bias_delta is not 0, +bias_cpr or -bias_cpr) and ``params``
#: (N or M out of range at ``start``: the dwell is empty and done at once).
ACC_FLAG_NAMES = RECORD_FLAG_NAMES + ("bias_delta", "params")
ACC_FLAGS_LAYOUT = data.StructLayout({name: 1 for name in ACC_FLAG_NAMES})


def _shape_for(lo, hi):
    """Smallest shape holding every integer in ``lo..hi``."""
    if lo >= 0:
        return unsigned(max(hi.bit_length(), 1))
    width = 1
    while not (-(1 << (width - 1)) <= lo and hi <= (1 << (width - 1)) - 1):
        width += 1
    return signed(width)


def _widths(n_max=N_MAX):
    """Shapes of the increment, the cumulative sums and the window sums (see the module doc)."""
    k_min, k_max = -(1 << (K_WIDTH - 1)), (1 << (K_WIDTH - 1)) - 1
    r_min, r_max = -(1 << (COUNT_WIDTH - 1)), (1 << (COUNT_WIDTH - 1)) - 1
    a_min = (r_min << FRAC_BITS) + min(-k_max, k_min)           # s = +1, k max / s = -1, k min
    a_max = (r_max << FRAC_BITS) + max(-k_min, k_max)
    d_max = (1 << TIMEBASE_WIDTH) - 1
    tri = n_max * (n_max + 1) // 2
    return {"a": _shape_for(a_min, a_max),
            "c": _shape_for(n_max * a_min, n_max * a_max), "d": _shape_for(0, n_max * d_max),
            "wa": _shape_for(tri * a_min, tri * a_max), "wd": _shape_for(0, tri * d_max)}


#: Shapes: ``a`` the increment A_i, ``c``/``d`` the cumulative sums (= ``sum_a``/``sum_d``),
#: ``wa``/``wd`` the window sums (``start_a``, ``end_a`` / ``start_d``, ``end_d``).
WIDTHS = _widths()


class _SplitAcc:
    """An accumulator kept as a low half (``LO_BITS``, unsigned) and a high half updated one
    cycle later with the registered carry. The addend's halves arrive skewed the same way."""

    def __init__(self, name, shape):
        self.shape = shape
        hi_width = shape.width - LO_BITS
        self.lo = Signal(LO_BITS, name=f"{name}_lo")
        self.hi = Signal(signed(hi_width) if shape.signed else unsigned(hi_width), name=f"{name}_hi")
        self.carry = Signal(name=f"{name}_carry")

    def add_lo(self, m, en, x_lo):
        with m.If(en):
            m.d.sync += Cat(self.lo, self.carry).eq(self.lo + x_lo)

    def add_hi(self, m, en, x_hi):
        with m.If(en):
            m.d.sync += self.hi.eq(self.hi + x_hi + self.carry)

    def clear(self):
        # The carry needs no clearing: it is written with every low-half add and read only by
        # the high-half add of the same addend in the next cycle.
        return [self.lo.eq(0), self.hi.eq(0)]

    @property
    def value(self):
        v = Cat(self.lo, self.hi)
        return v.as_signed() if self.shape.signed else v


class MovingAverageAccumulator(wiring.Component):
    """Per-dwell sums of the ordinary and the moving average (eqs. 9-11), exact integers.

    Ports
    -----
    start : In(1)
        Strobe: a new dwell begins. Clears every sum and every sample in flight, and samples
        ``n``, ``m``, ``k_fixed`` and ``bias_cpr``. A record strobed in the same cycle is
        dropped; the next one is mark 0.
    n : In(9)
        Samples per dwell N, 1..511 (samples; N + 1 marks).
    m : In(9)
        Window count M of eq. 10, 1..N.
    k_fixed : In(signed(48))
        RLG counts per bias-table revolution, times 2**16.
    bias_cpr : In(24)
        Bias-encoder counts per revolution: a sample's ``bias_delta`` must be 0 or +/- this.
    sample_valid : In(1)
        Strobe: ``record`` holds a record (one per mark crossing; up to one per cycle).
        Records after the N-th sample are ignored until the next ``start``.
    record : In(RECORD_LAYOUT)
        The record (``t_mark`` ticks, ``rlg_mark`` and ``bias_delta`` counts, flags).
    busy : Out(1)
        A dwell is running: from the cycle after ``start`` until ``done``.
    done : Out(1)
        Sticky until the next ``start``: all N samples are in the sums (set LATENCY cycles after
        the last one's strobe), or the parameters were out of range.
    count : Out(9)
        Samples in the sums so far (samples).
    sum_a : Out(signed(58))
        C_count = A_1 + ... + A_count: RLG counts times 2**16 (eq. 9's numerator).
    sum_d : Out(unsigned(73))
        D_count, ticks (eq. 9's denominator).
    start_a, end_a : Out(signed(66))
        sum_{k=0..M-1} C_k and sum_{k=L..N} C_k: RLG counts times 2**16.
    start_d, end_d : Out(unsigned(81))
        The same sums of D_k, ticks.
    flags : Out(ACC_FLAGS_LAYOUT)
        Sticky over the dwell, see :data:`ACC_FLAG_NAMES`.

    While samples are in flight the low and high halves of a sum may differ by one sample;
    every output is consistent from LATENCY cycles after the latest strobe, in particular
    whenever ``done`` is high.
    """

    def __init__(self):
        w = WIDTHS
        super().__init__({
            "start": In(1), "n": In(N_WIDTH), "m": In(N_WIDTH),
            "k_fixed": In(signed(K_WIDTH)), "bias_cpr": In(PHASE_WIDTH),
            "sample_valid": In(1), "record": In(RECORD_LAYOUT),
            "busy": Out(1), "done": Out(1), "count": Out(N_WIDTH),
            "sum_a": Out(w["c"]), "sum_d": Out(w["d"]),
            "start_a": Out(w["wa"]), "end_a": Out(w["wa"]),
            "start_d": Out(w["wd"]), "end_d": Out(w["wd"]),
            "flags": Out(ACC_FLAGS_LAYOUT),
        })

    def elaborate(self, platform):
        m = Module()
        w = WIDTHS
        rec = self.record
        nflags = len(ACC_FLAG_NAMES)
        bit = {name: i for i, name in enumerate(ACC_FLAG_NAMES)}

        # --- dwell configuration, sampled at start ---
        n_r = Signal(N_WIDTH)
        m_r = Signal(N_WIDTH)
        l_r = Signal(N_WIDTH)                              # L = N - M + 1
        k_r = Signal(signed(K_WIDTH))
        negk_r = Signal(signed(K_WIDTH + 1))
        cpr_r = Signal(PHASE_WIDTH)
        ncpr_r = Signal(signed(PHASE_WIDTH + 1))
        params_ok = (self.m != 0) & (self.m <= self.n)     # 1 <= M <= N, so N >= 1 too

        # --- entry: which mark this is ---
        active = Signal()           # samples still wanted
        have_prev = Signal()        # mark 0 seen
        taken = Signal(N_WIDTH)     # samples accepted into the pipeline
        prev_moving = Signal()      # plat_moving of the previous accepted mark (mark 0 sets it)
        # A record in the cycle of a start is dropped: the start block below overrides all the
        # entry logic does with it.
        accept = self.sample_valid & active
        k_idx = Signal(N_WIDTH)
        m.d.comb += k_idx.eq(taken + 1)

        # stage 0: registered inputs
        s0_v = Signal()
        s0_p = Signal()
        s0_t = Signal(TIMEBASE_WIDTH)
        s0_rlg = Signal(signed(COUNT_WIDTH))
        s0_bd = Signal(signed(COUNT_WIDTH))
        s0_fl = Signal(len(RECORD_FLAG_NAMES))
        s0_ctl = Signal(3)          # in the start sums, in the end sums, last sample
        rec_flags = Cat(*(getattr(rec.flags, name) for name in RECORD_FLAG_NAMES))
        moving_mask = 1 << bit["plat_moving"]
        m.d.sync += [
            s0_v.eq(accept & have_prev), s0_p.eq(accept & ~have_prev),
            s0_t.eq(rec.t_mark), s0_rlg.eq(rec.rlg_mark), s0_bd.eq(rec.bias_delta),
            s0_fl.eq(rec_flags | Mux(prev_moving, moving_mask, 0)),
            s0_ctl.eq(Cat(k_idx < m_r, k_idx >= l_r, k_idx == n_r)),
        ]
        with m.If(accept):
            m.d.sync += prev_moving.eq(rec.flags.plat_moving)
            with m.If(~have_prev):
                m.d.sync += have_prev.eq(1)
            with m.Else():
                m.d.sync += taken.eq(k_idx)
                with m.If(k_idx == n_r):
                    m.d.sync += active.eq(0)

        # stage 1: differences, the sign of bias_delta and its check
        prev_t = Signal(TIMEBASE_WIDTH)
        prev_rlg = Signal(signed(COUNT_WIDTH))
        with m.If(s0_v | s0_p):
            m.d.sync += [prev_t.eq(s0_t), prev_rlg.eq(s0_rlg)]
        s1_v = Signal()
        s1_diff = Signal(signed(COUNT_WIDTH))
        s1_d = Signal(TIMEBASE_WIDTH)
        s1_kterm = Signal(signed(K_WIDTH + 1))
        s1_fl = Signal(nflags)
        s1_ctl = Signal(3)
        bd_ok = (s0_bd == 0) | (s0_bd == cpr_r) | (s0_bd == ncpr_r)
        m.d.sync += [
            s1_v.eq(s0_v), s1_ctl.eq(s0_ctl),
            s1_diff.eq(s0_rlg - prev_rlg),
            s1_d.eq(s0_t - prev_t),
            # A = diff * 2**16 - s * k
            s1_kterm.eq(Mux(s0_bd > 0, negk_r, Mux(s0_bd < 0, k_r, 0))),
            s1_fl.eq(Cat(s0_fl, ~bd_ok)),
        ]

        # stage 2: the increment A
        s2_v = Signal()
        s2_a = Signal(w["a"])
        s2_d = Signal(TIMEBASE_WIDTH)
        s2_fl = Signal(nflags)
        s2_ctl = Signal(3)
        m.d.sync += [
            s2_v.eq(s1_v), s2_ctl.eq(s1_ctl), s2_fl.eq(s1_fl), s2_d.eq(s1_d),
            s2_a.eq(s1_diff.shift_left(FRAC_BITS) + s1_kterm),
        ]

        # stage 3: low halves of C and D
        acc_c = _SplitAcc("acc_c", w["c"])
        acc_d = _SplitAcc("acc_d", w["d"])
        acc_c.add_lo(m, s2_v, s2_a[:LO_BITS])
        acc_d.add_lo(m, s2_v, s2_d[:LO_BITS])
        s3_v = Signal()
        s3_ahi = Signal(signed(w["a"].width - LO_BITS))
        s3_dhi = Signal(TIMEBASE_WIDTH - LO_BITS)
        s3_fl = Signal(nflags)
        s3_ctl = Signal(3)
        m.d.sync += [
            s3_v.eq(s2_v), s3_ctl.eq(s2_ctl), s3_fl.eq(s2_fl),
            s3_ahi.eq(s2_a[LO_BITS:]), s3_dhi.eq(s2_d[LO_BITS:]),
        ]

        # stage 4: high halves of C and D; low halves of the window sums (from C_k's, D_k's low)
        acc_c.add_hi(m, s3_v, s3_ahi)
        acc_d.add_hi(m, s3_v, s3_dhi)
        win = {name: _SplitAcc(name, w["wa"] if name.endswith("_a") else w["wd"])
               for name in ("start_a", "end_a", "start_d", "end_d")}
        in_start, in_end = s3_ctl[0], s3_ctl[1]
        for name, acc in win.items():
            src = acc_c if name.endswith("_a") else acc_d
            acc.add_lo(m, s3_v & (in_start if name.startswith("start") else in_end), src.lo)
        s4_v = Signal()
        s4_fl = Signal(nflags)
        s4_ctl = Signal(3)
        m.d.sync += [s4_v.eq(s3_v), s4_ctl.eq(s3_ctl), s4_fl.eq(s3_fl)]

        # stage 5: high halves of the window sums; the sample is complete
        for name, acc in win.items():
            src = acc_c if name.endswith("_a") else acc_d
            acc.add_hi(m, s4_v & (s4_ctl[0] if name.startswith("start") else s4_ctl[1]), src.hi)
        with m.If(s4_v):
            m.d.sync += [self.count.eq(self.count + 1),
                         self.flags.eq(self.flags.as_value() | s4_fl)]
            with m.If(s4_ctl[2]):
                m.d.sync += [self.done.eq(1), self.busy.eq(0)]

        m.d.comb += [
            self.sum_a.eq(acc_c.value), self.sum_d.eq(acc_d.value),
            self.start_a.eq(win["start_a"].value), self.end_a.eq(win["end_a"].value),
            self.start_d.eq(win["start_d"].value), self.end_d.eq(win["end_d"].value),
        ]

        # --- start: last, so that it overrides everything above ---
        with m.If(self.start):
            m.d.sync += [
                n_r.eq(self.n), m_r.eq(self.m), l_r.eq(self.n - self.m + 1),
                k_r.eq(self.k_fixed), negk_r.eq(-self.k_fixed),
                cpr_r.eq(self.bias_cpr), ncpr_r.eq(-self.bias_cpr),
                active.eq(params_ok), have_prev.eq(0), taken.eq(0),
                s0_v.eq(0), s0_p.eq(0), s1_v.eq(0), s2_v.eq(0), s3_v.eq(0), s4_v.eq(0),
                self.busy.eq(params_ok), self.done.eq(~params_ok), self.count.eq(0),
                self.flags.eq(Mux(params_ok, 0, 1 << bit["params"])),
                *acc_c.clear(), *acc_d.clear(),
                *(stmt for acc in win.values() for stmt in acc.clear()),
            ]
        return m
