"""The scaled scenario of the gateware-in-the-loop find (tb_find_rtl.py): the host's own find
procedure driving the real board (:class:`hdl.instrument.Instrument`) against the instrument
emulator in Verilator, with the RLG input rate from the twin's physics.

Board and emulator are those of the twin bench (twin_params.py) with a platform the host's
find can drive: a 1 MHz board with a 250 kbit/s UART, a table turning once per 50 ms (256
encoder counts) with a 5 ms ramp, two turns per direction (a bias cycle is 6 samples, about
0.3 s), an RLG of 3000 counts per table revolution, a platform encoder of 1024 counts per
revolution moved one count per motor step (so the encoder reads the platform angle exactly:
the physics' heading and the host's measured platform angle are the same number). The
platform starts on its index, at encoder count 0; the core homes only on entering the index
after start-up, which the find's moves (within counts 0..768) never do, so the platform count
is the encoder position from reset either way, and its zero is the one the truth refers to.

**Scaling.** At 3000 counts per revolution a count is 7.2′ of table angle, and the real Earth
rate would move the RLG by 0.002 count per 50-ms sample. The scaled RLG therefore sees every
input rate (Earth rate, bias, noise) magnified: the host is told a pulse equivalent
:data:`Q_HOST` (rad of input angle per count) such that the horizontal Earth rate
``Omega_e*cos(latitude)`` is :data:`EARTH_COUNTS` counts per second. The table's share stays
3000 counts per revolution. The host then computes with the real Earth rate in rad/s, as on
the real instrument, and the find's geometry (eqs. 1-8) is unchanged.

Rate limits of sim.trajectory (docs/twin.md §1) hold with a wide margin: bias 195 ticks per
count >= bias_hold; RLG at most (0.06 + 0.02) count per tick against (1 - 0.1)/rlg_hold =
0.45; platform steps >= 500 ticks apart.
"""

import math
from dataclasses import replace

import numpy as np

from contract.emulator import ONE, PLAT_ONE
from contract.registers import BoardFlag
from host.session import Instrument
from host.solvers import horizontal_earth_rate
from sim.physics.earth import earth_rate
from sim.physics.noise import AngleRandomWalk
import twin_params

#: System clock (Hz), ticks per table revolution at full speed and of the ramp from rest to
#: full speed: the twin bench's.
CLOCK_HZ, REV_TICKS, RAMP_TICKS = twin_params.CLOCK_HZ, twin_params.REV_TICKS, twin_params.RAMP_TICKS

#: The board: the twin bench's (UART divisor 4), with a build hash of its own.
PARAMS = replace(twin_params.PARAMS, build_hash=0x6669_6E64_0000_0001)
assert PARAMS.board_flags == int(BoardFlag.RTL)

#: The instrument behind the board's pins: the twin bench's, with a platform moved one encoder
#: count per step and its index at count 0 (the platform starts mid-count 0, on the index).
EMU_PARAMS = replace(twin_params.EMU_PARAMS, plat_step_inc=PLAT_ONE, plat_index_pos=0)
PLAT_CPR = 1 << EMU_PARAMS.plat_cpr_log2

#: Site and truth: latitude (rad) and the true azimuth of the platform zero (rad).
LATITUDE = math.radians(28.2)
TRUE_AZIMUTH = math.radians(211.7)
#: Horizontal Earth rate in RLG counts per second (sets the scaling, see the module doc).
EARTH_COUNTS = 20_000.0
#: The host's pulse equivalent, rad of input angle per RLG count.
Q_HOST = horizontal_earth_rate(LATITUDE) / EARTH_COUNTS
#: Gyro: constant bias (rad/s, cancels between the two positions) and angle random walk
#: (rad/sqrt(s)), given in counts: 150 counts/s, 0.6 counts/sqrt(s).
BIAS = 150.0 * Q_HOST
ARW = 0.6 * Q_HOST
#: One physics step (the RLG input rate is constant over it), ticks; and the noise seed.
PHYSICS_TICKS = 1000
SEED = 20260407

#: The host's description of this instrument.
INSTRUMENT = Instrument(q=Q_HOST, rlg_cpr=float(EMU_PARAMS.rlg_cpr),
                        bias_cpr=1 << EMU_PARAMS.bias_cpr_log2, turns=2, plat_cpr=PLAT_CPR,
                        steps_per_count=1.0, move_time=0.3, samples=8, arw=ARW)
#: Samples per fine position (the host rounds to whole bias cycles: 2 cycles of 6 samples).
SAMPLES = 8
#: Without the coarse find the host is given the platform angle that points the sensitive
#: axis east, off by this much (as a coarse find would leave it), rad.
EAST_OFFSET = math.radians(1.3)
EAST_ANGLE = (math.pi / 2 - TRUE_AZIMUTH + EAST_OFFSET) % (2 * math.pi)

#: A read of the host's transport that finds nothing waits this long, ticks (the link gives
#: up on a request after 4 such reads in a row).
IDLE_TICKS = 2000
#: Ticks the bench runs on after the host is done, so that the last records' frames arrive.
DRAIN_TICKS = 20_000


class ScaledPhysics:
    """The RLG input rate per physics step from the twin's physics: Earth rate about the
    sensitive axis at the platform's heading (:func:`sim.physics.earth.earth_rate`), the
    constant bias and an angle random walk (:class:`sim.physics.noise.AngleRandomWalk`),
    turned into counts with :data:`Q_HOST`. The integer rate carries its rounding to the next
    step, so the cumulative input angle is exact to 2^-64 count."""

    def __init__(self, *, seed=SEED):
        self.arw = AngleRandomWalk(ARW, rng=np.random.default_rng(seed))
        self.dt = PHYSICS_TICKS / CLOCK_HZ
        self.target = 0          # cumulative input angle wanted, 2^-64 count
        self.applied = 0         # cumulative input angle of the rates given, 2^-64 count

    @staticmethod
    def heading(plat_pos):
        """Heading of the sensitive axis (rad) at emulator platform-encoder position
        ``plat_pos`` (the core's homed count: the index is at 0). Count ``c`` is the angle
        between the encoder's edges ``c`` and ``c + 1``, edge 0 the index, which
        ``TRUE_AZIMUTH`` is the azimuth of; the emulated platform, which moves a count per
        step, stands in the middle of that interval (as the host takes it:
        host.samples.ENCODER_CENTRE)."""
        return TRUE_AZIMUTH + 2 * math.pi * (plat_pos - EMU_PARAMS.plat_index_pos + 0.5) / PLAT_CPR

    def step(self, plat_pos):
        """The per-tick rate ``r`` (2^-64 count per tick) for the next physics step."""
        h = self.heading(plat_pos)
        angle = (float(earth_rate(latitude=LATITUDE, heading=h)) + BIAS) * self.dt \
            + float(self.arw.angle(self.dt))
        self.target += round(angle / Q_HOST * ONE)
        r = (self.target - self.applied) // PHYSICS_TICKS
        self.applied += r * PHYSICS_TICKS
        return r
