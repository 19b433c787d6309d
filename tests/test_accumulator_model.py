"""The accumulator's reference model (sim/accumulator_model.py): its cumulative-sum formulation
against eqs. 9-11 taken literally, against numpy on float data, its widths against the worst
case, and its flag and dwell rules."""

import numpy as np
import pytest

from hdl.accumulator import WIDTHS
from contract.accumulator import FRAC_BITS, N_MAX, ACC_FLAG_NAMES, RECORD_FLAG_NAMES, K_WIDTH
from sim.accumulator_model import (accumulate, moving_average_literal, increments, flags_from_int,
                                   flags_to_int)

FLAG_KEYS = RECORD_FLAG_NAMES


def record(t, rlg, bd, **flags):
    out = {"t_mark": t % 2**64, "rlg_mark": (rlg + 2**31) % 2**32 - 2**31, "bias_delta": bd}
    out.update({name: 0 for name in FLAG_KEYS})
    out.update(flags)
    return out


def random_records(rng, count, *, cpr=16384, rate=1_080_000, dt=200_000_000):
    """``count`` records: RLG count near its wrap, ticks near the 64-bit wrap, +/-cpr or 0."""
    t = int(rng.integers(0, 2**64, dtype=np.uint64)) - 50 * dt
    rlg = int(rng.integers(-2**31, 2**31))
    out = [record(t, rlg, 0, first=1)]
    for _ in range(count - 1):
        t += dt + int(rng.integers(-1000, 1000))
        rlg += int(rng.choice([1, -1])) * rate + int(rng.integers(-3000, 3000))
        out.append(record(t, rlg, int(rng.choice([cpr, -cpr, 0]))))
    return out


def shape_range(shape):
    if shape.signed:
        return -(1 << (shape.width - 1)), (1 << (shape.width - 1)) - 1
    return 0, (1 << shape.width) - 1


def test_cumulative_equals_literal_random():
    rng = np.random.default_rng(11)
    cases = [(1, 1), (2, 1), (2, 2), (N_MAX, 1), (N_MAX, N_MAX), (N_MAX, 256), (48, 15)]
    cases += [(n, int(rng.integers(1, n + 1))) for n in rng.integers(1, N_MAX + 1, size=60)]
    for n, m in cases:
        k = int(rng.integers(-2**47, 2**47))
        recs = random_records(rng, n + 1 + int(rng.integers(0, 3)))
        got = accumulate(recs, n=n, m=m, k_fixed=k, bias_cpr=16384)
        lit = moving_average_literal(recs, n=n, m=m, k_fixed=k)
        assert got["done"] and got["count"] == n
        assert got["sum_a"] == lit["sum_a"] and got["sum_d"] == lit["sum_d"]
        assert got["end_a"] - got["start_a"] == lit["moving_a"], (n, m)
        assert got["end_d"] - got["start_d"] == lit["moving_d"], (n, m)
        assert len(lit["windows_a"]) == m


def test_increment_definition():
    """A_i and d_i by hand: the RLG difference wraps at 32 bits, the table's share is s*k."""
    recs = [record(2**64 - 5, 2**31 - 10, 0), record(7, -2**31 + 20, 40),
            record(20, -2**31 + 20 - 100, -40), record(20 + 3, -2**31 - 80, 0)]
    k = -123_456_789
    assert increments(recs, k_fixed=k) == [(30 * 2**16 - k, 12), (-100 * 2**16 + k, 13),
                                           (0, 3)]


def test_moving_average_against_numpy_equal_durations():
    """w = (end_a - start_a) / 2**16 / (end_d - start_d) is eq. 11's mean of window rates."""
    rng = np.random.default_rng(12)
    dt = 200_000_000
    for n, m in [(48, 15), (48, 1), (48, 48), (200, 37), (N_MAX, 128)]:
        k = int(2_160_000.37 * 2**FRAC_BITS)
        t = 2**64 - 7 * dt
        rlg = 2**31 - 5_000_000
        recs = [record(t, rlg, 0)]
        for i in range(n):
            s = 1 if (i // 8) % 2 == 0 else -1
            rlg += s * 2_160_000 + int(rng.integers(-60, 90))
            t += dt
            recs.append(record(t, rlg, s * 16384))
        got = accumulate(recs, n=n, m=m, k_fixed=k, bias_cpr=16384)
        a = np.array([x for x, _ in increments(recs, k_fixed=k)], dtype=float) / 2**FRAC_BITS
        big_l = n - m + 1
        windows = np.convolve(a, np.ones(big_l), mode="valid")
        assert windows.size == m
        expect = np.mean(windows / (big_l * dt))           # counts per tick, eq. 11
        w = (got["end_a"] - got["start_a"]) / 2**FRAC_BITS / (got["end_d"] - got["start_d"])
        assert w == pytest.approx(expect, rel=1e-12, abs=1e-18)
        ordinary = got["sum_a"] / 2**FRAC_BITS / got["sum_d"]
        assert ordinary == pytest.approx(np.sum(a) / (n * dt), rel=1e-12, abs=1e-18)


def test_unequal_durations_weight_by_window_time():
    rng = np.random.default_rng(13)
    n, m = 30, 7
    recs = random_records(rng, n + 1)
    got = accumulate(recs, n=n, m=m, k_fixed=5 << 16, bias_cpr=16384)
    inc = increments(recs, k_fixed=5 << 16)
    a = np.array([x for x, _ in inc], dtype=float)
    d = np.array([y for _, y in inc], dtype=float)
    big_l = n - m + 1
    ratio = np.convolve(a, np.ones(big_l), "valid").sum() / np.convolve(d, np.ones(big_l), "valid").sum()
    assert (got["end_a"] - got["start_a"]) / (got["end_d"] - got["start_d"]) == pytest.approx(ratio, rel=1e-12)


@pytest.mark.parametrize("m_of", [lambda n: 1, lambda n: n, lambda n: n // 2 + 1])
@pytest.mark.parametrize("sign", [1, -1])
def test_worst_case_fits_and_widths_are_tight(m_of, sign):
    """Largest |A| and d at N_MAX: every sum fits its port, and C, D and the window sums at
    M = N would not fit one bit less."""
    n = N_MAX
    m = m_of(n)
    k = -(1 << (K_WIDTH - 1))     # s = +1: A = (2**31 - 1) * 2**16 + 2**47; s = -1: A = -2**48
    step = (2**31 - 1) if sign > 0 else -2**31
    recs = [record(0, 0, 0)]
    for i in range(n):
        recs.append(record(-(i + 1), (i + 1) * step, sign * 40))   # d = 2**64 - 1 every sample
    got = accumulate(recs, n=n, m=m, k_fixed=k, bias_cpr=40)
    a = step * 2**16 - sign * k
    assert abs(a) >= 2**48 - 2**16
    big_l = n - m + 1
    assert got["sum_a"] == n * a and got["sum_d"] == n * (2**64 - 1)
    assert got["start_a"] == a * m * (m - 1) // 2
    assert got["end_a"] == a * sum(range(big_l, n + 1))
    assert got["end_d"] == (2**64 - 1) * sum(range(big_l, n + 1))
    for key, shape in (("sum_a", WIDTHS["c"]), ("sum_d", WIDTHS["d"]), ("start_a", WIDTHS["wa"]),
                       ("end_a", WIDTHS["wa"]), ("start_d", WIDTHS["wd"]), ("end_d", WIDTHS["wd"])):
        lo, hi = shape_range(shape)
        assert lo <= got[key] <= hi, key
        if m == n and key in ("sum_a", "sum_d", "end_a", "end_d"):
            half = 1 << (shape.width - 2 if shape.signed else shape.width - 1)
            assert got[key] >= half if got[key] >= 0 else got[key] < -half, key


def test_flags_each_and_only_from_samples():
    rng = np.random.default_rng(14)
    n, m = 10, 3
    base = random_records(rng, n + 3)
    kw = dict(n=n, m=m, k_fixed=0, bias_cpr=16384)
    assert accumulate(base, **kw)["flags"] == flags_to_int({"first": False})
    for name in FLAG_KEYS:
        for idx, expect in ((0, name == "plat_moving"), (1, True), (n, True), (n + 1, False)):
            recs = [dict(r) for r in base]
            recs[idx][name] = 1
            got = flags_from_int(accumulate(recs, **kw)["flags"])
            assert got == {f: int(f == name and expect) for f in ACC_FLAG_NAMES}, (name, idx)
    for bad in (16385, -16383, 1, -1, 2**31 - 1, -2**31, 32768):
        recs = [dict(r) for r in base]
        recs[4]["bias_delta"] = bad
        assert flags_from_int(accumulate(recs, **kw)["flags"])["bias_delta"] == 1, bad
    recs = [dict(r) for r in base]
    recs[0]["bias_delta"] = 99        # mark 0's bias_delta belongs to no sample
    recs[n + 1]["bias_delta"] = 99    # beyond N
    assert accumulate(recs, **kw)["flags"] == 0


@pytest.mark.parametrize("n,m", [(0, 0), (0, 1), (5, 0), (5, 6), (1, 2), (N_MAX - 1, N_MAX)])
def test_params_out_of_range(n, m):
    rng = np.random.default_rng(15)
    got = accumulate(random_records(rng, 20), n=n, m=m, k_fixed=1, bias_cpr=16384)
    assert got["done"] and not got["busy"] and got["count"] == 0
    assert got["sum_a"] == got["end_d"] == 0
    assert flags_from_int(got["flags"]) == {f: int(f == "params") for f in ACC_FLAG_NAMES}


def test_partial_dwell_and_extra_records():
    rng = np.random.default_rng(16)
    n, m = 12, 5
    recs = random_records(rng, n + 6)
    kw = dict(n=n, m=m, k_fixed=77, bias_cpr=16384)
    full = accumulate(recs, **kw)
    assert accumulate(recs[:n + 1], **kw) == full
    inc = increments(recs, k_fixed=77)
    for j in range(0, n + 1):
        part = accumulate(recs[:j + 1], **kw)
        assert part["count"] == j and part["busy"] == (j < n) and part["done"] == (j == n)
        cums = np.cumsum([0] + [x for x, _ in inc[:j]]).tolist()
        assert part["sum_a"] == cums[j]
        assert part["start_a"] == sum(cums[:min(m, j + 1)])
        assert part["end_a"] == sum(cums[n - m + 1:j + 1])
    assert accumulate([], **kw)["count"] == 0 and accumulate([], **kw)["busy"]


def test_input_ranges_refused():
    with pytest.raises(ValueError):
        accumulate([], n=512, m=1, k_fixed=0, bias_cpr=1)
    with pytest.raises(ValueError):
        accumulate([], n=5, m=1, k_fixed=2**47, bias_cpr=1)
    with pytest.raises(ValueError):
        accumulate([], n=5, m=1, k_fixed=0, bias_cpr=2**24)
    with pytest.raises(ValueError):
        moving_average_literal([record(0, 0, 0)], n=1, m=1, k_fixed=0)
