"""The paced twin (``nf-host sim-board --realtime``, docs/twin.md §3): board time follows the wall
clock times the speed; a find over TCP against it with the host's real timeouts; the CLI's pace
options and defaults; Ctrl-C stops a paced server."""

import math
import re
import signal
import subprocess
import sys
import time

import pytest

from host import cli
from host.board import open_board
from sim.paced import PacedBoard, paced_factory
from sim.server import BoardServer, ServeError, serve
from sim.twin import board_from_options, make_board

LAT, HEADING = 28.2, 47.25


def _running_twin():
    """A twin with its bias table turning and the record stream on (set up at full speed)."""
    dev = make_board(seed=1)
    board = open_board(device=dev)
    board.configure(bias_turns=2, bias_cpr=16384, mark_pos=0)
    board.stream(True)
    board.bias_start()
    return dev


def _read_for(device, seconds, speed=None):
    """Reads ``device`` for ``seconds`` of wall time: ``(board s, wall s, bytes)``; with a
    ``speed``, checks after every read that the board is not ahead of the wall clock."""
    model = device.model
    tick0, t0, size = model.tick, time.monotonic(), 0
    while True:
        size += len(device.read(4096))
        wall = time.monotonic() - t0
        board = (model.tick - tick0) / model.clock_hz
        if speed is not None:
            assert board <= wall * speed + 0.2, (board, wall)
        if wall >= seconds:
            return board, wall, size


def test_paced_board_follows_the_wall_clock():
    """Side by side over 2 s of reads: the paced twin's board time is the wall time times the
    speed (never ahead of it, and not far behind); the fast one runs far ahead."""
    speed = 2.0
    paced = PacedBoard(_running_twin(), speed=speed)
    board, wall, size = _read_for(paced, 2.0, speed)
    assert size > 0                                    # records came through the pace
    fast_board, fast_wall, _ = _read_for(_running_twin(), 2.0)
    paced_ratio, fast_ratio = board / wall, fast_board / fast_wall
    assert 0.5 * speed <= paced_ratio <= speed * 1.01 + 0.1
    assert fast_ratio > 10 * paced_ratio, (fast_ratio, paced_ratio)
    assert paced.board_time <= paced.wall_time * speed + 0.2


def test_pace_idles_without_spinning_and_restarts_with_the_board():
    """A paced board with nothing to say sleeps instead of running tiny slices (fake clock);
    after a reset (a fresh model, TIMEBASE from 0) the pace starts again from the restart."""
    now = [100.0]
    sleeps = []

    def sleep(s):
        sleeps.append(s)
        now[0] += s

    paced = PacedBoard(make_board(seed=1), speed=4.0, clock=lambda: now[0], sleep=sleep)
    assert paced.read() == b"" and sleeps == [paced.poll]      # at its limit at the start
    assert paced.board_time == pytest.approx(4.0 * paced.poll, abs=1e-6)
    now[0] += 1.0                                              # a second passes unread
    for _ in range(40):
        paced.read()
    assert paced.board_time <= 4.0 * paced.wall_time + 1e-6
    assert paced.board_time == pytest.approx(4.0 * paced.wall_time, abs=0.26)
    paced.reset()
    assert paced.board_time == 0.0 and paced.wall_time == 0.0
    with pytest.raises(ValueError, match="speed > 0"):
        PacedBoard(make_board(seed=1), speed=0)


def test_find_over_tcp_against_a_paced_twin():
    """A short find (N = 8) over socket:// with the host's own timeouts (0.5 s link timeout of
    wall time, board-time waits) against the twin paced at 10x: a sane azimuth, and the find
    took its board seconds / 10 of wall time (a fast twin does it about 60x)."""
    from host import procedures
    speed = 10.0

    def twin():
        return board_from_options(seed=5, latitude=math.radians(LAT), heading=math.radians(HEADING))

    with BoardServer(paced_factory(twin, speed)).start() as srv:
        t0 = time.monotonic()
        res = procedures.find(device=srv.url, latitude=math.radians(LAT), samples=8)
        wall = time.monotonic() - t0
    board = res["find_duration"]
    assert board <= speed * wall + 0.5, (board, wall)             # never ahead of the clock
    assert board >= 0.5 * speed * wall, (board, wall)             # and keeping up with it
    sigma = math.degrees(res["azimuth_sigma"])
    assert 0 < sigma < 120 / 3600
    assert abs((math.degrees(res["azimuth"]) - HEADING + 180) % 360 - 180) < 5 * sigma


def test_records_at_a_boards_pace_over_tcp():
    """At speed 1 the host waits for its records in wall time as on a board: three records
    (marks 2 s apart at the paper table's rate) take seconds, without a link timeout."""
    server = BoardServer(paced_factory(lambda: board_from_options(seed=2), 1.0)).start()
    try:
        board = open_board(server.url)
        board.configure(bias_turns=2, bias_cpr=16384, mark_pos=0)
        board.stream(True)
        board.bias_start()
        t0, start = time.monotonic(), board.board_time()
        recs = board.collect(3)
        wall, span = time.monotonic() - t0, board.board_time() - start
        board.close()
    finally:
        server.close()
    assert recs.size >= 3 and board.link.counts["timeouts"] == 0
    assert span >= 1.0 and span <= wall + 0.2


# --- the command line -----------------------------------------------------------------------

class _Tty:
    """stdout as a terminal."""

    def __init__(self, stream):
        self._stream = stream

    def isatty(self):
        return True

    def __getattr__(self, name):
        return getattr(self._stream, name)


@pytest.fixture
def served(monkeypatch):
    calls = []

    def fake_serve(**kwargs):
        calls.append(kwargs)
        kwargs["ready"]("socket://127.0.0.1:4321")
    import sim.server
    monkeypatch.setattr(sim.server, "serve", fake_serve)
    return calls


@pytest.mark.parametrize("argv, tty, realtime, speed", [
    ([], False, False, 1.0),                     # a pipe, a test, the bench: fast
    ([], True, True, 1.0),                       # a person at a terminal: a board's pace
    (["--fast"], True, False, 1.0),
    (["--realtime"], False, True, 1.0),
    (["--speed", "20"], False, True, 20.0),      # --speed implies --realtime
    (["--realtime", "--speed", "0.5"], True, True, 0.5),
])
def test_pace_options(served, monkeypatch, capsys, argv, tty, realtime, speed):
    if tty:
        monkeypatch.setattr(sys, "stdout", _Tty(sys.stdout))
    assert cli.main(["sim-board", "--port", "0", *argv]) == 0
    kw = served[0]
    assert (kw["realtime"], kw["speed"]) == (realtime, speed)
    line = capsys.readouterr().out
    assert ("board's pace" in line) is realtime and ("as fast as it computes" in line) is not realtime


@pytest.mark.parametrize("argv, message", [
    (["--speed", "0"], "must be a speed factor > 0, not 0"),
    (["--speed", "-3"], "must be a speed factor > 0"),
    (["--speed", "fast"], "not a number: 'fast'"),
    (["--speed", "nan"], "not a finite number"),
    (["--speed", "1e7"], "must be at most 1000000"),
    (["--fast", "--speed", "10"], "it means nothing with --fast"),
    (["--realtime", "--fast"], "not allowed with argument --realtime"),
])
def test_bad_pace_options(served, capsys, argv, message):
    assert cli.main(["sim-board", "--port", "0", *argv]) == cli.EXIT_USAGE == 2
    assert message in capsys.readouterr().err and not served


def test_serve_refuses_a_bad_pace():
    with pytest.raises(ServeError, match="speed > 0"):
        serve(port=0, realtime=True, speed=0)


def test_ctrl_c_stops_a_paced_server():
    """``nf-host sim-board --realtime`` in its own process: a client is served at the board's
    pace, then SIGINT ends the server at once, exit 0."""
    proc = subprocess.Popen([sys.executable, "-m", "host", "sim-board", "--realtime", "--port", "0"],
                            stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()                 # serving ... on URL, at a board's pace ...
        assert "at a board's pace" in line, line
        board = open_board(re.search(r"socket://[\d.]+:\d+", line).group(0))
        t0, start = time.monotonic(), board.board_time()
        time.sleep(0.5)
        span, wall = board.board_time() - start, time.monotonic() - t0
        board.close()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
    assert 0.2 <= span <= wall + 0.2
