"""The self-test board (``VARIANT=selftest``): the instrument with the instrument emulator on the
same chip, its RLG input rate made by a table from the emulated platform's angle. One definition
of what it emulates, for the gateware (:mod:`hdl.selftest`), the host (:mod:`host.selftest`) and
the tests.

**The truth.** The emulated site and gyro: :data:`TRUE_AZIMUTH` (the azimuth of the platform's
zero, i.e. of its encoder's index edge), :data:`LATITUDE` and a constant gyro :data:`BIAS`. The
board says it is a self-test board with ``BoardFlag.SELFTEST`` in BOARD_FLAGS; the host then
takes the truth from here and the instrument from :data:`INSTRUMENT`.

**The rate.** At platform-encoder count ``c`` (counted from the index, ``0 .. plat_cpr - 1``) the
sensitive axis points at ``h(c) = TRUE_AZIMUTH + 2 pi (c + 1/2) / plat_cpr`` (the middle of the
count, as the host takes it: ``host.samples.ENCODER_CENTRE``), and the RLG input rate beyond the
table's share is ``Omega_e cos(LATITUDE) cos h(c) + BIAS`` (rad/s; the twin's
``sim.physics.earth.earth_rate`` with no tilt), in RLG counts: divided by the pulse equivalent
``q``. In the emulator's unit (2^-64 count per tick, ``hdl.emulator``'s ``rlg_rate``) it is
rounded to ``entry << shift``, ``entry`` a signed :data:`ENTRY_WIDTH`-bit table value
(:func:`rate_table`). The gateware gives the entry of the emulator's platform count
:data:`LATENCY` ticks later, and 0 until the instrument's bias motor has first been enabled
(:func:`reference_rates`, the bit-exact model).

**Quantisation.** An entry is the exact rate rounded to ``2**shift`` (``shift`` the smallest that
holds the largest rate in ``ENTRY_WIDTH`` bits), so each position's rate is off by at most half
of that; the two-position find's azimuth then by at most ``2**shift / (2 Omega_h / q * 2**64 /
f_clk)`` rad (:func:`azimuth_quantisation`: 0.2″ with 20-bit entries), beside the find's own
count quantisation. The platform itself is exact: the rate is a function of the encoder count,
so the heading the host measures (the count's middle) is the one the table was made for.
"""

import math
from dataclasses import dataclass

from .emulator import EmulatorParams, ONE, PLAT_ONE
from .params import OMEGA_E

__all__ = ["TRUE_AZIMUTH", "LATITUDE", "BIAS", "ENTRY_WIDTH", "LATENCY",
           "SelftestInstrument",
           "INSTRUMENT", "heading", "rate_table", "reference_rates", "azimuth_quantisation"]

#: The emulated azimuth of the platform zero (its encoder's index edge), rad.
TRUE_AZIMUTH = math.radians(123.4567)
#: The emulated site's latitude, rad.
LATITUDE = math.radians(28.2)
#: The emulated gyro's constant bias, rad/s (0.2 °/h).
BIAS = math.radians(0.2) / 3600
#: Bits of a rate-table entry (signed).
ENTRY_WIDTH = 20
#: Ticks from a platform count to its entry's rate (the ROM's read and one register).
LATENCY = 2


@dataclass(frozen=True, kw_only=True)
class SelftestInstrument:
    """The instrument a self-test board emulates, in the units of the host's
    ``host.session.Instrument`` (SI), the emulator's parameters derived for a clock."""
    #: RLG pulse equivalent, rad of input angle per count (the host's ``q``).
    q: float = math.radians(0.6 / 3600)
    #: RLG counts per table revolution (the table's nominal share; an integer).
    rlg_cpr: int = 2_160_000
    #: log2 of the bias-encoder counts per revolution.
    bias_cpr_log2: int = 14
    #: Table rate, rev/s, and its acceleration, rev/s^2.
    table_rate: float = 0.5
    table_accel: float = 5000.0 / 360.0
    #: Revolutions per direction between reversals (the host's, written to BIAS_TURNS).
    turns: int = 8
    #: log2 of the platform-encoder counts per revolution (the rate table has one entry per count).
    plat_cpr_log2: int = 10
    #: Platform-encoder count (from the index) at which the emulated platform starts, in its
    #: middle (not on the index: the host homes it first).
    plat_start: int = 300
    #: Duration of a 180° platform move, s, and samples per fine position (the host's).
    move_time: float = 8.0
    samples: int = 48

    @property
    def plat_cpr(self):
        return 1 << self.plat_cpr_log2

    @property
    def revolution_time(self):
        return 1.0 / self.table_rate

    def emulator_params(self, clock_hz):
        """:class:`contract.emulator.EmulatorParams` of this instrument at ``clock_hz``: one
        platform-encoder count per motor step, the index at count 0, the register widths the
        pins need (the emulator's observation positions then wrap early)."""
        omega = round(self.table_rate / clock_hz * ONE)
        alpha = max(1, round(self.table_accel / clock_hz ** 2 * ONE))
        return EmulatorParams(
            rlg_cpr=self.rlg_cpr, bias_cpr_log2=self.bias_cpr_log2, bias_index_pos=0,
            omega_max=omega, alpha=alpha, plat_step_inc=PLAT_ONE,
            plat_cpr_log2=self.plat_cpr_log2, plat_index_pos=0,
            pi0=self.plat_start * PLAT_ONE + PLAT_ONE // 2,
            theta_int_bits=0, rho_int_bits=2, pi_int_bits=self.plat_cpr_log2)


#: The instrument the self-test bitstreams emulate: the paper's geometry (0.6″ counts, 180 °/s,
#: 8 turns, 16384 bias-encoder counts), a platform encoder of 1024 counts, no noise.
INSTRUMENT = SelftestInstrument()


def heading(count, plat_cpr, *, azimuth=TRUE_AZIMUTH):
    """Heading of the sensitive axis (rad) at platform-encoder count ``count`` from the index:
    the middle of the count."""
    return azimuth + 2 * math.pi * ((count % plat_cpr) + 0.5) / plat_cpr


def _exact_rates(instrument, clock_hz, azimuth, latitude, bias):
    """The exact input rate at every platform count, 2^-64 count per tick (floats)."""
    omega_h = OMEGA_E * math.cos(latitude)
    scale = ONE / (instrument.q * clock_hz)
    n = instrument.plat_cpr
    return [(omega_h * math.cos(heading(c, n, azimuth=azimuth)) + bias) * scale
            for c in range(n)]


def rate_table(instrument, clock_hz, *, azimuth=TRUE_AZIMUTH, latitude=LATITUDE, bias=BIAS):
    """``(entries, shift)``: the rate at platform count ``c`` is ``entries[c] << shift`` (2^-64
    count per tick), ``entries`` signed :data:`ENTRY_WIDTH`-bit integers, ``shift`` the smallest
    that holds them."""
    exact = _exact_rates(instrument, clock_hz, azimuth, latitude, bias)
    top = max(abs(x) for x in exact)
    shift = 0
    while round(top / 2 ** shift) >= 1 << (ENTRY_WIDTH - 1):
        shift += 1
    return tuple(int(round(x / 2 ** shift)) for x in exact), shift


def azimuth_quantisation(instrument, clock_hz, *, latitude=LATITUDE):
    """Bound on the azimuth error (rad) of a two-position find from the table's rounding alone:
    both positions' rates off by up to half an entry's unit, the difference by one unit, over
    ``2 Omega_h`` (eq. 3 near east; 1/sin(Psi) ~ 1)."""
    _, shift = rate_table(instrument, clock_hz, latitude=latitude)
    unit = 2 ** shift * instrument.q * clock_hz / ONE       # rad/s
    return unit / (2 * OMEGA_E * math.cos(latitude))


def reference_rates(entries, shift, plat_changes, bias_start):
    """The bit-exact model of the gateware's rate generator, as changes: the emulator's
    ``rlg_rate`` at tick ``t`` is 0 until ``bias_start + LATENCY`` (``bias_start``: the first
    tick at which the instrument's ``bias_en`` is high; None: never), then the entry of the
    emulator's platform count at tick ``t - LATENCY``, shifted left by ``shift`` (the table
    indexed modulo its length). ``plat_changes``: the count from each tick on, ``[(tick,
    count)]``, the first at tick 0, ticks increasing. Returns ``[(tick, r)]``, the rate from
    each tick on, the first at tick 0, every entry a change."""
    n = len(entries)
    out = [(0, 0)]
    if bias_start is not None:
        at_start = [c for t, c in plat_changes if t <= bias_start][-1]
        events = [(bias_start + LATENCY, at_start)]
        events += [(t + LATENCY, c) for t, c in plat_changes if t > bias_start]
        for t, c in events:
            r = entries[c % n] << shift
            if r != out[-1][1]:
                out.append((t, r))
    return out
