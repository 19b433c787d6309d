"""sim.doubles.usb_ftdi: the emulated FTDI bridges as pyusb and pyftdi see them, and pyftdi's
own serial code end to end against the fake board (ftdi://ftdi:ft231x/1, ftdi://ftdi:2232h/2)."""

import array

import pytest
import usb.core
import usb.util
from pyftdi.ftdi import Ftdi

from contract.registers import MAGIC
from host.board import open_board
from host.errors import LinkLost, LinkTimeout, PermissionDenied
from host.link import Link
from host.board import Board
from host.transport import open_transport
from sim.doubles.fake_board import FakeBoard
from sim.doubles.usb_ftdi import (EmulatedBackend, emulated_usb, ft231x, ft2232h,
                                  decode_baudrate, MODEM_STATUS_IDLE)

URLS = {"ft231x": "ftdi://ftdi:ft231x/1", "ft2232h": "ftdi://ftdi:2232h/2"}


def chip_for(model, device):
    return ft231x(device) if model == "ft231x" else ft2232h(device)


def pyusb_device(chip):
    return usb.core.Device(chip, EmulatedBackend([chip]))


@pytest.mark.parametrize("model, pid, bcd, mps, ports", [
    ("ft231x", 0x6015, 0x1000, 64, 1), ("ft2232h", 0x6010, 0x0700, 512, 2)])
def test_descriptors_as_pyusb_reads_them(model, pid, bcd, mps, ports):
    dev = pyusb_device(chip_for(model, None))
    assert (dev.idVendor, dev.idProduct, dev.bcdDevice) == (0x0403, pid, bcd)
    cfg = dev.get_active_configuration()
    assert cfg.bNumInterfaces == ports
    for i, intf in enumerate(cfg):
        assert intf.bInterfaceNumber == i and intf.bInterfaceClass == 0xFF
        addrs = [ep.bEndpointAddress for ep in intf]
        assert addrs == [0x81 + 2 * i, 0x02 + 2 * i]
        assert all(ep.wMaxPacketSize == mps and usb.util.endpoint_type(ep.bmAttributes)
                   == usb.util.ENDPOINT_TYPE_BULK for ep in intf)
    assert usb.util.get_string(dev, dev.iManufacturer) == "FTDI"
    # the raw device and configuration descriptors agree with the parsed ones
    raw = usb.control.get_descriptor(dev, 18, usb.util.DESC_TYPE_DEVICE, 0)
    assert raw[0] == 18 and raw[8] | raw[9] << 8 == 0x0403 and raw[12] | raw[13] << 8 == bcd
    rawcfg = usb.control.get_descriptor(dev, 255, usb.util.DESC_TYPE_CONFIG, 0)
    assert len(rawcfg) == rawcfg[2] == 9 + ports * 23


def test_baud_divisor_decoding_analytic():
    assert decode_baudrate(0, 0, high_speed_chip=False) == 3_000_000
    assert decode_baudrate(1, 0, high_speed_chip=False) == 2_000_000
    assert decode_baudrate(26, 0, high_speed_chip=False) == pytest.approx(3e6 / 26)
    # 26.125: sub-integer code 3 (value bits 15:14 = 3, bit 16 = 0)
    assert decode_baudrate(26 | 3 << 14, 0, high_speed_chip=False) == pytest.approx(3e6 / 26.125)
    # 26.375: code 4 (bit 16 set, in the high byte of wIndex)
    assert decode_baudrate(26, 1 << 8, high_speed_chip=False) == pytest.approx(3e6 / 26.375)
    # H chip, 12 MHz reference (bit 17): divisor 4 -> 3 MBd
    assert decode_baudrate(4, 2 << 8 | 2, high_speed_chip=True) == 3_000_000


@pytest.mark.parametrize("model", ["ft231x", "ft2232h"])
@pytest.mark.parametrize("baud", [9600, 115200, 460800, 1_000_000, 2_000_000, 3_000_000])
def test_pyftdi_baud_rates_reach_the_chip(model, baud):
    """pyftdi's divisor encoding and the chip's decoding give the same rate."""
    chip = chip_for(model, None)
    with emulated_usb(chip):
        f = Ftdi()
        f.open_from_url(URLS[model])
        actual = f.set_baudrate(baud)
        f.close()
    port = chip.ports[-1]
    assert port.baudrate == pytest.approx(actual, rel=1e-4)
    assert abs(port.baudrate - baud) <= 0.03 * baud


@pytest.mark.parametrize("model", ["ft231x", "ft2232h"])
def test_vendor_requests_through_pyftdi(model):
    chip = chip_for(model, FakeBoard())
    with emulated_usb(chip):
        f = Ftdi()
        f.open_from_url(URLS[model])
        f.set_latency_timer(7)
        assert f.get_latency_timer() == 7
        assert f.poll_modem_status() == MODEM_STATUS_IDLE[0] | MODEM_STATUS_IDLE[1] << 8
        f.set_line_property(8, 1, "N")
        f.set_flowctrl("hw")
        assert chip.ports[-1].flow == 1
        assert f.ic_name == ("ft2232h" if model == "ft2232h" else "ft-x")
        word = f._usb_dev.ctrl_transfer(Ftdi.REQ_IN, Ftdi.SIO_REQ_READ_EEPROM, 0, 1, 2)
        assert bytes(word) == b"\x03\x04"             # vendor id 0x0403 at word 1
        f.close()
    assert chip.ports[-1].latency == 255                # pyftdi's close restores the maximum


def test_bulk_in_packets_start_with_the_modem_status():
    class Source:
        def __init__(self):
            self.data = bytes(range(256)) * 4

        def write(self, data):
            pass

        def read(self, size):
            out, self.data = self.data[:size], self.data[size:]
            return out

    chip = ft231x(Source())
    chip.ports[0].baudrate = 3e6
    raw = chip.bulk_in(0x81, 4096)
    packets = [raw[i:i + 64] for i in range(0, len(raw), 64)]
    assert all(p[:2] == bytes(MODEM_STATUS_IDLE) for p in packets)
    assert all(len(p) == 64 for p in packets[:-1]) and 2 < len(packets[-1]) <= 64
    assert b"".join(p[2:] for p in packets) == (bytes(range(256)) * 4)
    assert chip.bulk_in(0x81, 4096) == bytes(MODEM_STATUS_IDLE)     # nothing left


@pytest.mark.parametrize("model", ["ft231x", "ft2232h"])
def test_pyftdi_serial_end_to_end(model):
    fake = FakeBoard(rev_time=0.1, build_hash=0xABCD)
    with emulated_usb(chip_for(model, fake)):
        board = open_board(URLS[model], expected_build_hash=0xABCD)
        assert board.info.magic == MAGIC and board.info.simulated
        board.write_reg("PLAT_TARGET", -4242)
        assert board.read_reg("PLAT_TARGET") == -4242 and fake.regfile["PLAT_TARGET"] == (-4242) % 2**32
        board.stream(True)
        big = {"seq": 1234, "t_mark": 2**60 + 5, "rlg_mark": -(2**31), "bias_delta": 16384,
               "plat_pos": 2**31 - 1, "plat_homed": 1}
        fake.inject_record(**big)
        recs = board.collect(1, max_idle=2.0)
        assert all(recs[0][k] == v for k, v in big.items())
        board.bias_start()
        recs = board.collect(30, max_idle=2.0)     # more than one USB packet of records
        assert recs.size >= 30 and board.seq_gaps == 0
        board.close()


def test_ft2232h_port_a_is_not_the_board():
    with emulated_usb(ft2232h(FakeBoard())):
        t = open_transport("ftdi://ftdi:2232h/1")
        with pytest.raises(LinkTimeout):
            Board(Link(t, timeout=0.1, retries=0)).identify()
        t.close()


def test_unplugged_bridge_is_a_lost_link():
    chip = ft231x(FakeBoard())
    with emulated_usb(chip):
        board = open_board(URLS["ft231x"])
        chip.unplug()
        with pytest.raises(LinkLost):
            board.read_reg("MAGIC")
        board.close()


def test_no_access_is_permission_denied():
    chip = ft231x(FakeBoard())
    chip.access_denied = True
    with emulated_usb(chip):
        with pytest.raises(PermissionDenied) as exc:
            open_board(URLS["ft231x"])
        assert "udev" in exc.value.hint
        with pytest.raises(PermissionDenied):
            open_board()


def test_wrong_baud_rate_never_reaches_the_board():
    fake = FakeBoard()
    chip = ft231x(fake)
    with emulated_usb(chip):
        t = open_transport(URLS["ft231x"], baudrate=115200)
        with pytest.raises(LinkTimeout):
            Board(Link(t, timeout=0.1, retries=1)).identify()
        t.close()
    assert fake.link.frames_ok == 0 and chip.ports[0].framing_errors > 0


def test_emulated_usb_restores_pyftdi():
    from pyftdi.usbtools import UsbTools
    before = UsbTools.BACKENDS
    with emulated_usb(ft231x(None)):
        assert UsbTools.BACKENDS == ("sim.doubles.usb_ftdi",)
    assert UsbTools.BACKENDS == before and not UsbTools.Devices
    assert isinstance(array.array("B"), array.array)
