"""Parameters of the per-block cocotb benches (conditioning, quadrature decoder, time base), in
one place for the pytest runners and the cocotb modules."""

#: Lanes of the conditioning bench, all in one design (one Verilator build) and driven at once:
#: ``(name, hold, synchronized)``: a LineConditioner (2-FF synchronizer + filter) when
#: ``synchronized``, else a bare GlitchFilter. Ports ``pin_<name>`` / ``o_<name>``.
COND_LANES = (("h1", 1, True), ("h3", 3, True), ("h8", 8, True), ("gf3", 3, False))
#: Random seed and size (level segments) of the randomised conditioner test.
COND_SEED = 20260101
COND_RANDOM_SEGMENTS = 1500

#: The quadrature decoder as its bench builds it: a narrow count starting just below the signed
#: maximum (wraps after a few counts up), and a 4-bit error counter that wraps on the third error.
QUAD_WIDTH = 8
QUAD_INIT = (1 << (QUAD_WIDTH - 1)) - 5
QUAD_ERROR_WIDTH = 4
QUAD_ERRORS_INIT = (1 << QUAD_ERROR_WIDTH) - 3
#: Random seed of the randomised decoder test, its length in steps of the clean random walk
#: (phase 1) and in cycles of fully random inputs (phase 2).
QUAD_SEED = 20260202
QUAD_RANDOM_STEPS = 6_000
QUAD_RANDOM_CYCLES = 12_000

#: The time base as its bench builds it: full width, wrapping 400 000 cycles after reset.
TB_WIDTH = 64
TB_INIT = (1 << TB_WIDTH) - 400_000
#: Length of the long time-base run (cycles), crossed in ``await Timer`` jumps.
TB_LONG_CYCLES = 1_000_000
TB_SEED = 20260303

#: The register file's counters bench (hdl.regfile ``counters``, the instrument's set): each
#: counter starts this far below its wrap (its 16-bit fields likewise), so that the random run
#: carries from the low half into the high half many times.
COUNT_BELOW_WRAP = 40
#: Random seed and length (cycles) of the randomised counters test, and the chance per cycle of
#: a strobe (once its spacing allows one) and of a bus operation (once seven cycles apart).
COUNT_SEED = 20261221
COUNT_CYCLES = 24_000
COUNT_STROBE_P = 0.3
COUNT_BUS_P = 0.5
