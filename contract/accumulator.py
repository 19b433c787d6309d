"""The moving-average accumulator's interface (:class:`hdl.accumulator.MovingAverageAccumulator`):
fixed point, widths, the order of its sums, its flag bits and its latency, as the host, the twin
and the ACC_* registers see them."""

__all__ = ["FRAC_BITS", "N_WIDTH", "N_MAX", "K_WIDTH", "SUM_NAMES", "SUM_WIDTH", "LATENCY",
           "RECORD_FLAG_NAMES", "ACC_FLAG_NAMES"]

#: Fractional bits of ``k_fixed`` (ACC_K) and of every ``*_a`` sum.
FRAC_BITS = 16
#: Width of ``n``, ``m`` and ``count`` (ACC_N, ACC_M, ACC_STATUS ``count``); N (and M) can be
#: 1..N_MAX samples.
N_WIDTH = 9
N_MAX = (1 << N_WIDTH) - 1
#: Width of ``k_fixed`` (signed), RLG counts per bias revolution times 2**FRAC_BITS.
K_WIDTH = 48
#: The sums in ``r_sel`` order (that of the ACC_* registers); width of each as read, bits.
SUM_NAMES = ("sum_a", "sum_d", "start_a", "end_a", "start_d", "end_d")
SUM_WIDTH = 96
#: Cycles from a record's ``sample_valid`` strobe (cycle t) to the cycle (t + LATENCY) from which
#: ``count``, the sums, ``flags`` and ``done`` include it, at most: the entry buffer, then a read,
#: an add and a write cycle for each of the gateware's 8 steps (hdl.accumulator), when the
#: sequencer was idle and, with ``registered_operand=False``, no ``r_en`` came in between (there
#: each ``r_en`` adds up to one cycle; with ``registered_operand=True`` reads cost nothing and a
#: sample that needs every step takes exactly LATENCY). Records at least LATENCY cycles apart
#: never overrun.
LATENCY = 1 + 3 * 8

#: Record flags that make the sample a record closes suspect (``plat_moving`` also from the
#: record that opens it).
RECORD_FLAG_NAMES = ("lost", "rlg_err", "bias_err", "plat_err", "rlg_stale", "plat_moving", "first")
#: Bits of ``flags`` (ACC_STATUS ``flags``, bit i = name i): the record flags above, ORed over
#: the dwell's samples, then ``bias_delta`` (a sample's bias_delta is not 0, +bias_cpr or
#: -bias_cpr), ``params`` (N or M out of range at ``start``: the dwell is empty and done at once)
#: and ``overrun`` (a record came while two were waiting and was dropped: the dwell's sums are
#: not to be used).
ACC_FLAG_NAMES = RECORD_FLAG_NAMES + ("bias_delta", "params", "overrun")
