"""Instrument emulator: the RLG and encoder pins made from integer kinematics, one update per tick.

The semantics are those of ``docs/twin.md`` section 1, and :mod:`sim.trajectory` evaluates the
same state in closed form. Conventions (the same for every input):

- Tick ``t`` counts clock cycles from the release of reset. An input value "at tick ``t``" is the
  one present during cycle ``t`` (sampled by the edge that ends it); the state "at tick ``t``" is
  what the registers and pins show during cycle ``t``. The state at tick 0 is the reset state.
- Table: ``theta[t+1] = theta[t] + omega[t]``; ``omega[t+1] = omega[t] + clip(target[t] -
  omega[t], -alpha, +alpha)`` with ``target[t]`` = ``+omega_max`` / ``-omega_max`` / 0 from
  ``bias_en``, ``bias_dir`` at tick ``t``. With a servo-ripple table ``ripple`` (``2**k``
  per-sector offsets, 2^-64 rev per tick) the target while enabled is ``+/-omega_max +
  ripple[sector(theta[t])]``, the sector being the top ``k`` bits of theta's fraction; omega then
  follows each sector's step at the same ``alpha`` (no ripple: exactly the table without it).
- RLG: ``rho[t+1] = rho[t] + omega[t] * rlg_cpr + rlg_rate[t]``, i.e. ``rho = theta * rlg_cpr +
  phi`` with ``phi[t+1] = phi[t] + rlg_rate[t]``. Position ``2 * (rho >> 65) + (rho mod 2**65 >=
  2**64 + quad_skew)`` (every odd count boundary shifted by ``quad_skew``).
- Platform: a rising edge of ``plat_step`` at tick ``t`` (high at ``t``, low at ``t - 1``) with
  ``plat_en`` high and ``plat_stall`` low adds ``+/-plat_step_inc`` (``plat_dir`` at tick ``t``)
  to ``pi``, so the encoder moves at tick ``t + 1``.
- Pins are registered from the next state, so during cycle ``t`` they show the levels of the
  state at tick ``t``; the observation outputs are the state registers themselves.

No wide multiplier: ``omega * rlg_cpr`` is kept in its own register, stepped by the constant
``alpha * rlg_cpr`` or loaded with ``target * rlg_cpr`` (constants, per sector with ripple) when
omega reaches its target.
Registers wrap (theta, rho, pi): the pins depend only on the low bits that survive.
"""

from dataclasses import dataclass

from amaranth import Module, Signal, Mux, Cat, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from sim.stimulus import channel_levels

__all__ = ["EmulatorParams", "InstrumentEmulator", "ONE", "PLAT_ONE"]

#: One revolution (table angle) or one count (RLG), in the 2^-64 units of theta and rho.
ONE = 1 << 64
#: One platform-encoder count in the 2^-32 units of pi.
PLAT_ONE = 1 << 32
#: Width of the observation positions (counts, wrapping), bits.
POS_WIDTH = 32


@dataclass(frozen=True, kw_only=True)
class EmulatorParams:
    """Elaboration-time parameters of :class:`InstrumentEmulator` (all integers)."""
    #: RLG x4 counts per table revolution (nominal).
    rlg_cpr: int = 2_160_000
    #: log2 of the bias-encoder x4 counts per revolution (>= 2).
    bias_cpr_log2: int = 14
    #: Bias-encoder position (mod counts per revolution) at which the index is high.
    bias_index_pos: int = 0
    #: Table speed limit, 2^-64 rev per tick.
    omega_max: int = 0
    #: Table acceleration, 2^-64 rev per tick^2 (> 0).
    alpha: int = 1
    #: Platform-encoder motion per step pulse, 2^-32 count (0 < inc <= 2^32).
    plat_step_inc: int = 1 << 30
    #: log2 of the platform-encoder x4 counts per revolution.
    plat_cpr_log2: int = 21
    #: Platform-encoder position (mod counts per revolution) at which its index is high.
    plat_index_pos: int = 0
    #: Shift of every odd RLG count boundary, 2^-64 count (|quad_skew| < 2^63).
    quad_skew: int = 0
    #: Initial table angle, 2^-64 rev.
    theta0: int = 0
    #: Initial RLG input angle, 2^-64 count.
    phi0: int = 0
    #: Initial platform angle, 2^-32 count.
    pi0: int = 0
    #: Integer bits of the theta register beyond the 64 fraction bits (revolutions kept).
    theta_int_bits: int = 32
    #: Integer bits of the rho register (>= 2; RLG counts kept).
    rho_int_bits: int = 32
    #: Integer bits of the pi register (platform counts kept).
    pi_int_bits: int = 32
    #: Width of the rlg_rate input (signed), bits.
    rate_width: int = 64
    #: Servo ripple: offsets of the table's target velocity per sector of the table angle,
    #: 2^-64 rev per tick, added in both directions while enabled; sector ``s`` of ``2**k`` is
    #: the top ``k`` bits of theta's fraction. Empty (default) = no ripple. Length a power of
    #: two 2..4096, every ``|offset| < omega_max``.
    ripple: tuple = ()

    def __post_init__(self):
        if not 2 <= self.bias_cpr_log2 <= 32 or not 2 <= self.plat_cpr_log2 <= 32:
            raise ValueError("bias_cpr_log2 and plat_cpr_log2 must be 2..32")
        if not 0 <= self.bias_index_pos < 1 << self.bias_cpr_log2:
            raise ValueError("bias_index_pos out of range")
        if not 0 <= self.plat_index_pos < 1 << self.plat_cpr_log2:
            raise ValueError("plat_index_pos out of range")
        if self.rlg_cpr < 0 or self.omega_max < 0 or self.alpha < 1:
            raise ValueError("rlg_cpr, omega_max must be >= 0 and alpha >= 1")
        if self.omega_max >= 1 << 62:
            raise ValueError("omega_max must be below 2^62")
        if not 0 < self.plat_step_inc <= PLAT_ONE:
            raise ValueError("plat_step_inc must be 1..2^32 (at most one count per step)")
        if not -(1 << 63) < self.quad_skew < 1 << 63:
            raise ValueError("|quad_skew| must be below 2^63")
        if self.rho_int_bits < 2 or self.theta_int_bits < 0 or self.pi_int_bits < 1:
            raise ValueError("register widths too small")
        if self.plat_cpr_log2 > self.pi_int_bits:
            raise ValueError("pi_int_bits must cover plat_cpr_log2")
        object.__setattr__(self, "ripple", tuple(int(x) for x in self.ripple))
        n = len(self.ripple)
        if n and not (2 <= n <= 4096 and n & (n - 1) == 0):
            raise ValueError("ripple must have a power-of-two length, 2..4096")
        if any(abs(x) >= self.omega_max for x in self.ripple):
            raise ValueError("every ripple offset must be below omega_max in magnitude")

    # --- derived quantities ----------------------------------------------------------------
    @property
    def ripple_log2(self):
        """log2 of the number of ripple sectors (0 without ripple)."""
        return max(0, len(self.ripple).bit_length() - 1)

    def sector(self, theta):
        """Ripple sector of table angle ``theta`` (0 without ripple)."""
        k = self.ripple_log2
        return (theta >> (64 - k)) & ((1 << k) - 1) if k else 0

    def target(self, en, direction, theta):
        """Table target velocity (2^-64 rev per tick) for the drive ``en``, ``direction`` at
        table angle ``theta``."""
        if not en:
            return 0
        v = self.omega_max if direction else -self.omega_max
        return v + self.ripple[self.sector(theta)] if self.ripple else v

    @property
    def bias_count(self):
        """One bias-encoder count, 2^-64 rev."""
        return ONE >> self.bias_cpr_log2

    def bias_position(self, theta):
        """Bias-encoder position (counts, unbounded) of table angle ``theta``."""
        return theta >> (64 - self.bias_cpr_log2)

    def rlg_position(self, rho):
        """RLG position (counts, unbounded) of ``rho``, with the odd boundaries skewed."""
        return 2 * (rho >> 65) + int((rho & ((1 << 65) - 1)) >= ONE + self.quad_skew)

    def rlg_boundary(self, n):
        """``rho`` at which the RLG position reaches ``n`` counts (from below)."""
        return n * ONE + (self.quad_skew if n & 1 else 0)

    def plat_position(self, pi):
        return pi >> 32

    def bias_pins(self, theta):
        """(A, B, Z) levels at table angle ``theta``."""
        pos = self.bias_position(theta)
        mask = (1 << self.bias_cpr_log2) - 1
        return (*channel_levels(pos), int(pos & mask == self.bias_index_pos))

    def rlg_pins(self, rho):
        return channel_levels(self.rlg_position(rho))

    def plat_pins(self, pi):
        pos = self.plat_position(pi)
        mask = (1 << self.plat_cpr_log2) - 1
        return (*channel_levels(pos), int(pos & mask == self.plat_index_pos))

    @property
    def rho0(self):
        return self.theta0 * self.rlg_cpr + self.phi0

    def max_rlg_rate(self, rlg_hold):
        """Largest |omega * rlg_cpr + r| (2^-64 count per tick) the core's RLG filter takes
        without losing edges: successive edges at least ``rlg_hold`` ticks apart."""
        return (ONE - abs(self.quad_skew)) // rlg_hold

    def max_omega(self, bias_hold):
        """Largest omega_max (2^-64 rev per tick) the core's bias filter takes."""
        return self.bias_count // bias_hold


def _wrap(value, width):
    """``value`` as a two's-complement ``width``-bit integer."""
    value &= (1 << width) - 1
    return value - (1 << width) if value >> (width - 1) else value


class InstrumentEmulator(wiring.Component):
    """RLG, bias-table encoder and platform encoder of the instrument, as pins.

    Ports
    -----
    bias_en, bias_dir : In(1)
        Bias motor enable and direction (1 = forward), from the instrument.
    plat_step, plat_dir, plat_en : In(1)
        Platform stepper: a step on each rising edge of ``plat_step`` while ``plat_en``.
    plat_stall : In(1)
        Ignore step pulses (a stalled motor; fault tests).
    rlg_rate : In(signed(rate_width))
        RLG input rate beyond the table's nominal share, 2^-64 count per tick, held.
    rlg_a, rlg_b, bias_a, bias_b, bias_z, plat_a, plat_b, plat_z : Out(1)
        The pins (registered).
    omega : Out(signed(64))
        Table velocity, 2^-64 rev per tick.
    theta_frac : Out(64)
        Table angle within the revolution, 2^-64 rev.
    bias_pos, rlg_pos, plat_pos : Out(signed(32))
        Encoder and RLG positions, counts, modulo 2**32 or the register's integer part
        (``theta_int_bits + bias_cpr_log2``, ``rho_int_bits``, ``pi_int_bits`` bits), whichever
        is smaller.
    """

    def __init__(self, *, params):
        self.params = params
        p = params
        # pin reset values: the levels of the initial state
        init = dict(zip(("bias_a", "bias_b", "bias_z"), p.bias_pins(p.theta0)))
        init.update(zip(("rlg_a", "rlg_b"), p.rlg_pins(p.rho0)))
        init.update(zip(("plat_a", "plat_b", "plat_z"), p.plat_pins(p.pi0)))
        super().__init__({
            "bias_en": In(1), "bias_dir": In(1),
            "plat_step": In(1), "plat_dir": In(1), "plat_en": In(1), "plat_stall": In(1),
            "rlg_rate": In(signed(params.rate_width)),
            **{name: Out(1, init=level) for name, level in init.items()},
            "omega": Out(signed(64)),
            "theta_frac": Out(64),
            "bias_pos": Out(signed(POS_WIDTH)),
            "rlg_pos": Out(signed(POS_WIDTH)),
            "plat_pos": Out(signed(POS_WIDTH)),
        })

    def elaborate(self, platform):
        p = self.params
        m = Module()
        kb, kp = p.bias_cpr_log2, p.plat_cpr_log2
        w_theta = 64 + p.theta_int_bits
        w_rho = 64 + p.rho_int_bits
        w_pi = 32 + p.pi_int_bits
        w_max = p.omega_max * p.rlg_cpr
        w_acc = p.alpha * p.rlg_cpr
        r_max = max((abs(x) for x in p.ripple), default=0)
        w_width = max(w_max + r_max * p.rlg_cpr, w_acc).bit_length() + 2

        theta = Signal(signed(w_theta), init=_wrap(p.theta0, w_theta))
        omega = Signal(signed(64))
        wrate = Signal(signed(w_width))              # omega * rlg_cpr
        rho = Signal(signed(w_rho), init=_wrap(p.rho0, w_rho))
        pi = Signal(signed(w_pi), init=_wrap(p.pi0, w_pi))
        step_prev = Signal()

        # --- table: omega toward its target by at most alpha per tick ---
        target = Signal(signed(64))
        w_target = Signal(signed(w_width))
        diff = Signal(signed(66))
        run = Mux(self.bias_dir, p.omega_max, -p.omega_max)
        w_run = Mux(self.bias_dir, w_max, -w_max)
        if p.ripple:
            # servo ripple: the offset of theta's sector, and that offset times rlg_cpr
            r_off = Signal(signed(64))
            w_off = Signal(signed(w_width))
            with m.Switch(theta[64 - p.ripple_log2:64]):
                for sector, off in enumerate(p.ripple):
                    with m.Case(sector):
                        m.d.comb += [r_off.eq(off), w_off.eq(off * p.rlg_cpr)]
            run, w_run = run + r_off, w_run + w_off
        m.d.comb += [
            target.eq(Mux(self.bias_en, run, 0)),
            w_target.eq(Mux(self.bias_en, w_run, 0)),
            diff.eq(target - omega),
        ]
        with m.If(diff > p.alpha):
            m.d.sync += [omega.eq(omega + p.alpha), wrate.eq(wrate + w_acc)]
        with m.Elif(diff < -p.alpha):
            m.d.sync += [omega.eq(omega - p.alpha), wrate.eq(wrate - w_acc)]
        with m.Else():
            m.d.sync += [omega.eq(target), wrate.eq(w_target)]

        theta_next = Signal(signed(w_theta))
        rho_next = Signal(signed(w_rho))
        pi_next = Signal(signed(w_pi))
        stepping = Signal()
        m.d.comb += [
            theta_next.eq(theta + omega),
            rho_next.eq(rho + wrate + self.rlg_rate),
            stepping.eq(self.plat_step & ~step_prev & self.plat_en & ~self.plat_stall),
            pi_next.eq(pi + Mux(stepping, Mux(self.plat_dir, p.plat_step_inc, -p.plat_step_inc), 0)),
        ]
        m.d.sync += [theta.eq(theta_next), rho.eq(rho_next), pi.eq(pi_next),
                     step_prev.eq(self.plat_step)]

        # --- pins, registered from the next state (reset values: the initial state's) ---
        def quad(u, a_pin, b_pin):
            # u: the position's two low bits; A = u in (1, 2), B = u in (2, 3)
            m.d.sync += [a_pin.eq(u[0] ^ u[1]), b_pin.eq(u[1])]

        bpos = theta_next[64 - kb:]
        quad(bpos[:2], self.bias_a, self.bias_b)
        m.d.sync += self.bias_z.eq(bpos[:kb] == p.bias_index_pos)

        odd = Signal()
        m.d.comb += odd.eq(rho_next[:65] >= ONE + p.quad_skew)
        quad(Cat(odd, rho_next[65]), self.rlg_a, self.rlg_b)

        ppos = pi_next[32:]
        quad(ppos[:2], self.plat_a, self.plat_b)
        m.d.sync += self.plat_z.eq(ppos[:kp] == p.plat_index_pos)

        # --- observation: the state registers (positions wrap to the registers' widths) ---
        rho_odd = Signal()
        m.d.comb += [
            rho_odd.eq(rho[:65] >= ONE + p.quad_skew),
            self.omega.eq(omega),
            self.theta_frac.eq(theta[:64]),
            self.bias_pos.eq(theta.shift_right(64 - kb)),
            self.rlg_pos.eq((rho.shift_right(65) << 1) | rho_odd),
            self.plat_pos.eq(pi.shift_right(32)),
        ]
        return m
