"""host.transport and host.errors: opening URLs, error mapping, discovery, the exit-code table."""

import errno
import re
import socket
from pathlib import Path

import pytest
from usb.core import USBError

from contract.protocol import Deframer, FrameType, read_command
from contract.registers import REGISTERS, MAGIC
from host import errors
from host.errors import NoBoard, PermissionDenied, LinkLost, UsageError
from host.transport import (DeviceTransport, open_transport, ftdi_candidates, _errno_of,
                            _link_error, _open_error)
from sim.doubles.fake_board import FakeBoard
from sim.doubles.usb_ftdi import emulated_usb, ft231x, ft2232h

ROOT = Path(__file__).resolve().parent.parent


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_device_transport_round_trip():
    t = DeviceTransport(FakeBoard())
    assert t.simulated
    t.write(read_command(9, REGISTERS["MAGIC"].address))
    frames = Deframer().feed(t.read(4096))
    assert len(frames) == 1 and frames[0].type is FrameType.READ_DATA and frames[0].tag == 9
    assert int.from_bytes(frames[0].body[3:7], "little") == MAGIC
    t.close()
    with pytest.raises(LinkLost):
        t.read(1)
    with pytest.raises(LinkLost):
        t.write(b"x")


def test_refused_socket_is_no_board():
    with pytest.raises(NoBoard) as exc:
        open_transport(f"socket://127.0.0.1:{_free_port()}")
    assert exc.value.exit_code == 3


def test_missing_tty_is_no_board(tmp_path):
    with pytest.raises(NoBoard):
        open_transport(str(tmp_path / "ttyUSB99"))


def test_bad_urls_are_usage_errors():
    for url in ("", None, "sim:"):
        with pytest.raises(UsageError):
            open_transport(url)


@pytest.mark.parametrize("exc, expected", [
    (PermissionError(errno.EACCES, "Permission denied"), PermissionDenied),
    (USBError("Access denied (insufficient permissions)", errno.EACCES, errno.EACCES), PermissionDenied),
    (FileNotFoundError(errno.ENOENT, "No such file"), NoBoard),
    (USBError("No such device", errno.ENODEV, errno.ENODEV), NoBoard),
    (ValueError("The device has no langid (permission issue, no string descriptors supported "
                "or device error)"), PermissionDenied),
])
def test_open_error_mapping(exc, expected):
    assert type(_open_error(exc, "x://")) is expected


def test_errno_found_along_the_cause_chain():
    try:
        try:
            raise USBError("Access denied", errno.EACCES, errno.EACCES)
        except USBError as inner:
            raise IOError("Unable to open USB port") from inner
    except IOError as outer:
        assert _errno_of(outer) == errno.EACCES
        assert isinstance(_link_error(outer, "u", "read"), PermissionDenied)
    assert isinstance(_link_error(OSError("socket disconnected"), "u", "read"), LinkLost)


def test_ftdi_candidates_urls_and_interfaces():
    """FT231X by serial number on interface 1; FT2232H without a serial by bus:address on
    interface 2; a chip of another kind is not listed."""
    with emulated_usb(ft231x(FakeBoard(), serial="ULX3S-42"),
                      ft2232h(FakeBoard(), bus=3, address=0x1a)):
        cands = dict(ftdi_candidates())
    assert set(cands) == {"ftdi://ftdi:ft231x:ULX3S-42/1", "ftdi://ftdi:2232h:3:1a/2"}
    with emulated_usb():
        assert ftdi_candidates() == []


def test_ftdi_candidates_without_permission():
    chip = ft231x(FakeBoard())
    chip.access_denied = True
    with emulated_usb(chip), pytest.raises(PermissionDenied) as exc:
        ftdi_candidates()
    assert "60-north-finder.rules" in exc.value.hint


def test_every_error_has_its_own_documented_code():
    rows = errors.exit_codes()
    doc = (ROOT / "docs" / "exit-codes.md").read_text()
    table = {(int(code), name) for code, name in
             re.findall(r"^\| (\d+) \| `?([\w-]+)`? \|", doc, flags=re.M)}
    assert table == {(code, name) for code, name, _ in rows}
    # distinct kinds of failure have distinct codes (subclasses share their parent's)
    top = [errors.UsageError, errors.NoBoard, errors.PermissionDenied, errors.ProtocolMismatch,
           errors.GatewareMismatch, errors.LinkLost, errors.DeviceFault, errors.DataFileError,
           errors.FindFailed, errors.AccumulatorMismatch]
    codes = [cls.exit_code for cls in top]
    assert len(set(codes)) == len(codes) and 0 not in codes and 1 not in codes
    for cls in top:
        assert cls.hint, cls


def test_udev_rule_covers_both_bridges():
    rules = (ROOT / errors.UDEV_RULE_PATH).read_text()
    active = [line for line in rules.splitlines() if line and not line.startswith("#")]
    ids = {(re.search(r'idVendor}=="(\w+)"', l).group(1), re.search(r'idProduct}=="(\w+)"', l).group(1))
           for l in active}
    assert ids == {("0403", "6015"), ("0403", "6010")}


def test_device_transport_maps_a_closed_device_to_link_lost():
    from host.errors import LinkLost
    from host.transport import DeviceTransport

    class Gone:
        def write(self, data):
            raise ConnectionError("closed")

        def read(self, size):
            raise ConnectionError("closed")

    t = DeviceTransport(Gone())
    with pytest.raises(LinkLost):
        t.write(b"x")
    with pytest.raises(LinkLost):
        t.read(1)
