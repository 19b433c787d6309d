"""The scaled scenario of the twin bench (tb_twin.py): the real board against the instrument
emulator in Verilator, and the board model on the same inputs. One place for runner, bench and
the model's replay.

A 1 MHz board with a 250 kbit/s UART, a table turning once per 50 ms (256 encoder counts,
a count every ~195 ticks) with a 5 ms ramp, an RLG of 3000 counts per table revolution (a count
every ~17 ticks, ideal quadrature shifted by a tenth of a count), two turns per direction and a
short platform move across its index, one accumulator dwell, a stop and restart of the bias: about 35 records with reversals in 1.45 s
of board time.
The rate limits of sim.trajectory hold with a wide margin (bias: 195 >= bias_hold ticks per
count; RLG: 17 >= rlg_hold; platform: a step every >= 400 ticks).
"""

from contract.emulator import EmulatorParams, ONE, PLAT_ONE
from hdl.instrument import InstrumentParams
from contract.params import CoreParams

#: System clock, Hz.
CLOCK_HZ = 1_000_000
#: Ticks per table revolution at full speed, and of the ramp from rest to full speed.
REV_TICKS = 50_000
RAMP_TICKS = 5_000

#: The board (divisor 4: four clock cycles per UART bit).
PARAMS = InstrumentParams(
    clock_hz=CLOCK_HZ,
    baud=CLOCK_HZ // 4,
    core=CoreParams(rlg_hold=2, bias_hold=4, plat_hold=4, fifo_depth=8),
    step_width=8,
    board_flags=2,                     # BoardFlag.RTL
    build_hash=0x7477_696E_0000_0005,
)

_OMEGA_MAX = ONE // REV_TICKS
#: The instrument behind the board's pins.
EMU_PARAMS = EmulatorParams(
    rlg_cpr=3000,
    bias_cpr_log2=8,
    bias_index_pos=100,
    omega_max=_OMEGA_MAX,
    alpha=_OMEGA_MAX // RAMP_TICKS,
    plat_step_inc=PLAT_ONE // 2,       # two steps per platform-encoder count
    plat_cpr_log2=10,
    plat_index_pos=20,
    quad_skew=ONE // 10,
    theta0=ONE // 3 + 12345,
    phi0=ONE // 7,
    pi0=PLAT_ONE // 2,
)

#: Host configuration, written over the UART before the start.
BIAS_CPR = 1 << EMU_PARAMS.bias_cpr_log2
MARK_POS = 37
BIAS_TURNS = 2
BIAS_MARK_TIMEOUT = 3 * REV_TICKS
PLATFORM = {
    "PLAT_TARGET": 60,                  # counts from the index (the move crosses it at 20)
    "PLAT_MOVE_STEPS": 170,             # overshoots: the approach steps back
    "PLAT_V_MAX": (1 << 32) // 400,     # a step every 400 ticks at cruise
    "PLAT_V_APPROACH": (1 << 32) // 2000,
    "PLAT_ACCEL": (1 << 48) // 400 // 4000,   # 4000 ticks to cruise
    "PLAT_TOLERANCE": 1,
    "PLAT_SETTLE": 2000,
    "PLAT_TIMEOUT": 400_000,
    "PLAT_FOLLOW_STEPS": 50,
}
#: The platform move starts when this many records have arrived.
PLAT_GO_AFTER = 6
#: Moving-average accumulator: a dwell of ACC_N samples, started when ACC_START_AFTER records
#: have arrived; ACC_K = RLG counts per revolution, 16 fractional bits.
ACC = {"ACC_N": 8, "ACC_M": 3, "ACC_K": EMU_PARAMS.rlg_cpr << 16}
ACC_START_AFTER = 12
#: The bias is stopped STOP_DELAY ticks after the STOP_AFTER-th record has arrived (on a
#: backward leg, mid-revolution) and started again (forward) RESTART_TICKS later.
STOP_AFTER = 29
STOP_DELAY = REV_TICKS // 2
RESTART_TICKS = 40_000
ACC_RESULTS = ("ACC_STATUS", "ACC_FIRST_SEQ", "ACC_SUM_A", "ACC_SUM_D", "ACC_START_A",
               "ACC_END_A", "ACC_START_D", "ACC_END_D")

#: RLG input rate: one change per physics step, a constant plus a seeded random walk (2^-64
#: count per tick; the table's share is ~0.06 count per tick, the limit ~0.45).
PHYSICS_TICKS = 1000
RATE_BASE = ONE // 1000
RATE_WALK = ONE // 40_000
RATE_SEED = 20260406

#: Bench length: the model is compared on the records latched before END_TICK.
END_TICK = 1_450_000
#: Ticks the bench runs on after END_TICK so that the frames of those records arrive.
DRAIN_TICKS = 20_000


def rate_schedule(end_tick=END_TICK + DRAIN_TICKS):
    """``[(tick, r)]``: the RLG input rate ``r`` (2^-64 count per tick) from cycle ``tick`` on,
    one value per physics step from tick PHYSICS_TICKS (rate 0 before: the core's start-up sees
    no RLG motion)."""
    import random
    rng = random.Random(RATE_SEED)
    out, walk = [], 0
    for tick in range(PHYSICS_TICKS, end_tick, PHYSICS_TICKS):
        walk += rng.randint(-RATE_WALK, RATE_WALK)
        out.append((tick, RATE_BASE + walk))
    return out
