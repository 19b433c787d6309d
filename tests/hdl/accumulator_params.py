"""Parameters of the moving-average accumulator's cocotb bench, in one place for the pytest runner
and the cocotb module."""

#: Random seed of the randomised dwells.
ACC_SEED = 20260404
#: Random dwells played back to back in one simulation (each checked bit for bit).
ACC_RANDOM_DWELLS = 1000
#: Fraction of the random dwells also checked part-way, while busy.
ACC_MID_CHECK_FRACTION = 0.1
#: Fraction of the random dwells given N or M out of range.
ACC_BAD_PARAMS_FRACTION = 0.02
#: Probability of a gap of 1 cycle between strobes (faster than the 2-cycle contract; the
#: pipeline takes one record per cycle) and of the contract's minimum, 2 cycles.
ACC_GAP1_P = 0.1
ACC_GAP2_P = 0.5
#: Bench tests of the registered_operand (ECP5) form only: the host's own read port.
REGISTERED_ONLY = ("host_port_never_stalls",)
