"""Homing: the platform turned to its encoder's index before any move, so that its angles are the
instrument's.

The acquisition core zeroes the platform count (PLAT_COUNT) at the first index it sees after
reset and then says so (CORE_STATUS.plat_homed). Until then the count is from wherever the
platform stood at power-on, and the first index crossed in a move would re-zero it in the
middle of a find. So every command that moves the platform calls :func:`home_platform` first:
a board already homed is left as it is; otherwise the platform backs off a little
(:data:`BACKOFF_ANGLE`: the core takes the index on Z's rising edge, so a platform that stands
on its index, where it was parked or powered up, must leave it to see it), then turns forward
up to :data:`SEARCH_REVOLUTIONS`, polling plat_homed; once homed it is stopped (PLAT_STOP) and
waited for until its count stands still. No index in all that: :class:`HomingFailed`, nothing
moved further. Board faults during homing raise as in any move; a board that restarts in a
homing move (its controller idle again: homing runs just after power-on, when the time base
may not yet have gone back) is LinkLost, as in any move.

The start angle (where the platform stood, from its index) is estimated from the moves: a move
that ended settled by its encoder count (exact), a move cut short by the stop from its steps
issued (PLAT_STEPS) times the counts per step, so it is exact to about a count plus the travel
times the error of the steps-per-count ratio (the twin: within 2 counts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

from contract.registers import REGISTERS, Command, FaultBit
from .board_values import board_reset
from .errors import HomingFailed, PlatformFault

if TYPE_CHECKING:
    from .board import Board
    from .session import Session

__all__ = ["Homing", "home_platform", "home_session", "homing_text", "BACKOFF_ANGLE",
           "SEARCH_REVOLUTIONS"]

_TWO_PI = 2 * math.pi
#: How far the platform backs off before it searches forward, rad (0.1°; at least
#: :data:`_MIN_BACKOFF` counts): enough to leave an index it stands on.
BACKOFF_ANGLE = math.radians(0.1)
_MIN_BACKOFF = 4
#: The forward search, platform revolutions past the back-off: one and a margin.
SEARCH_REVOLUTIONS = 1.1
_CORE = REGISTERS["CORE_STATUS"]


@dataclass(frozen=True)
class Homing:
    """What :func:`home_platform` did (board time in s, angles in rad)."""
    homed: bool                 #: a homing move was made (False: the board was homed already)
    start_time: float           #: board time at the start, s
    end_time: float             #: board time at the end, the platform still, s
    duration: float             #: end_time - start_time, s
    steps: int                  #: motor steps the homing moves issued
    travel_angle: float         #: how far the platform turned, back-off and search, rad
    stop_count: int             #: PLAT_COUNT at the end, counts from the index
    #: where the platform stood when homing began, rad in [0, 2*pi) from the index: estimated
    #: from the moves when it homed, its count when it was homed already
    start_angle: float

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Homing:
        """The record of a dict of its fields (a data file's ``homing`` event; others ignored)."""
        return cls(**{f.name: d[f.name] for f in fields(cls)})


def _homed(board: Board) -> bool:
    return bool(_CORE.unpack(board.read_reg("CORE_STATUS"))["plat_homed"])


def _check_platform(board: Board) -> dict[str, Any]:
    """PLAT_STATUS decoded; a motion fault raises as :meth:`Board.wait_settled` does."""
    return board.platform_state_checked(doing=" while homing")


def _poll(board: Board, start: float, timeout: float, what: str) -> None:
    """Let the board run on (FAULT frames raise); PlatformFault after ``timeout`` s."""
    board.link.poll()
    board.check_faults(ignore=0 if board.streaming else FaultBit.RECORD_LOST)
    if board.board_time() - start > timeout:
        raise PlatformFault(f"timed out after {timeout:g} s of board time {what}")


def _move_until_homed(board: Board, counts: int, timeout: float) -> tuple[bool, int | None]:
    """Move ``counts`` (signed) from here until the core is homed (then stopped) or the move has
    settled. Returns (homed, the signed travel in counts by the encoder when the move settled;
    None when it was stopped at the index: the caller takes its steps)."""
    here = board.read_reg("PLAT_COUNT")
    board.move_platform(here + counts, wait=False)
    start = board.board_time()
    while True:
        if _homed(board):
            board.command(Command.PLAT_STOP)
            return True, None
        st = _check_platform(board)
        if st["settled"]:
            return False, board.read_reg("PLAT_COUNT") - here
        if st["state"] == "IDLE":           # only a stop or a reset ends a move there
            raise board_reset("its platform controller is idle in the middle of a homing move")
        _poll(board, start, timeout, "homing the platform")


def _wait_still(board: Board, settle: float, timeout: float) -> int:
    """Wait until the platform is not moving and its count has stood for ``settle`` s; the
    count."""
    start = board.board_time()
    last, since = None, start
    while True:
        moving = _check_platform(board)["moving"]
        count, now = board.read_reg("PLAT_COUNT"), board.board_time()
        if count != last:
            last, since = count, now
        elif not moving and now - since >= settle:
            return count
        _poll(board, start, timeout, "for the platform to stand still after homing")


def home_platform(board: Board, *, counts_per_rev: int, steps_per_count: float,
                  settle: float = 0.2, timeout: float = 120.0) -> Homing:
    """Home the platform to its index unless the board says it is homed (see the module).
    ``counts_per_rev``: platform-encoder counts per revolution; ``steps_per_count``: motor steps
    per count (the board's platform profile must be set, as for :meth:`Board.move_platform`);
    ``settle``: s the count must stand still after the stop; ``timeout``: s of board time per
    move. Returns a :class:`Homing`; HomingFailed if the index never shows."""
    t0 = board.board_time()
    if _homed(board):
        count = board.read_reg("PLAT_COUNT")
        return Homing(homed=False, start_time=t0, end_time=t0, duration=0.0, steps=0,
                      travel_angle=0.0, stop_count=count,
                      start_angle=count % counts_per_rev / counts_per_rev * _TWO_PI)
    backoff = max(_MIN_BACKOFF, math.ceil(BACKOFF_ANGLE / _TWO_PI * counts_per_rev))
    search = math.ceil(SEARCH_REVOLUTIONS * counts_per_rev) + backoff
    travel, distance, steps = 0.0, 0.0, 0
    for counts in (-backoff, search):
        homed, moved = _move_until_homed(board, counts, timeout)
        issued = board.read_reg("PLAT_STEPS")
        steps += issued
        if moved is None:                   # stopped at the index: the steps say how far
            moved = math.copysign(issued / steps_per_count, counts)
        travel += moved
        distance += abs(moved)
        if homed:
            break
    else:
        board.command(Command.PLAT_STOP)
        raise HomingFailed(
            f"the platform's index was not seen in {distance / counts_per_rev * 360:.1f}° of "
            f"travel ({SEARCH_REVOLUTIONS:g} revolutions forward): the platform is not homed, "
            "so its angles would be wrong; it was stopped and not moved further")
    count = _wait_still(board, settle, timeout)
    t1 = board.board_time()
    start = (count - travel) % counts_per_rev
    return Homing(homed=True, start_time=t0, end_time=t1, duration=t1 - t0, steps=steps,
                  travel_angle=distance / counts_per_rev * _TWO_PI, stop_count=count,
                  start_angle=start / counts_per_rev * _TWO_PI)


def home_session(session: Session) -> Homing:
    """:func:`home_platform` on a session's board (its platform profile set), with the
    instrument's counts; the ``homing`` event in the data file and the log."""
    inst = session.inst
    session.phase = "homing the platform"
    h = home_platform(session.board, counts_per_rev=inst.plat_cpr,
                      steps_per_count=inst.steps_per_count, settle=inst.profile().settle,
                      timeout=inst.profile().timeout + 10.0)
    session.event("homing", **h.to_dict())
    return h


def homing_text(h: dict[str, Any]) -> str:
    """The report's line of a homing record (a :meth:`Homing.to_dict`)."""
    if not h.get("homed"):
        return "homing: already homed"
    start = round(math.degrees(h["start_angle"]), 1) % 360      # 359.97° is 0.0°, not 360.0°
    return (f"homing: index found after {math.degrees(h['travel_angle']):.1f}° of travel in "
            f"{h['duration']:.1f} s; the platform had stood {start:.1f}° from it")
