"""Parameters of the gateware benches, in one place for the pytest runners and the cocotb modules."""

from contract.params import CoreParams

#: The acquisition core as the core bench builds it: short filters so that many revolutions fit
#: in a short run, a small FIFO, and every counter starting near its wrap-around.
CORE_PARAMS = CoreParams(
    rlg_hold=2,
    bias_hold=3,
    plat_hold=3,
    fifo_depth=8,
    timebase_init=(1 << 64) - 150_000,     # wraps 1.5 ms into the run
    rlg_init=(1 << 31) - 100,              # signed overflow after 100 net counts up
    bias_init=(1 << 31) - 300,             # wraps within the first revolutions
    plat_init=-(1 << 31) + 5,              # wraps on the first steps down
    seq_init=(1 << 32) - 40,               # sequence number wraps after 40 marks
    lost_init=(1 << 32) - 2,               # loss counter wraps on the third loss
    errors_init=(1 << 16) - 2,             # illegal-transition counters wrap on the third
)

#: Bias-encoder counts per revolution and mark position used by the core bench (not a power of
#: two, so the phase wrap is exercised).
BIAS_CPR = 40
MARK_POS = 17

#: Random seed of the randomised core bench, and its size in RLG edges.
SEED = 20261213
RANDOM_RLG_EDGES = 100_000
