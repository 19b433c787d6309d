"""Integer kinematics of the instrument emulator: its units and :class:`EmulatorParams`, one
definition for the emulator gateware (:mod:`hdl.emulator`) and the twin's closed-form state
(:mod:`sim.trajectory`); the semantics are ``docs/twin.md`` section 1."""

from dataclasses import dataclass

from .quadrature import channel_levels

__all__ = ["EmulatorParams", "ONE", "PLAT_ONE"]

#: One revolution (table angle) or one count (RLG), in the 2^-64 units of theta and rho.
ONE = 1 << 64
#: One platform-encoder count in the 2^-32 units of pi.
PLAT_ONE = 1 << 32


@dataclass(frozen=True, kw_only=True)
class EmulatorParams:
    """Elaboration-time parameters of :class:`hdl.emulator.InstrumentEmulator` (all integers)."""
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
