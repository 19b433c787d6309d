"""States and fault-cause bits of the bias sequencer and the platform motion controller, as the
gateware shows them in its status registers and records."""

import enum

__all__ = ["SeqState", "SEQ_CAUSE_TIMEOUT", "SEQ_CAUSE_ESTOP", "SEQ_CAUSE_DRIVE",
           "MotionState", "MOT_CAUSE_TIMEOUT", "MOT_CAUSE_FOLLOW", "MOT_CAUSE_ESTOP",
           "MOT_CAUSE_DRIVE"]


class SeqState(enum.IntEnum):
    """State of the bias sequencer (:class:`hdl.sequencer.BiasSequencer`; 3 bits, also copied
    into each record)."""
    IDLE = 0
    FORWARD = 1
    BACKWARD = 2
    FAULT = 7


#: Bias sequencer ``fault_cause`` bits (BIAS_STATUS ``fault_cause``).
SEQ_CAUSE_TIMEOUT = 1 << 0      #: no mark within BIAS_MARK_TIMEOUT
SEQ_CAUSE_ESTOP = 1 << 1        #: e-stop input active
SEQ_CAUSE_DRIVE = 1 << 2        #: bias drive-fault input active


class MotionState(enum.IntEnum):
    """State of the platform motion controller (:class:`hdl.motion.PlatformMotion`; 3 bits)."""
    IDLE = 0
    ACCEL = 1
    CRUISE = 2
    DECEL = 3
    APPROACH = 4
    SETTLING = 5
    DONE = 6
    FAULT = 7


#: Platform motion ``fault_cause`` bits (PLAT_STATUS ``fault_cause``).
MOT_CAUSE_TIMEOUT = 1 << 0      #: not settled within PLAT_TIMEOUT
MOT_CAUSE_FOLLOW = 1 << 1       #: PLAT_FOLLOW_STEPS steps without an encoder change
MOT_CAUSE_ESTOP = 1 << 2        #: e-stop input active
MOT_CAUSE_DRIVE = 1 << 3        #: platform drive-fault input active
