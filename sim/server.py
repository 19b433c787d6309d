"""TCP server for a byte device (``docs/twin.md`` §3): ``nf-host sim-board --listen
127.0.0.1:PORT`` serves the board model so that the host opens it as ``socket://127.0.0.1:PORT``.

Loopback only (127.0.0.0/8 and ::1; ``localhost`` means 127.0.0.1): the board model is a test
fixture with no authentication, so any other address is refused with :class:`host.errors.
UsageError`. One client at a time (others wait in the listen backlog); bytes are passed through
unchanged, nothing is evaluated or unpickled. The device is made once by ``device_factory()`` and
kept for every client, as a real board outlives a connection.

The serving loop hands what the client sent to ``device.write`` and sends back what
``device.read`` returns; a simulated board advances inside ``read``, so the model runs as fast as
the loop calls it, held back only by TCP flow control when the client stops reading.
"""

import ipaddress
import select
import socket
import threading

from host.errors import UsageError

__all__ = ["serve", "BoardServer", "check_loopback", "parse_listen"]

#: Bytes asked of the device per read, and received from the client per recv.
CHUNK = 4096


def check_loopback(host):
    """The address to bind for ``host`` if it is a loopback address, else UsageError."""
    name = "127.0.0.1" if host in ("localhost", "") else host.strip("[]")
    try:
        addr = ipaddress.ip_address(name)
    except ValueError:
        raise UsageError(f"the simulated board listens on a loopback address only "
                         f"(127.0.0.0/8 or ::1), not {host!r}") from None
    if not addr.is_loopback or (addr.version == 6 and addr.ipv4_mapped is not None):
        raise UsageError(f"refusing to serve the simulated board on {host}: it has no "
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
        raise UsageError(f"--listen wants HOST:PORT, not {text!r}")
    return check_loopback(host), int(port)


class BoardServer:
    """A listening socket serving one device; ``start()`` runs it in a thread (tests),
    ``serve_forever()`` in the caller's."""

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
        self.sock.listen(1)
        self.device_factory = device_factory
        self.device = None
        self.client = None
        self.clients_served = 0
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
            with client:
                client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._serve_client(client)

    def _serve_client(self, client):
        device = self.device
        while not self._stop.is_set() and not self._drop.is_set():
            readable, _, _ = select.select([client], [], [], 0)
            if readable:
                try:
                    data = client.recv(CHUNK)
                except OSError:
                    return
                if not data:
                    return                           # the client hung up
                device.write(data)
            out = device.read(CHUNK)
            if out:
                try:
                    client.sendall(out)
                except OSError:
                    return
            elif not readable:
                select.select([client], [], [], 0.002)   # nothing either way: wait for the client


def serve(device_factory=None, host="127.0.0.1", port=0, *, on_ready=None, ready=None,
          progress=None, **board_options):
    """Serve ``device_factory()``'s device on ``host:port`` (loopback only) until interrupted.
    ``on_ready(url)`` (or ``ready(url)``) is called once listening, e.g. to print the URL.

    Without a ``device_factory`` the device is ``sim.board.board_from_options(**board_options)``
    (the twin's board built from the CLI's preset, seed, settings, latitude, heading options);
    ``progress`` is accepted for the CLI's calling convention and not used."""
    if device_factory is None:
        from sim.board import board_from_options

        def device_factory():
            return board_from_options(**board_options)
    elif board_options:
        raise TypeError(f"unexpected options with a device_factory: {sorted(board_options)}")
    server = BoardServer(device_factory, host, port)
    for callback in (on_ready, ready):
        if callback is not None:
            callback(server.url)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.sock.close()
