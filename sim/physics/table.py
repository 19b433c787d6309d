"""Rate-bias table: parameters, the nominal forward/backward profile, reversal, encoder, ripple.

The nominal sequence: the table turns at ``+rate`` for ``turns`` revolutions from the mark, then
reverses at the mark with constant deceleration ``accel`` (it overshoots the mark by
``rate**2 / (2 accel)`` and is back at the mark at ``-rate`` after ``2 rate / accel``), turns
``turns`` revolutions back, reverses again, and so on. Angles in rad from the mark, time in s.
The encoder reads ``floor(angle * counts_per_rev / 2 pi)`` (angle from the encoder's zero), its
index is high while that position modulo ``counts_per_rev`` equals ``index_pos``.

Servo ripple: the table rate is ``nominal + ripple_amplitude * sin(ripple_harmonic * angle +
ripple_phase)`` (angle from the encoder's zero, the same additive term in both directions; none
while the table is stopped). The twin applies it piecewise constant over ``ripple_sectors`` equal
sectors of the table angle, each sector's value the sector's mean of the sinusoid
(:func:`ripple_sector_rates`), so the time to cross each sector matches the smooth ripple's to
first order in the amplitude.
"""

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["TableParams", "reversal_angle", "reversal_rate", "profile", "ripple_rate",
           "ripple_sector_rates", "encoder_position", "index_high"]

_DEG = math.pi / 180.0


def _f(default, unit):
    return field(default=default, metadata={"unit": unit})


@dataclass(frozen=True)
class TableParams:
    """Bias-table parameters, SI (the preset's units in ``metadata['unit']``)."""
    #: Turning rate Omega_B, rad/s.
    rate: float = _f(180.0 * _DEG, "deg/s")
    #: Revolutions per direction between reversals.
    turns: int = _f(8, "1")
    #: Magnitude of the reversal acceleration, rad/s^2.
    accel: float = _f(5000.0 * _DEG, "deg/s^2")
    #: Encoder lines per revolution (x4: counts_per_rev = 4 lines).
    encoder_lines: int = _f(4096, "1")
    #: Encoder position (counts within a revolution) at which the index is high.
    index_pos: int = _f(0, "count")
    #: Servo ripple: amplitude of the rate ripple, rad/s.
    ripple_amplitude: float = _f(0.0, "deg/s")
    #: Servo ripple: harmonic of the table angle (per revolution).
    ripple_harmonic: int = _f(1, "1")
    #: Servo ripple: phase at the encoder's zero, rad.
    ripple_phase: float = _f(0.0, "deg")
    #: Servo ripple: sectors per revolution of its piecewise-constant model (a power of two,
    #: 4..4096, at least 4 per ripple period).
    ripple_sectors: int = _f(64, "1")

    def __post_init__(self):
        if not (self.rate > 0 and self.accel > 0):
            raise ValueError("table rate and accel must be positive")
        if self.turns < 1 or self.encoder_lines < 1 or self.ripple_harmonic < 1:
            raise ValueError("turns, encoder_lines and ripple_harmonic must be >= 1")
        if not 0 <= self.index_pos < self.counts_per_rev:
            raise ValueError("index_pos must be within one revolution of counts")
        if not 0 <= self.ripple_amplitude < self.rate:
            raise ValueError("ripple_amplitude must be in [0, rate)")
        n = self.ripple_sectors
        if not (4 <= n <= 4096 and n & (n - 1) == 0):
            raise ValueError("ripple_sectors must be a power of two, 4..4096")
        if 4 * self.ripple_harmonic > n:
            raise ValueError("ripple_sectors must be at least 4 per ripple period "
                             "(4 * ripple_harmonic)")

    @property
    def counts_per_rev(self):
        """Encoder counts per revolution (x4)."""
        return 4 * self.encoder_lines

    @property
    def revolution_time(self):
        """Time of one revolution at full rate, s."""
        return 2.0 * math.pi / self.rate

    @property
    def reversal_time(self):
        """Time from leaving the mark at +rate to being back at it at -rate, s."""
        return 2.0 * self.rate / self.accel

    @property
    def overshoot(self):
        """Angle past the mark at which the table stops during a reversal, rad."""
        return self.rate**2 / (2.0 * self.accel)

    @property
    def cycle_time(self):
        """Period of the whole forward/backward sequence, s."""
        return 2.0 * (self.turns * self.revolution_time + self.reversal_time)


def reversal_angle(t, params, *, direction=1):
    """Angle from the mark (rad) at time ``t`` (s) after a reversal starts, 0 <= t <= reversal_time.

    ``direction`` is the sense before the reversal (+1 forward, -1 backward).
    """
    t = np.asarray(t, dtype=float)
    return direction * (params.rate * t - 0.5 * params.accel * t * t)


def reversal_rate(t, params, *, direction=1):
    """Table rate (rad/s) at time ``t`` after a reversal starts."""
    return direction * (params.rate - params.accel * np.asarray(t, dtype=float))


def profile(t, params):
    """Nominal (rate, angle from the mark) at time ``t`` (s), starting at the mark at +rate at t = 0.

    Returns two arrays (rad/s, rad). The angle is the net one (it returns to 0 every half cycle).
    """
    t = np.asarray(t, dtype=float)
    half = params.cycle_time / 2.0
    cruise = params.turns * params.revolution_time
    n = np.floor(t / half)
    sign = np.where(np.remainder(n, 2) == 0, 1.0, -1.0)
    local = t - n * half
    in_cruise = local < cruise
    tr = np.clip(local - cruise, 0.0, params.reversal_time)
    rate = np.where(in_cruise, sign * params.rate, reversal_rate(tr, params, direction=sign))
    base = sign * params.rate * np.minimum(local, cruise)
    # Net angle: forward half cycles end where they started (the mark), so only the local part.
    angle = np.where(in_cruise, base, base + reversal_angle(tr, params, direction=sign))
    angle = np.where(sign > 0, angle, angle + params.turns * 2.0 * math.pi)
    return rate, angle


def ripple_rate(angle, params):
    """Servo rate ripple (rad/s) at table angle ``angle`` (rad from the encoder's zero)."""
    return params.ripple_amplitude * np.sin(params.ripple_harmonic * np.asarray(angle, dtype=float)
                                            + params.ripple_phase)


def ripple_sector_rates(params):
    """Mean servo ripple (rad/s) over each of the ``ripple_sectors`` equal sectors of the table
    angle, sector ``s`` spanning ``[s, s + 1) * 2 pi / ripple_sectors`` from the encoder's zero:
    ``A (cos(h a + phi) - cos(h b + phi)) / (h (b - a))``."""
    n, h = params.ripple_sectors, params.ripple_harmonic
    edges = 2.0 * math.pi * np.arange(n + 1) / n
    c = np.cos(h * edges + params.ripple_phase)
    return params.ripple_amplitude * (c[:-1] - c[1:]) / (h * (edges[1] - edges[0]))


def encoder_position(angle, params):
    """Encoder position (counts, unwrapped integer) at table angle ``angle`` (rad from its zero)."""
    return np.floor(np.asarray(angle, dtype=float) * params.counts_per_rev
                    / (2.0 * math.pi)).astype(np.int64)


def index_high(position, params):
    """Whether the encoder index is high at ``position`` (counts)."""
    return np.remainder(np.asarray(position), params.counts_per_rev) == params.index_pos
