"""sim.server with more than one client: a second connection is refused at once with a busy line
the host turns into NoBoard (exit 3) while the first is served undisturbed, and every client
gets the twin at power-on, whatever the previous client left running."""

import socket
import time

import pytest

from contract.protocol import FLAG, ESC, read_command
from contract.registers import MAGIC
from host.board import open_board
from host.cli import main
from host.errors import NoBoard
from host.transport import SIM_BUSY, SIM_BUSY_LINE
from sim.doubles.fake_board import FakeBoard
from sim.server import BoardServer
from sim.twin import board_from_options

#: Liveness bound on a refusal, s: it is immediate; this only catches a client left waiting.
PROMPT = 2.0


@pytest.fixture
def server():
    with BoardServer(FakeBoard).start() as srv:
        yield srv


def _refused(url):
    """The NoBoard of opening ``url`` and how long it took, s."""
    t0 = time.monotonic()
    with pytest.raises(NoBoard) as exc:
        open_board(url)
    return exc.value, time.monotonic() - t0


def test_busy_line_is_no_frame():
    assert SIM_BUSY_LINE.startswith(SIM_BUSY) and SIM_BUSY_LINE.isascii()
    assert FLAG not in SIM_BUSY_LINE and ESC not in SIM_BUSY_LINE


def test_second_client_is_refused_at_once(server):
    first = open_board(server.url)
    err, took = _refused(server.url)
    assert took < PROMPT
    assert err.exit_code == 3 and "serving another client" in str(err) and server.url in str(err)
    assert "one client at a time" in err.hint
    assert first.read_reg("MAGIC") == MAGIC                 # the first client is undisturbed
    first.write_reg("BIAS_TURNS", 3)
    assert first.read_reg("BIAS_TURNS") == 3
    first.close()
    assert server.clients_refused == 1
    with open_board(server.url) as again:                    # free again once the first left
        assert again.read_reg("MAGIC") == MAGIC
    assert server.clients_served == 2


def test_raw_second_connection_gets_the_busy_line_then_eof(server):
    with socket.create_connection(server.address, timeout=PROMPT) as first, \
            socket.create_connection(server.address, timeout=PROMPT) as second:
        second.sendall(read_command(1, 0))                 # unread by the server: no reset
        got = b""
        while chunk := second.recv(4096):
            got += chunk
        assert got == SIM_BUSY_LINE
        first.sendall(read_command(7, 0))
        assert first.recv(4096)[:1] == bytes([FLAG])      # the first still gets answers


def test_silent_second_connection_gets_the_busy_line_too(server, monkeypatch):
    """A client that sends nothing still gets the line, after BUSY_LINGER s."""
    monkeypatch.setattr("sim.server.BUSY_LINGER", 0.1)
    with socket.create_connection(server.address, timeout=PROMPT), \
            socket.create_connection(server.address, timeout=PROMPT) as second:
        got = b""
        while chunk := second.recv(4096):
            got += chunk
        assert got == SIM_BUSY_LINE


class Firehose(FakeBoard):
    """A board whose reads always bring bytes (idle flags): a client that stops reading holds
    the server in TCP flow control."""

    def read(self, size):
        return super().read(size) or bytes([FLAG]) * size


def test_refused_while_the_first_client_does_not_read():
    with BoardServer(Firehose).start() as srv, \
            socket.create_connection(srv.address, timeout=PROMPT):
        deadline = time.monotonic() + PROMPT
        while srv.clients_served == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.2)                                    # socket buffers fill, sends block
        err, took = _refused(srv.url)
        assert took < PROMPT and err.exit_code == 3


def test_cli_status_against_a_busy_server(server, capsys):
    first = open_board(server.url)
    try:
        code = main(["status", "--device", server.url, "--latitude", "28"])
    finally:
        first.close()
    err = capsys.readouterr().err
    assert code == NoBoard.exit_code == 3
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if "error" in line]
    assert len(lines) == 1 and "serving another client" in lines[0]
    assert any(line.startswith("hint:") for line in err.splitlines())


#: A platform fine enough for the test and quick (as in test_sim_board.py).
FAST_PLATFORM = {"platform.encoder_cpr_log2": "19", "platform.gear_ratio": "180"}


def _twin():
    return board_from_options(seed=5, settings=FAST_PLATFORM)


def _start_state(status):
    """What of a status summary is fixed at power-on (not the clock nor the free-running
    counters of the link)."""
    return {key: status[key] for key in ("core", "bias", "platform", "accumulator", "faults")}


def test_next_client_gets_the_twin_at_power_on():
    """Client 1 leaves the table turning, the platform moved and moving again, records in
    the FIFO and registers changed; client 2 sees what a fresh twin of the same options shows."""
    from host.procedures import Instrument
    fresh = _twin()
    inst = Instrument.from_preset(fresh.model.twin.preset)
    with open_board(device=fresh) as board:
        want = _start_state(board.status())
    with BoardServer(_twin).start() as srv:
        one = open_board(srv.url)
        one.configure(bias_turns=2, bias_cpr=16384, mark_pos=0)
        one.set_platform_profile(inst.profile())
        one.stream(True)
        one.bias_start()
        assert one.collect(3).size >= 3
        assert abs(one.move_platform(inst.plat_cpr // 4, timeout=60) - inst.plat_cpr // 4) <= 1
        one.stream(False)                                  # records go to the FIFO now
        one.move_platform(inst.plat_cpr // 2, timeout=60)
        one.move_platform(0, wait=False)
        left = one.status()
        assert left["bias"]["state"] != "IDLE" and left["platform"]["moving"]
        assert left["core"]["seq"] > 0 and left["core"]["fifo_level"] > 0
        one.close()

        two = open_board(srv.url)
        assert _start_state(two.status()) == want
        assert two.board_time() < left["time_s"]           # its clock started again
        for _ in range(5):                                 # the stream is off: nothing comes
            two.link.poll()
        assert two.link.take_records().size == 0
        two.stream(True)
        two.bias_start()
        assert two.collect(1)["seq"][0] == 0               # records numbered from 0 again
        two.close()
        assert srv.clients_served == 2


@pytest.mark.parametrize("tail, busy", [(SIM_BUSY[5:] + b": x\r\n", True),
                                        (b"\x7e\x01\x02\x7e", False)])
def test_transport_judges_the_first_bytes_as_they_come(tail, busy):
    """Bytes that arrive split: undecided reads bring nothing; the busy line is NoBoard, any
    other bytes (here a prefix of it, then a frame) come through unchanged."""
    from host.transport import open_transport
    with socket.create_server(("127.0.0.1", 0)) as listener:
        transport = open_transport(f"socket://127.0.0.1:{listener.getsockname()[1]}")
        peer, _ = listener.accept()
        with peer:
            peer.sendall(SIM_BUSY[:5])
            assert transport.read(4096) == b""
            peer.sendall(tail)
            deadline = time.monotonic() + PROMPT
            if busy:
                with pytest.raises(NoBoard):
                    while time.monotonic() < deadline:
                        assert transport.read(4096) == b""
            else:
                got = b""
                while len(got) < 5 + len(tail) and time.monotonic() < deadline:
                    got += transport.read(2)
                assert got == SIM_BUSY[:5] + tail
        transport.close()
