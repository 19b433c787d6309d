"""TCP server for a byte device (``docs/twin.md`` §3): ``nf-host sim-board --listen
127.0.0.1:PORT`` serves the board model so that the host opens it as ``socket://127.0.0.1:PORT``.

Loopback only (127.0.0.0/8 and ::1; ``localhost`` means 127.0.0.1): the board model is a test
fixture with no authentication, so any other address is refused with :class:`ServeError`
(``nf-host sim-board``: a usage error, exit 2). Bytes are passed through unchanged, nothing is
evaluated or unpickled.

One client at a time: a connection made while a client is served is answered
:data:`contract.protocol.SIM_BUSY_LINE` as soon as it sends its first bytes (the host's first
command) and closed; the host's ``socket://`` transport turns the line into
:class:`host.errors.NoBoard` (exit 3). The client being served is not disturbed.
Each client gets a board of its own, fresh from ``device_factory()`` (same preset, seed and
settings: the state at power-on), so nothing of one session (bias table or platform running,
stream on, FIFO contents, registers) reaches the next. The next board is built as a client leaves,
so that a new client's first command is answered at once.

The serving loop hands what the client sent to ``device.write`` and sends back what
``device.read`` returns; a simulated board advances inside ``read``, so the model runs as fast as
the loop calls it, held back only by TCP flow control when the client stops reading (the loop then
waits for the client, still refusing other connections). That is the fast mode (tests, the bench).
Paced (``serve(realtime=True, speed=...)``, ``nf-host sim-board --realtime``), each board is a
:class:`sim.paced.PacedBoard`: its board time follows the wall clock since the client's first
bytes, times ``speed``, so the host meets a board that sends its records at a board's pace.
"""

import ipaddress
import logging
import select
import socket
import threading
import time

from contract.protocol import SIM_BUSY_LINE

_log = logging.getLogger("sim.server")

__all__ = ["serve", "BoardServer", "check_loopback", "parse_listen", "ServeError"]

#: Bytes asked of the device per read, and received from the client per recv.
CHUNK = 4096
#: Longest a refused connection waits for the client's first bytes, and then for the client to
#: close after the busy line, s (closing with its bytes unread would send a reset that can beat
#: the line).
BUSY_LINGER = 2.0


class ServeError(ValueError):
    """The board cannot be served as asked (an address, a preset): ``nf-host sim-board`` reports
    it as a usage error (exit code 2) with ``hint``."""

    def __init__(self, message, *, hint=None):
        super().__init__(message)
        self.hint = hint


def check_loopback(host):
    """The address to bind for ``host`` if it is a loopback address, else ServeError."""
    name = "127.0.0.1" if host in ("localhost", "") else host.strip("[]")
    try:
        addr = ipaddress.ip_address(name)
    except ValueError:
        raise ServeError(f"the simulated board listens on a loopback address only "
                         f"(127.0.0.0/8 or ::1), not {host!r}") from None
    if not addr.is_loopback or (addr.version == 6 and addr.ipv4_mapped is not None):
        raise ServeError(f"refusing to serve the simulated board on {host}: it has no "
                         "authentication, so only loopback addresses (127.0.0.0/8, ::1) are allowed",
                         hint="use --listen 127.0.0.1:PORT and, for a remote host, an SSH tunnel")
    return str(addr)


def parse_listen(text):
    """``(host, port)`` from ``HOST:PORT``, ``[::1]:PORT`` or ``PORT``; checked for loopback."""
    text = text.strip()
    if text.isdigit():
        host, port = "127.0.0.1", text
    elif text.startswith("["):
        host, _, port = text[1:].partition("]:")
    else:
        host, _, port = text.rpartition(":")
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ServeError(f"--listen wants HOST:PORT, not {text!r}")
    return check_loopback(host), int(port)


class BoardServer:
    """A listening socket serving one client at a time, each with a fresh device from
    ``device_factory()``; ``start()`` runs it in a thread (tests), ``serve_forever()`` in the
    caller's. ``clients_served`` and ``clients_refused`` count connections."""

    def __init__(self, device_factory, host="127.0.0.1", port=0):
        addr = check_loopback(host)
        family = socket.AF_INET6 if ":" in addr else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((addr, port))
        except OSError:
            self.sock.close()
            raise
        self.sock.listen(8)
        self.sock.setblocking(False)       # a connection gone between select and accept: no hang
        self.device_factory = device_factory
        self.device = None                 # the board of the current (or next) client
        self.clients_served = 0
        self.clients_refused = 0
        self._stop = threading.Event()
        self._drop = threading.Event()
        self._thread = None

    @property
    def address(self):
        """(host, port) actually bound."""
        return self.sock.getsockname()[:2]

    @property
    def url(self):
        host, port = self.address
        return f"socket://{'[' + host + ']' if ':' in host else host}:{port}"

    def start(self):
        self._thread = threading.Thread(target=self.serve_forever, name="sim-board", daemon=True)
        self._thread.start()
        return self

    def drop_client(self):
        """Close the current client's connection (a dropped link, for tests)."""
        self._drop.set()

    def close(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def serve_forever(self):
        if self.device is None:
            self.device = self.device_factory()
        while not self._stop.is_set():
            ready, _, _ = select.select([self.sock], [], [], 0.05)
            if not ready:
                continue
            try:
                client, _ = self.sock.accept()
            except OSError:
                continue
            self.clients_served += 1
            self._drop.clear()
            try:
                with client:
                    client.setblocking(False)
                    client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    self._serve_client(client, self.device)
            finally:
                self._retire(self.device)
                self.device = None
            if not self._stop.is_set():
                self.device = self.device_factory()   # the next client's board, at power-on

    @staticmethod
    def _retire(device):
        close = getattr(device, "close", None)
        if close is not None:
            close()

    def _serve_client(self, client, device):
        while not self._stop.is_set() and not self._drop.is_set():
            readable, _, _ = select.select([client, self.sock], [], [], 0)
            if client in readable:
                try:
                    data = client.recv(CHUNK)
                except BlockingIOError:
                    data = None
                except OSError:
                    return
                if data == b"":
                    return                           # the client hung up
                if data:
                    device.write(data)
            elif self.sock in readable:
                # refused only when the client has nothing pending, so a client that has just
                # hung up is seen to go before the next connection is judged
                self._refuse()
            out = device.read(CHUNK)
            if out:
                if not self._send(client, out):
                    return
            elif not readable:
                # nothing either way: wait for the client or a new connection
                select.select([client, self.sock], [], [], 0.002)

    def _send(self, client, data):
        """Send ``data`` to the client, refusing new connections while TCP flow control holds
        it back; False if the client went away or the server is stopping."""
        view = memoryview(data)
        while view:
            if self._stop.is_set() or self._drop.is_set():
                return False
            readable, writable, _ = select.select([self.sock], [client], [], 0.05)
            if readable:
                self._refuse()
            if writable:
                try:
                    view = view[client.send(view):]
                except BlockingIOError:
                    pass
                except OSError:
                    return False
        return True

    def _refuse(self):
        """Accept a connection made while a client is served and answer it busy (in a thread of
        its own, so the client being served does not wait)."""
        try:
            conn, peer = self.sock.accept()
        except OSError:
            return
        self.clients_refused += 1
        _log.info("refused %s: serving another client", peer[:2])
        threading.Thread(target=_answer_busy, args=(conn,), name="sim-board-busy",
                         daemon=True).start()


def _answer_busy(conn):
    """Send the busy line once the client has sent its first bytes (pyserial's socket:// drops
    what arrives while it opens, and the host writes a command before it reads) or after
    BUSY_LINGER s of silence; then close once the client has closed (BUSY_LINGER s at most)."""
    with conn:
        try:
            conn.settimeout(BUSY_LINGER)
            try:
                if not conn.recv(CHUNK):
                    return                           # gone already
            except socket.timeout:
                pass
            deadline = time.monotonic() + BUSY_LINGER
            conn.sendall(SIM_BUSY_LINE)
            conn.shutdown(socket.SHUT_WR)
            while conn.recv(CHUNK):                  # the client's bytes are read and dropped
                conn.settimeout(max(0.01, deadline - time.monotonic()))
        except OSError:                              # timeout, reset: close regardless
            pass


def serve(device_factory=None, host="127.0.0.1", port=0, *, on_ready=None, ready=None,
          progress=None, realtime=False, speed=1.0, **board_options):
    """Serve ``device_factory()``'s device on ``host:port`` (loopback only) until interrupted.
    ``on_ready(url)`` (or ``ready(url)``) is called once listening, e.g. to print the URL.
    With ``realtime`` each board is paced (:class:`sim.paced.PacedBoard`): ``speed`` board seconds
    to the wall-clock second (1: a board's own pace); else it runs as fast as it computes.

    Without a ``device_factory`` the device is ``sim.twin.board_from_options(**board_options)``
    (the twin's board built from the CLI's preset, seed, settings, latitude, heading options);
    ``progress`` is accepted for the CLI's calling convention and not used."""
    if device_factory is None:
        from sim.twin import board_from_options

        def device_factory():
            return board_from_options(**board_options)
    elif board_options:
        raise TypeError(f"unexpected options with a device_factory: {sorted(board_options)}")
    if realtime:
        from sim.paced import check_speed, paced_factory
        try:
            device_factory = paced_factory(device_factory, check_speed(speed))
        except ValueError as exc:
            raise ServeError(str(exc), hint="give --speed a number > 0, e.g. 1 or 10") from None
    server = BoardServer(device_factory, host, port)
    try:                        # the first client's board, built before anyone is told to come
        server.device = device_factory()
    except (ValueError, OverflowError) as exc:          # a preset the twin cannot be built from
        server.sock.close()
        raise ServeError(f"the twin cannot be built from this preset: {exc}",
                         hint="check the --preset and --set values (docs/presets.md)") from None
    for callback in (on_ready, ready):
        if callback is not None:
            callback(server.url)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.sock.close()
