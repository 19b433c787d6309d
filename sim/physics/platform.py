"""Platform (azimuth turntable): steps to angle, encoder, graduation error, settling, heading.

The platform angle ``a`` (rad) is the one its encoder indicates, counted from the encoder's index
(the platform's zero direction, the instrument reference). The sensitive axis points at

    heading(t) = zero_azimuth + a + graduation_error(a) + settling(t)

where ``graduation_error`` (true minus indicated angle) is a sum of harmonics of ``a`` and the
settling term is a damped oscillation started at the end of the last move before ``t``.
"""

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["PlatformParams", "PlatformModel"]

_ARCSEC = math.pi / 648000.0


def _f(default, unit, **kw):
    return field(default=default, metadata={"unit": unit}, **kw)


@dataclass(frozen=True)
class PlatformParams:
    """Platform parameters, SI (the preset's units in ``metadata['unit']``)."""
    #: Full steps per motor revolution.
    motor_steps: int = _f(200, "1")
    #: Microsteps per full step.
    microsteps: int = _f(16, "1")
    #: Reduction gear, motor revolutions per platform revolution.
    gear_ratio: float = _f(90.0, "1")
    #: log2 of the encoder's counts per revolution (21: 2^21 counts, 0.62 arc-seconds).
    encoder_cpr_log2: int = _f(21, "1")
    #: Encoder position (counts within a revolution) at which the index is high.
    index_pos: int = _f(0, "count")
    #: Platform angle from the index at power-on, rad, in the direction the encoder counts up
    #: (0: standing on the index, which the core does not take as seen: it homes on the index's
    #: rising edge after start-up).
    start_angle: float = _f(0.0, "deg")
    #: Graduation error harmonics as (harmonic, amplitude rad, phase rad):
    #: error(a) = sum amplitude * sin(harmonic * a + phase).
    graduation: tuple = _f((), "harmonics")
    #: Settling: initial amplitude of the damped oscillation after a move, rad.
    settle_amplitude: float = _f(0.0, "arcsec")
    #: Settling: decay time constant, s.
    settle_time_constant: float = _f(0.2, "s")
    #: Settling: oscillation frequency, Hz.
    settle_frequency: float = _f(5.0, "Hz")

    def __post_init__(self):
        if self.motor_steps < 1 or self.microsteps < 1 or not self.gear_ratio > 0:
            raise ValueError("motor_steps, microsteps and gear_ratio must be positive")
        if not 1 <= self.encoder_cpr_log2 <= 30:
            raise ValueError("encoder_cpr_log2 must be 1..30")
        if not 0 <= self.index_pos < self.counts_per_rev:
            raise ValueError("index_pos must be within one revolution of counts")
        if not 0.0 <= self.start_angle <= 2.0 * math.pi + 1e-12:
            raise ValueError("start_angle must be within 0 .. 360 degrees")
        if not (self.settle_time_constant > 0 and self.settle_frequency >= 0):
            raise ValueError("settle_time_constant must be > 0 and settle_frequency >= 0")
        grad = tuple(tuple(float(x) for x in h) for h in self.graduation)
        if any(len(h) != 3 or h[0] < 1 or h[0] != int(h[0]) for h in grad):
            raise ValueError("graduation entries are (harmonic >= 1 integer, amplitude, phase)")
        object.__setattr__(self, "graduation", grad)

    @property
    def steps_per_rev(self):
        """Microsteps per platform revolution."""
        return self.motor_steps * self.microsteps * self.gear_ratio

    @property
    def counts_per_rev(self):
        """Encoder counts per platform revolution."""
        return 1 << self.encoder_cpr_log2

    @property
    def start_counts(self):
        """The power-on position, encoder counts from the index (``start_angle``), in
        [0, counts per revolution)."""
        return self.start_angle / (2.0 * math.pi) * self.counts_per_rev % self.counts_per_rev

    @property
    def counts_per_step(self):
        """Encoder counts per microstep (the emulator's plat_step_inc is this times 2^32)."""
        return self.counts_per_rev / self.steps_per_rev


class PlatformModel:
    """Platform kinematics and pointing; ``zero_azimuth`` (rad) is the true azimuth of angle 0."""

    def __init__(self, params, *, zero_azimuth):
        self.params = params
        self.zero_azimuth = float(zero_azimuth)

    def steps_to_angle(self, steps):
        """Platform angle (rad) after ``steps`` net microsteps from the zero."""
        return np.asarray(steps, dtype=float) * (2.0 * math.pi / self.params.steps_per_rev)

    def angle_to_steps(self, angle):
        """Nearest whole number of microsteps for platform angle ``angle`` (rad)."""
        return np.rint(np.asarray(angle, dtype=float) * self.params.steps_per_rev
                       / (2.0 * math.pi)).astype(np.int64)

    def encoder_position(self, angle):
        """Raw encoder position (counts, unwrapped): ``floor(angle cpr / 2 pi) + index_pos``."""
        return (np.floor(np.asarray(angle, dtype=float) * self.params.counts_per_rev
                         / (2.0 * math.pi)).astype(np.int64) + self.params.index_pos)

    def counts_to_angle(self, counts):
        """Platform angle (rad) at raw encoder position ``counts`` (may be fractional)."""
        return ((np.asarray(counts, dtype=float) - self.params.index_pos)
                * (2.0 * math.pi / self.params.counts_per_rev))

    def index_high(self, position):
        """Whether the index is high at raw encoder ``position``."""
        return np.remainder(np.asarray(position), self.params.counts_per_rev) == self.params.index_pos

    def graduation_error(self, angle):
        """True minus indicated platform angle (rad) at indicated ``angle`` (rad)."""
        a = np.asarray(angle, dtype=float)
        err = np.zeros(a.shape)
        for harmonic, amplitude, phase in self.params.graduation:
            err = err + amplitude * np.sin(harmonic * a + phase)
        return err

    def settling(self, t, move_ends, move_dirs=None):
        """Settling term (rad) at times ``t`` (s) after moves ending at ``move_ends`` (s, sorted).

        The last move that ended at or before ``t`` rings as
        ``dir * A exp(-dt / tau) cos(2 pi f dt)``; ``move_dirs`` (+1 / -1 per move, default +1)
        give its sign. Zero before the first move end.
        """
        p = self.params
        t = np.asarray(t, dtype=float)
        ends = np.asarray(move_ends, dtype=float)
        if ends.size == 0 or p.settle_amplitude == 0.0:
            return np.zeros(t.shape)
        dirs = np.ones(ends.size) if move_dirs is None else np.asarray(move_dirs, dtype=float)
        last = np.searchsorted(ends, t, side="right") - 1
        since = np.where(last >= 0, t - ends[np.maximum(last, 0)], 0.0)   # exp() of no
                                                                           # negative age
        ring = (dirs[np.maximum(last, 0)] * p.settle_amplitude * np.exp(-since / p.settle_time_constant)
                * np.cos(2.0 * math.pi * p.settle_frequency * since))
        return np.where(last >= 0, ring, 0.0)

    def heading(self, t, angle, move_ends=(), move_dirs=None):
        """True heading of the sensitive axis (rad in [0, 2 pi)) at times ``t``, platform ``angle``."""
        a = np.asarray(angle, dtype=float)
        h = self.zero_azimuth + a + self.graduation_error(a) + self.settling(t, move_ends, move_dirs)
        return np.remainder(h, 2.0 * math.pi)
