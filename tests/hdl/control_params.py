"""Parameters of the bias-sequencer and platform-motion benches, in one place for the pytest
runners and the cocotb modules. Times are ticks of the bench clock, scaled down from the real
instrument so that many revolutions and whole moves fit in a short run."""

# --- bias sequencer ---------------------------------------------------------------------------

#: Reset value of the reversal counter: it wraps after the third reversal.
SEQ_REVERSALS_INIT = (1 << 16) - 3
#: Bias-table model: ticks per revolution at full speed, ticks from rest to full speed (and from
#: full speed forward to rest when reversing, as the real 5000 deg/s**2 at 180 deg/s), ticks to
#: coast down from full speed with the motor off, and the table's phase (revolutions past a mark)
#: at power-up.
TABLE_REV_TICKS = 240
TABLE_RAMP_TICKS = 24
TABLE_COAST_TICKS = 150
TABLE_START_PHASE = 0.35
#: Position units per revolution of the table model (integer kinematics).
TABLE_UNITS = 1 << 20
#: Turns per direction of the main sequencer tests, and the mark timeout: above the longest
#: interval between marks in normal running (start from rest: ramp plus one revolution).
SEQ_TURNS = 3
SEQ_MARK_TIMEOUT = 400
#: Bias cycles (forward + backward) the reversal tests run for.
SEQ_CYCLES = 3

# --- platform motion --------------------------------------------------------------------------

#: The controller as the bench builds it: 4-tick step pulses (velocity cap: a step per 8 ticks)
#: and 8 fractional bits of the ramp.
MOT_STEP_WIDTH = 4
MOT_ACCEL_FRAC = 8
#: Cruise: a step every 24 ticks; approach and start: every 96 ticks; ramp between them in about
#: 1500 ticks.
MOT_V_MAX = (1 << 32) // 24
MOT_V_APPROACH = (1 << 32) // 96
MOT_RAMP_TICKS = 1500
MOT_ACCEL = ((MOT_V_MAX - MOT_V_APPROACH) << MOT_ACCEL_FRAC) // MOT_RAMP_TICKS
#: Nominal gear + encoder ratio (encoder counts per step), what the host plans the main move with.
MOT_COUNTS_PER_STEP = 3
#: Tolerance (counts), settling dwell, timeout (ticks), steps allowed without encoder change.
MOT_TOLERANCE = 2
MOT_SETTLE_TICKS = 200
MOT_TIMEOUT_TICKS = 40_000
MOT_FOLLOW_STEPS = 6
#: Stepper + encoder model: ticks from a step's rising edge to the encoder count changing.
MOT_LATENCY = 3
#: Steps of the standard move.
MOT_MOVE_STEPS = 400
