"""Reference of the moving-average accumulator (:class:`hdl.accumulator.MovingAverageAccumulator`)
in plain Python integers, exact, and a literal implementation of eqs. 9-11 to check it against.

Units: ``*_a`` sums are RLG counts times ``2**FRAC_BITS``; ``*_d`` sums are ticks. The records are
dicts with the record's leaf field names (as :func:`contract.record.record_from_int` gives); only
``t_mark``, ``rlg_mark``, ``bias_delta`` and the flags named in
:data:`contract.accumulator.RECORD_FLAG_NAMES` are read.
"""

from contract.accumulator import ACC_FLAG_NAMES, RECORD_FLAG_NAMES, FRAC_BITS, N_MAX, K_WIDTH
from contract.params import COUNT_WIDTH, TIMEBASE_WIDTH, PHASE_WIDTH

__all__ = ["accumulate", "increments", "moving_average_literal", "params_ok", "flags_to_int",
           "flags_from_int"]


def _wrap(value, width):
    value &= (1 << width) - 1
    return value - (1 << width) if value >> (width - 1) else value


def _sign(x):
    return (x > 0) - (x < 0)


def _check_inputs(n, m, k_fixed, bias_cpr):
    if not 0 <= n <= N_MAX or not 0 <= m <= N_MAX:
        raise ValueError(f"n and m are 9-bit register values, not {n}, {m}")
    if not -(1 << (K_WIDTH - 1)) <= k_fixed < 1 << (K_WIDTH - 1):
        raise ValueError(f"k_fixed {k_fixed} does not fit signed({K_WIDTH})")
    if not 0 <= bias_cpr < 1 << PHASE_WIDTH:
        raise ValueError(f"bias_cpr {bias_cpr} does not fit {PHASE_WIDTH} bits")


def params_ok(n, m):
    """Whether N and M are in range: 1 <= M <= N (<= N_MAX)."""
    return 1 <= m <= n <= N_MAX


def increments(records, *, k_fixed):
    """Per sample ``i = 1..len(records) - 1``: ``(A_i, d_i)``, counts * 2**16 and ticks."""
    out = []
    for prev, cur in zip(records, records[1:]):
        diff = _wrap(cur["rlg_mark"] - prev["rlg_mark"], COUNT_WIDTH)
        a = diff * (1 << FRAC_BITS) - _sign(cur["bias_delta"]) * k_fixed
        d = (cur["t_mark"] - prev["t_mark"]) % (1 << TIMEBASE_WIDTH)
        out.append((a, d))
    return out


def flags_to_int(flags):
    """Pack a ``{name: bool}`` of :data:`ACC_FLAG_NAMES` into the ``flags`` port's value."""
    return sum(1 << i for i, name in enumerate(ACC_FLAG_NAMES) if flags.get(name))


def flags_from_int(value):
    """The ``flags`` port's value as ``{name: 0/1}``."""
    return {name: (value >> i) & 1 for i, name in enumerate(ACC_FLAG_NAMES)}


def accumulate(records, *, n, m, k_fixed, bias_cpr):
    """What the accumulator shows once the records fed after a ``start`` are all in.

    ``records`` are the records strobed after the start (mark 0 first); those after mark N are
    ignored. Returns a dict with the output ports' names: ``busy``, ``done`` (bools), ``count``,
    ``sum_a``, ``sum_d``, ``start_a``, ``end_a``, ``start_d``, ``end_d`` (ints) and ``flags``
    (the port's integer value, see :func:`flags_from_int`).
    """
    _check_inputs(n, m, k_fixed, bias_cpr)
    zero = {"count": 0, "sum_a": 0, "sum_d": 0, "start_a": 0, "end_a": 0, "start_d": 0, "end_d": 0}
    if not params_ok(n, m):
        return {"busy": False, "done": True, **zero, "flags": flags_to_int({"params": True})}
    recs = list(records)[:n + 1]
    big_l = n - m + 1
    out = dict(zero)
    flags = {}
    c = d_cum = 0
    for k, ((a, d), prev, cur) in enumerate(zip(increments(recs, k_fixed=k_fixed), recs, recs[1:]),
                                            start=1):
        c += a
        d_cum += d
        if k <= m - 1:
            out["start_a"] += c
            out["start_d"] += d_cum
        if k >= big_l:
            out["end_a"] += c
            out["end_d"] += d_cum
        for name in RECORD_FLAG_NAMES:
            if cur[name]:
                flags[name] = True
        if prev["plat_moving"]:
            flags["plat_moving"] = True
        if cur["bias_delta"] not in (0, bias_cpr, -bias_cpr):
            flags["bias_delta"] = True
        out["count"] = k
    out["sum_a"], out["sum_d"] = c, d_cum
    done = out["count"] == n
    return {"busy": not done, "done": done, **out, "flags": flags_to_int(flags)}


def moving_average_literal(records, *, n, m, k_fixed):
    """Eqs. 9-11 taken literally on the first N samples (needs N + 1 records, 1 <= M <= N).

    Returns ``sum_a``, ``sum_d`` (eq. 9's sums), ``windows_a``, ``windows_d`` (the M window sums
    ``L * F_j`` of eq. 10, j = 1..M, and the same sums of durations) and ``moving_a``,
    ``moving_d`` (their totals: eq. 11's ``w`` is ``moving_a / 2**16 / moving_d``).
    """
    if not params_ok(n, m):
        raise ValueError(f"N = {n}, M = {m} out of range")
    if len(records) < n + 1:
        raise ValueError(f"{n} samples need {n + 1} records, not {len(records)}")
    # A_i and d_i written out again, independently of increments(): the RLG difference taken
    # modulo 2**32 into [-2**31, 2**31), the table's share from the direction of bias_delta.
    a, d = [], []
    for i in range(1, n + 1):
        diff = (records[i]["rlg_mark"] - records[i - 1]["rlg_mark"] + 2**31) % 2**32 - 2**31
        bd = records[i]["bias_delta"]
        share = k_fixed if bd > 0 else -k_fixed if bd < 0 else 0
        a.append(diff * 65536 - share)
        d.append((records[i]["t_mark"] - records[i - 1]["t_mark"]) % 2**64)
    big_l = n - m + 1
    windows_a = [sum(a[j:j + big_l]) for j in range(m)]       # j = 0..M-1 is eq. 10's 1..M
    windows_d = [sum(d[j:j + big_l]) for j in range(m)]
    return {"sum_a": sum(a), "sum_d": sum(d), "windows_a": windows_a, "windows_d": windows_d,
            "moving_a": sum(windows_a), "moving_d": sum(windows_d)}
