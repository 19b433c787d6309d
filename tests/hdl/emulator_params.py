"""Parameters of the instrument emulator's bench (tb_emulator.py), for runner and bench."""

import dataclasses
import math

from contract.emulator import EmulatorParams, ONE

#: A scaled instrument: 64 bias counts per revolution at 8 ticks per count and a 64-tick
#: acceleration, 150 RLG counts per revolution (about 0.3 count per tick), a skewed RLG readout.
#: The registers have their minimum widths (theta wraps every revolution, rho every 4 counts,
#: pi every platform revolution): the pins must not care.
EMU_PARAMS = EmulatorParams(
    rlg_cpr=150,
    bias_cpr_log2=6,
    bias_index_pos=41,
    omega_max=(ONE >> 6) // 8,
    alpha=(ONE >> 6) // 512 + 12345,
    plat_step_inc=(1 << 31) + 777,
    plat_cpr_log2=5,
    plat_index_pos=3,
    quad_skew=-ONE // 6,
    theta0=-7 * ONE - ONE // 3,
    phi0=123 * ONE + 456,
    pi0=(-37 << 32) + 5,
    theta_int_bits=0,
    rho_int_bits=2,
    pi_int_bits=5,
)

#: The same with a servo-ripple table: 8 sectors of 8 bias counts, a sinusoid of 25 % of
#: omega_max (each sector step takes about 12 ticks at alpha), one sector's offset odd.
EMU_RIPPLE_PARAMS = dataclasses.replace(EMU_PARAMS, ripple=tuple(
    round(0.25 * EMU_PARAMS.omega_max * math.sin(2 * math.pi * (s + 0.5) / 8 + 0.7)) | (s == 5)
    for s in range(8)))

#: Bench length, ticks, and the seed of its random stimulus.
TICKS = 100_000
SEED = 20260405
