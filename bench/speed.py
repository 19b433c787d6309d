"""Speed of the board model: simulated seconds per wall second of one fine find, run alone in
this process before anything else of the bench, and of the runs of the bench itself (the
sweep; all finds), which share the CPUs with each other."""

import time

import numpy as np

from .runs import fine_find_run

__all__ = ["one_find", "of_runs"]


def one_find(*, seed=1, samples=48):
    """One 200-s fine find in this process: board seconds, wall seconds and their ratio."""
    w0 = time.perf_counter()
    r = fine_find_run(seed, samples=samples)
    wall = time.perf_counter() - w0
    return {"board_seconds": r["board_seconds"], "wall_seconds": wall,
            "speed": r["board_seconds"] / wall}


def of_runs(results, *, sweep, wall, jobs):
    """Board seconds per wall second of the sweep (its parts' own wall times, summed) and of all
    runs together (``jobs`` processes, ``wall`` s from first to last)."""
    finds = [r for r in results if "estimators" in r]
    board = sum(r["board_seconds"] for r in finds) + sweep["board_seconds"]
    per_find = [r["board_seconds"] / r["wall_seconds"] for r in finds]
    return {"sweep": {"finds": len(sweep["x"]), "board_seconds": sweep["board_seconds"],
                      "wall_seconds": sweep["wall_seconds"],
                      "speed": sweep["board_seconds"] / sweep["wall_seconds"]},
            "all_runs": {"board_seconds": board, "wall_seconds": wall, "jobs": jobs,
                         "speed": board / wall if wall > 0 else None,
                         "per_process_median": float(np.median(per_find)) if per_find else None}}
