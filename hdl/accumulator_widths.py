"""The exact widths of the moving-average accumulator's sums (:mod:`hdl.accumulator`), derived
from the contract's widths: no sum can overflow for N <= N_MAX samples of 32-bit counts, a
48-bit ``k_fixed`` and 64-bit ticks. The bound of a window sum is ``N(N+1)/2`` times the largest
``|A|`` (or ``d``), since ``|C_k| <= k max|A|``.
"""

from amaranth import signed, unsigned

from contract.accumulator import FRAC_BITS, N_MAX, K_WIDTH, SUM_WIDTH
from contract.params import TIMEBASE_WIDTH, COUNT_WIDTH

__all__ = ["WIDTHS"]


def _shape_for(lo, hi):
    """Smallest shape holding every integer in ``lo..hi``."""
    if lo >= 0:
        return unsigned(max(hi.bit_length(), 1))
    width = 1
    while not (-(1 << (width - 1)) <= lo and hi <= (1 << (width - 1)) - 1):
        width += 1
    return signed(width)


def _widths(n_max=N_MAX):
    """Shapes of the increment, the cumulative sums and the window sums (see :mod:`hdl.accumulator`'s doc)."""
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
assert max(shape.width for shape in WIDTHS.values()) <= SUM_WIDTH
assert TIMEBASE_WIDTH + COUNT_WIDTH == SUM_WIDTH
