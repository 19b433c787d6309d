"""sim.server: loopback-only listening, and the host's socket:// path end to end against the
fake board (identify, registers, records, garbage on the wire, a dropped connection, a fresh
board per client). One client at a time and the twin's state per client: test_server_clients.py."""

import socket

import pytest

from contract.protocol import encode_frame, FrameType
from contract.registers import MAGIC
from host.board import open_board
from host.errors import LinkLost
from sim.doubles.fake_board import FakeBoard
from sim.server import BoardServer, ServeError, check_loopback, parse_listen


@pytest.fixture
def server():
    fakes = []

    def factory():
        fakes.append(FakeBoard(rev_time=0.2))
        return fakes[-1]

    with BoardServer(factory, "127.0.0.1", 0).start() as srv:
        srv.fakes = fakes
        yield srv


@pytest.mark.parametrize("host, bound", [("127.0.0.1", "127.0.0.1"), ("127.8.9.10", "127.8.9.10"),
                                         ("localhost", "127.0.0.1"), ("::1", "::1"),
                                         ("[::1]", "::1")])
def test_loopback_addresses_are_accepted(host, bound):
    assert check_loopback(host) == bound


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.20", "10.0.0.1", "128.0.0.1", "::",
                                  "::ffff:127.0.0.1", "fe80::1", "example.com", "*"])
def test_other_addresses_are_refused(host):
    with pytest.raises(ServeError) as exc:
        check_loopback(host)
    assert "loopback" in str(exc.value)


def test_server_refuses_to_bind_outside_loopback():
    with pytest.raises(ServeError, match="loopback"):
        BoardServer(FakeBoard, "0.0.0.0", 0)


def test_parse_listen():
    assert parse_listen("127.0.0.1:5025") == ("127.0.0.1", 5025)
    assert parse_listen("[::1]:80") == ("::1", 80)
    assert parse_listen("7000") == ("127.0.0.1", 7000)
    for bad in ("0.0.0.0:7000", "127.0.0.1:x", "127.0.0.1:70000", "host"):
        with pytest.raises(ServeError):
            parse_listen(bad)


def test_socket_end_to_end(server):
    board = open_board(server.url)
    assert board.info.magic == MAGIC and board.info.url == server.url
    board.write_reg("BIAS_TURNS", 2)
    assert board.read_reg("BIAS_TURNS") == 2
    board.stream(True)
    board.bias_start()
    recs = board.collect(10, max_idle=5.0)
    assert recs.size >= 10 and board.seq_gaps == 0
    assert list(recs["bias_delta"][:7]) == [0, 16384, 16384, 0, -16384, -16384, 0]
    board.close()


def test_garbage_on_the_wire(server):
    board = open_board(server.url)
    fake = server.fakes[0]
    fake.inject_bytes(b"\x00\xff" * 100 + b"\x7e\x7e\x7d\x7e" + encode_frame(FrameType.READ_DATA, 0, b"\x01"))
    fake.corrupt_responses = 1
    assert board.read_reg("MAGIC") == MAGIC
    c = board.link.counters
    assert c["crc_errors"] == 1 and c["retries"] == 1 and c["framing_errors"] >= 1
    board.close()


def test_dropped_connection_is_link_lost(server):
    board = open_board(server.url)
    server.drop_client()
    with pytest.raises(LinkLost):
        for _ in range(1000):
            board.read_reg("MAGIC")
    board.close()


def test_each_client_gets_a_fresh_board(server):
    """A client's register writes die with its connection: the next client's board is a new
    one from the factory (the next is built as a client leaves)."""
    board = open_board(server.url)
    board.write_reg("PLAT_TARGET", 31337)
    board.close()
    again = open_board(server.url)
    assert again.read_reg("PLAT_TARGET") == 0
    again.close()
    assert server.clients_served == 2 and server.fakes[1] is not server.fakes[0]


def test_server_passes_bytes_unchanged(server):
    """A raw client: the exact response bytes of the link model come back."""
    host, port = server.address
    from contract.protocol import read_command
    with socket.create_connection((host, port), timeout=5) as s:
        s.sendall(read_command(42, 0))
        want = encode_frame(FrameType.READ_DATA, 42, bytes([0, 0, 1]) + MAGIC.to_bytes(4, "little"))
        got = b""
        while len(got) < len(want):
            got += s.recv(4096)
    assert got == want


def test_serve_until_interrupted():
    """serve() blocks, calls on_ready with the URL, and ends quietly on KeyboardInterrupt."""
    import threading
    urls, threads = [], []
    done = threading.Event()

    class Interrupting(FakeBoard):
        def read(self, size):
            if done.is_set():
                raise KeyboardInterrupt
            return super().read(size)

    def client(url):
        urls.append(url)

        def run():
            board = open_board(url)
            assert board.read_reg("MAGIC") == MAGIC
            done.set()
            board.link.transport.write(b"\x7e")          # wake the server's loop
            board.close()
        threads.append(threading.Thread(target=run, daemon=True))
        threads[-1].start()

    from sim.server import serve
    serve(Interrupting, "127.0.0.1", 0, on_ready=client)
    threads[0].join(timeout=5)
    assert done.is_set() and urls[0].startswith("socket://127.0.0.1:")
