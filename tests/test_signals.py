"""SIGINT and SIGTERM stop ``nf-host find`` whatever started it (issue 17): a real process,
signalled at random moments of a find, with SIGINT inherited ignored (as a shell starts a
script's background job) or not. Every try must end with the signal's exit status (130, 143),
the motion stopped, the data file closed ``interrupted`` with its records, and a message that
says where the data is."""

import os
import random
import signal
import subprocess
import sys
import time

import pytest

from host.datafile import read_datafile

TRIES = 50


def _start(path, *, ignore_sigint):
    def pre():
        os.setsid()             # its own process group, as a supervisor's child
        if ignore_sigint:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    cmd = [sys.executable, "-m", "host", "find", "--sim", "--seed", "3", "--out", str(path)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=pre, text=True)


def _one(tmp_path, i, rng):
    path = tmp_path / f"f{i}.nfr"
    sig = signal.SIGINT if i % 2 else signal.SIGTERM
    p = _start(path, ignore_sigint=bool(i % 4 < 2))
    while not path.exists() and p.poll() is None:      # the find has begun: its file is open
        time.sleep(0.01)
    time.sleep(rng.uniform(0.0, 0.8))
    if p.poll() is not None:
        return None                                    # finished first: not a try
    p.send_signal(sig)
    sent = time.monotonic()
    out, err = p.communicate(timeout=30)
    if read_datafile(path).events[-1].get("reason") == "completed":
        assert p.returncode in (0, 128 + sig)       # the find had done its work: not a try
        return None
    return {"sig": sig, "code": p.returncode, "after": time.monotonic() - sent, "err": err,
            "path": path}


@pytest.mark.slow
def test_signals_stop_a_find_at_random_moments(tmp_path):
    rng = random.Random(17)
    tries, i = [], 0
    while len(tries) < TRIES and i < 3 * TRIES:
        r = _one(tmp_path, i, rng)
        i += 1
        if r is not None:
            tries.append(r)
    assert len(tries) == TRIES
    for r in tries:
        assert r["code"] == 128 + r["sig"], r
        assert f"interrupted ({signal.Signals(r['sig']).name})" in r["err"], r
        data = read_datafile(r["path"])
        assert data.complete and data.events[-1]["reason"] == "interrupted", r
        assert str(r["path"]) in r["err"], r
    slowest = max(r["after"] for r in tries)
    print(f"{TRIES} tries stopped; slowest exit {slowest:.2f} s after its signal")
