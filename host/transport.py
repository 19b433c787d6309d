"""Byte transports to a board: pyserial URLs (``socket://``, ``ftdi://`` through pyftdi, a serial
device path) and an in-process wrapper around a byte device (``docs/twin.md`` §3) for ``--sim``.

A transport has ``write(data)``, ``read(size) -> bytes`` (what is available, possibly ``b""``
after the transport's poll timeout), ``close()``, ``url`` and ``simulated`` (True when reads run a
simulation rather than wait in real time: the link then counts empty reads instead of seconds).
OS and USB errors are mapped to :mod:`host.errors` (no board, permission denied, link lost).
A ``socket://`` connection that ``nf-host sim-board`` refuses because it is serving another client
starts with :data:`SIM_BUSY`; the first read turns that into :class:`host.errors.NoBoard`.

Without a URL the board is found by enumerating FTDI bridges through pyftdi
(:func:`ftdi_candidates`: FT231X 0403:6015 interface 1, FT2232H 0403:6010 interface 2);
:func:`host.board.open_board` confirms a candidate by reading its identification registers.
"""

import errno

from contract.params import BAUD
from contract.protocol import SIM_BUSY, SIM_BUSY_LINE
from .errors import NfError, NoBoard, PermissionDenied, LinkLost, UsageError

__all__ = ["Transport", "DeviceTransport", "SerialTransport", "open_transport",
           "ftdi_candidates", "FTDI_BRIDGES", "DEFAULT_BAUD", "DEFAULT_POLL", "SIM_BUSY",
           "SIM_BUSY_LINE"]

#: The board's UART rate, bit/s.
DEFAULT_BAUD = BAUD
#: How long a read waits for the first byte on a real transport, s.
DEFAULT_POLL = 0.02
#: (vendor id, product id, interface (1-based), pyftdi product name, board) of the bridges.
FTDI_BRIDGES = (
    (0x0403, 0x6015, 1, "ft231x", "ULX3S (FT231X)"),
    (0x0403, 0x6010, 2, "2232h", "iCE40HX8K-B-EVN (FT2232H channel B)"),
)


_ACCESS_ERRNOS = (errno.EACCES, errno.EPERM)
_MISSING_ERRNOS = (errno.ENOENT, errno.ENODEV, errno.ENXIO, errno.ECONNREFUSED, errno.EHOSTUNREACH)


class Transport:
    """Interface of a transport (see the module doc)."""
    url = ""
    simulated = False

    def write(self, data):
        raise NotImplementedError

    def read(self, size):
        raise NotImplementedError

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class DeviceTransport(Transport):
    """An in-process byte device (``write(bytes)``, ``read(size)``), e.g. the board model."""
    simulated = True

    def __init__(self, device, *, url="sim:"):
        self.device = device
        self.url = url
        self._open = True

    def write(self, data):
        if not self._open:
            raise LinkLost("the simulated board's transport is closed")
        try:
            self.device.write(bytes(data))
        except (ConnectionError, OSError) as exc:
            raise LinkLost(f"the simulated board went away: {exc}") from exc

    def read(self, size):
        if not self._open:
            raise LinkLost("the simulated board's transport is closed")
        try:
            return bytes(self.device.read(size))
        except (ConnectionError, OSError) as exc:
            raise LinkLost(f"the simulated board went away: {exc}") from exc

    def close(self):
        self._open = False


class SerialTransport(Transport):
    """A pyserial port. ``kind`` is ``"socket"``, ``"ftdi"`` or ``"tty"`` (how reads are drained).

    A socket's first bytes are read one at a time while they could still be :data:`SIM_BUSY`
    (at most its 17 bytes, once per connection); bytes that turn out not to be are passed on."""

    def __init__(self, port, *, url, kind, poll=DEFAULT_POLL):
        self.port, self.url, self.kind, self.poll = port, url, kind, poll
        self._head = b"" if kind == "socket" else None   # None: the first bytes are checked
        self._held = b""                                 # checked bytes not yet returned

    def write(self, data):
        try:
            self.port.write(bytes(data))
            if self.kind == "tty":
                self.port.flush()
        except Exception as exc:      # pyserial, pyftdi and socket errors alike
            raise _link_error(exc, self.url, "write") from exc

    def read(self, size):
        try:
            if self._head is not None and not self._check_head():
                return b""
            if self.kind == "ftdi":
                return bytes(self.port.read(size))   # pyftdi returns what one USB poll gave
            first, self._held = self._held[:size], self._held[size:]
            first = first or self.port.read(1)       # waits up to the poll timeout
            if not first or len(first) >= size:
                return first
            if self.kind == "tty":
                return first + self.port.read(min(size - 1, self.port.in_waiting))
            self.port.timeout = 0                    # socket: drain what is there, no waiting
            try:
                return first + self.port.read(size - len(first))
            finally:
                self.port.timeout = self.poll
        except NfError:
            raise
        except Exception as exc:
            raise _link_error(exc, self.url, "read") from exc

    def _check_head(self):
        """True once the connection's first bytes are known not to be :data:`SIM_BUSY` (they
        are then held for :meth:`read`), False while undecided; NoBoard if they are."""
        head = self._head
        while len(head) < len(SIM_BUSY) and SIM_BUSY.startswith(head):
            byte = self.port.read(1)                 # the first waits up to the poll timeout
            if not byte:
                self._head = head
                return False
            head += byte
        if head != SIM_BUSY:
            self._head, self._held = None, head
            return True
        raise NoBoard(f"{self.url}: the simulated board is serving another client",
                      hint="nf-host sim-board serves one client at a time: let the other "
                           "client finish or stop it, or start a second server on another port "
                           "(nf-host sim-board --port 0)")

    def close(self):
        # pyserial's socket:// skips closing its socket when shutdown() fails (a dead
        # connection), so close that socket here as well
        sock = getattr(self.port, "_socket", None) if self.kind == "socket" else None
        try:
            self.port.close()
        except Exception:                            # closing a dead port must not mask the cause
            pass
        if sock is not None:
            sock.close()


def _errno_of(exc):
    """The first errno found along the exception's cause chain (USBError, OSError), or None."""
    for _ in range(8):
        if exc is None:
            break
        code = getattr(exc, "errno", None)
        if isinstance(code, int) and code > 0:
            return code
        text = str(exc).lower()
        if "access denied" in text or "permission" in text:
            return errno.EACCES
        exc = exc.__cause__ or exc.__context__
    return None


def _open_error(exc, url):
    code = _errno_of(exc)
    if code in _ACCESS_ERRNOS:
        return PermissionDenied(f"cannot open {url}: permission denied ({exc})")
    return NoBoard(f"cannot open {url}: {exc}")


def _link_error(exc, url, what):
    code = _errno_of(exc)
    if code in _ACCESS_ERRNOS:
        return PermissionDenied(f"{what} on {url}: permission denied ({exc})")
    return LinkLost(f"{what} on {url} failed: {exc}")


def open_transport(url, *, baudrate=DEFAULT_BAUD, poll=DEFAULT_POLL):
    """Open ``url``: ``socket://host:port``, ``ftdi://...`` (pyftdi), ``sim:`` is refused here
    (use :class:`DeviceTransport`), anything else is a serial device path or pyserial URL."""
    import serial

    if not url:
        raise UsageError("no board URL given")
    if url.startswith("sim:"):
        raise UsageError("sim: needs an in-process device: use DeviceTransport(device)")
    if url.startswith("socket://"):
        kind = "socket"
    elif url.startswith("ftdi://"):
        import pyftdi.serialext  # noqa: F401  (registers the ftdi:// protocol with pyserial)
        kind = "ftdi"
    elif "://" in url or url.startswith(("loop:", "spy:")):
        kind = "socket" if url.startswith("rfc2217://") else "tty"
    else:
        kind = "tty"
    try:
        port = serial.serial_for_url(url, baudrate=baudrate, timeout=poll, write_timeout=2.0)
    except Exception as exc:
        raise _open_error(exc, url) from exc
    return SerialTransport(port, url=url, kind=kind, poll=poll)


def ftdi_candidates():
    """``(url, description)`` of every FTDI bridge of a supported board that pyftdi sees.

    Raises :class:`PermissionDenied` if a bridge is present but cannot be opened (pyftdi then
    cannot read its serial number string)."""
    from pyftdi.usbtools import UsbTools

    out = []
    for vid, pid, interface, name, board in FTDI_BRIDGES:
        try:
            found = UsbTools.find_all([(vid, pid)], nocache=True)
        except Exception as exc:
            if _errno_of(exc) in _ACCESS_ERRNOS:
                raise PermissionDenied(f"an FTDI bridge {vid:04x}:{pid:04x} is present but cannot "
                                       f"be opened ({exc})") from exc
            if isinstance(exc, ValueError) and "backend" in str(exc).lower():
                return out                           # no libusb on this machine: no USB boards
            raise NoBoard(f"USB enumeration failed: {exc}") from exc
        for desc, ifcount in sorted(found, key=lambda d: (d[0].bus or 0, d[0].address or 0)):
            if ifcount < interface:
                continue
            if desc.sn:
                where = desc.sn
            elif desc.bus is not None and desc.address is not None:
                where = f"{desc.bus:x}:{desc.address:x}"
            else:
                where = ""
            loc = f"ftdi:{name}:{where}" if where else f"ftdi:{name}"
            out.append((f"ftdi://{loc}/{interface}", f"{board} {desc.description or ''}".strip()))
    return out
