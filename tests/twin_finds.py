"""The twin find the statistical tests repeat over seeds: a fresh simulated board, the bias
started, then the host's east-west fine find with the sensitive axis first at east taken from
the twin's truth (as bench/runs.py and the paper do)."""

import math
from contextlib import contextmanager

from host.procedures import open_session, fine_find

__all__ = ["east_fine_find", "wrapped"]


@contextmanager
def east_fine_find(*, preset, seed, samples, estimator, command, settings=None):
    """Yields ``(session, truth, fine)``, ``fine`` the :class:`host.results.FineFind`; closes
    the board after."""
    s = open_session(sim=True, preset=preset, seed=seed, settings=settings, command=command)
    try:
        b, inst = s.board, s.inst
        b.configure(bias_turns=inst.turns, bias_cpr=inst.bias_cpr, mark_pos=0)
        b.set_platform_profile(inst.profile())
        b.stream(True)
        b.bias_start()
        s.wait_records(3)
        truth = s.truth["true_azimuth"]
        p_east = (math.pi / 2 - truth) % (2 * math.pi)
        yield s, truth, fine_find(s, az0=truth, estimator=estimator, samples=samples, p1=p_east)
    finally:
        s.board.close()


def wrapped(angle):
    """``angle`` (rad) wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi
