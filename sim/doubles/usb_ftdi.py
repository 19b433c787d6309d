"""An in-process pyusb backend that emulates the boards' FTDI USB-UART bridges, so that pyftdi's
own serial code (``ftdi://ftdi:ft231x/1``, ``ftdi://ftdi:2232h/2``) runs end to end against a byte
device (``docs/twin.md`` §3) without hardware or libusb.

Chips: the FT231X (ULX3S; full speed, one port, 64-byte bulk packets, bcdDevice 0x1000) and the
FT2232H (iCE40HX8K-B-EVN; high speed, ports A and B, 512-byte packets, bcdDevice 0x0700). The
descriptors are the chips' (vendor 0x0403, products 0x6015 / 0x6010, vendor-specific interfaces
with one bulk IN and one bulk OUT endpoint each: 0x81/0x02 for port A, 0x83/0x04 for port B);
the strings are the chips' blank-EEPROM defaults unless given.

Vendor requests handled: reset and purge (0x00), modem control (0x01), flow control (0x02), baud
rate (0x03, decoded from the chips' divisor encoding, see :func:`decode_baudrate`), data
characteristics (0x04), modem status (0x05), event / error characters (0x06, 0x07), latency timer
set / get (0x09, 0x0A), bit mode (0x0B), read pins (0x0C), EEPROM read / write / erase (0x90-0x92).
Standard GET_DESCRIPTOR and GET_STATUS are answered; anything else stalls (USBError EPIPE).

Data: bulk OUT bytes go to the port's device at once (``device.write``) while the port is a
UART at the device's baud rate (within 3 %), 8N1, no break; otherwise they are dropped and counted
as framing errors (what the board's UART would make of them). A bulk IN transfer reads the device
(``device.read``) and returns packets of the endpoint's max packet size, each starting with the two
modem-status bytes (0x01 | lines, 0x60 | line errors): the chip's format, which pyftdi strips.

How pyftdi is made to use it: ``pyftdi.usbtools.UsbTools`` loads its backend by importing each
module named in the class attribute ``UsbTools.BACKENDS`` and calling its ``get_backend()``; it
caches enumerated devices in ``UsbTools.UsbDevices`` and open ones in ``UsbTools.Devices``.
:func:`emulated_usb` sets ``BACKENDS = ("sim.doubles.usb_ftdi",)``, installs an
:class:`EmulatedBackend` returned by this module's :func:`get_backend`, flushes both caches, and
restores everything on exit. No monkeypatching of pyusb itself is needed: pyusb's ``usb.core.Device`` works with any
object implementing ``usb.backend.IBackend``.
"""

import contextlib
import errno
import itertools

from usb.backend import IBackend
from usb.core import USBError
from usb.util import SPEED_FULL, SPEED_HIGH

from contract.params import BAUD

__all__ = ["FtdiChip", "EmulatedBackend", "emulated_usb", "get_backend", "ft231x", "ft2232h",
           "decode_baudrate", "MODEM_STATUS_IDLE"]

#: Modem status bytes of an idle port: B0 bit 0 is always 1, lines inactive; THRE and TEMT set.
MODEM_STATUS_IDLE = (0x01, 0x60)
_LINE_FE = 0x08                 # framing error bit of the second status byte

#: Sub-integer divisor code (3 bits: value[15:14], then bit 16) -> eighths (FTDI AN232B-05).
_SUB_EIGHTHS = {0: 0, 1: 4, 2: 2, 3: 1, 4: 3, 5: 5, 6: 6, 7: 7}

_installed = None               # the backend get_backend() returns


def get_backend():
    """The installed :class:`EmulatedBackend` (pyftdi calls this through UsbTools.BACKENDS)."""
    return _installed


def _stall(what):
    return USBError(f"Pipe error ({what})", errno.EPIPE, errno.EPIPE)


class _Desc:
    """A descriptor: the fields pyusb reads, as attributes."""

    def __init__(self, **fields):
        self.__dict__.update(fields)


def decode_baudrate(value, index, *, high_speed_chip):
    """The baud rate a chip sets for SET_BAUDRATE(wValue=value, wIndex=index), bit/s.

    The 17/18-bit divisor is value[13:0] (integer part), a 3-bit sub-integer code in
    value[15:14] and bit 16, and (H chips) bit 17 selecting the 12 MHz reference instead of
    3 MHz; bits 16 and up travel in the high byte of wIndex (the low byte is the port). Integer
    0 means the reference itself and integer 1 (code 0) 2/3 of it."""
    div = value | ((index >> 8) << 16)
    integer = div & 0x3FFF
    code = ((div >> 14) & 0x3) | (((div >> 16) & 1) << 2)
    hispeed = high_speed_chip and bool(div & 0x20000)
    ref = 12_000_000 if hispeed else 3_000_000
    if code == 0 and integer == 0:
        return float(ref)
    if code == 0 and integer == 1:
        return ref / 1.5
    return ref / (integer + _SUB_EIGHTHS[code] / 8)


class _Port:
    """One UART channel of a chip."""

    def __init__(self, number, device, in_ep, out_ep, baud):
        self.number, self.device, self.in_ep, self.out_ep = number, device, in_ep, out_ep
        self.device_baud = baud
        self.baudrate = 9600.0
        self.data_value = 0x0008            # 8N1
        self.flow = 0
        self.modem_ctrl = 0
        self.latency = 16
        self.bitmode = 0
        self.bitmask = 0
        self.pending = bytearray()          # read from the device, not yet sent to the host
        self.framing_errors = 0
        self.line_error = 0

    def uart_ok(self):
        bits, parity, stop, brk = (self.data_value & 0xF, self.data_value >> 8 & 7,
                                   self.data_value >> 11 & 3, self.data_value >> 14 & 1)
        return (self.bitmode == 0 and bits == 8 and parity == 0 and stop == 0 and not brk
                and abs(self.baudrate - self.device_baud) <= 0.03 * self.device_baud)


class FtdiChip:
    """An emulated FT231X (``model="ft231x"``) or FT2232H (``"ft2232h"``); ``devices`` maps port
    number (1 = A, 2 = B) to a byte device (or None: nothing connected)."""

    _addresses = itertools.count(2)

    def __init__(self, model, devices, *, serial=None, manufacturer="FTDI", product=None,
                 baud=BAUD, bus=1, address=None):
        if model not in ("ft231x", "ft2232h"):
            raise ValueError(f"unknown FTDI model {model!r}")
        self.model = model
        self.high_speed = model == "ft2232h"
        nports = 2 if self.high_speed else 1
        self.max_packet = 512 if self.high_speed else 64
        self.ports = [_Port(i + 1, devices.get(i + 1), 0x81 + 2 * i, 0x02 + 2 * i, baud)
                      for i in range(nports)]
        product = product or ("Dual RS232-HS" if self.high_speed else "FT231X USB UART")
        self.strings = {1: manufacturer, 2: product}
        if serial:
            self.strings[3] = serial
        self.bus = bus
        self.address = address if address is not None else next(self._addresses)
        self.present = True
        self.access_denied = False
        self.configuration = 1
        self.eeprom = bytearray(b"\xff" * (1024 if model == "ft231x" else 256))
        self.eeprom[2:6] = bytes([0x03, 0x04, 0x15 if model == "ft231x" else 0x10, 0x60])
        self.device_desc = _Desc(
            bLength=18, bDescriptorType=1, bcdUSB=0x0200, bDeviceClass=0, bDeviceSubClass=0,
            bDeviceProtocol=0, bMaxPacketSize0=64 if self.high_speed else 8, idVendor=0x0403,
            idProduct=0x6010 if self.high_speed else 0x6015,
            bcdDevice=0x0700 if self.high_speed else 0x1000, iManufacturer=1, iProduct=2,
            iSerialNumber=3 if serial else 0, bNumConfigurations=1, address=self.address,
            bus=bus, port_number=1, port_numbers=(1,),
            speed=SPEED_HIGH if self.high_speed else SPEED_FULL)
        self.config_desc = _Desc(
            bLength=9, bDescriptorType=2, wTotalLength=9 + nports * (9 + 7 + 7),
            bNumInterfaces=nports, bConfigurationValue=1, iConfiguration=0,
            bmAttributes=0x80 if self.high_speed else 0xA0,
            bMaxPower=50 if self.high_speed else 45, extra_descriptors=[])
        self.interfaces = [_Desc(
            bLength=9, bDescriptorType=4, bInterfaceNumber=p.number - 1, bAlternateSetting=0,
            bNumEndpoints=2, bInterfaceClass=0xFF, bInterfaceSubClass=0xFF,
            bInterfaceProtocol=0xFF, iInterface=2, extra_descriptors=[]) for p in self.ports]
        self.endpoints = [[_Desc(bLength=7, bDescriptorType=5, bEndpointAddress=ep,
                                 bmAttributes=0x02, wMaxPacketSize=self.max_packet, bInterval=0,
                                 bRefresh=0, bSynchAddress=0, extra_descriptors=[])
                           for ep in (p.in_ep, p.out_ep)] for p in self.ports]

    def unplug(self):
        """The chip disappears: transfers fail with ENODEV, enumeration no longer lists it."""
        self.present = False

    # --- descriptors as bytes (GET_DESCRIPTOR) ----------------------------------------------

    def descriptor_bytes(self, dtype, index, langid):
        if dtype == 1:
            d = self.device_desc
            return bytes([18, 1]) + d.bcdUSB.to_bytes(2, "little") + bytes(
                [d.bDeviceClass, d.bDeviceSubClass, d.bDeviceProtocol, d.bMaxPacketSize0]) + \
                d.idVendor.to_bytes(2, "little") + d.idProduct.to_bytes(2, "little") + \
                d.bcdDevice.to_bytes(2, "little") + bytes(
                [d.iManufacturer, d.iProduct, d.iSerialNumber, d.bNumConfigurations])
        if dtype == 2 and index == 0:
            c = self.config_desc
            out = bytes([9, 2]) + c.wTotalLength.to_bytes(2, "little") + bytes(
                [c.bNumInterfaces, c.bConfigurationValue, 0, c.bmAttributes, c.bMaxPower])
            for intf, eps in zip(self.interfaces, self.endpoints):
                out += bytes([9, 4, intf.bInterfaceNumber, 0, 2, 0xFF, 0xFF, 0xFF, 2])
                for ep in eps:
                    out += bytes([7, 5, ep.bEndpointAddress, 2]) + \
                        ep.wMaxPacketSize.to_bytes(2, "little") + bytes([0])
            return out
        if dtype == 3:
            if index == 0:
                return bytes([4, 3, 0x09, 0x04])
            if index in self.strings and langid == 0x0409:
                text = self.strings[index].encode("utf-16-le")
                return bytes([2 + len(text), 3]) + text
        raise _stall(f"no descriptor type {dtype} index {index}")

    # --- vendor requests ---------------------------------------------------------------------

    def _port_of_index(self, index):
        number = index & 0xFF
        number = 1 if number == 0 else number
        if not 1 <= number <= len(self.ports):
            raise _stall(f"no port {number}")
        return self.ports[number - 1]

    def vendor_out(self, request, value, index, data):
        if request == 0x90 + 1:                  # write EEPROM word
            self.eeprom[2 * index:2 * index + 2] = value.to_bytes(2, "little")
            return
        if request == 0x90 + 2:                  # erase EEPROM
            self.eeprom[:] = b"\xff" * len(self.eeprom)
            return
        port = self._port_of_index(index)
        if request == 0x00:                      # reset / purge
            if value == 0:
                port.pending.clear()
                port.line_error = 0
            elif value == 2:                     # purge the chip-to-host buffer
                port.pending.clear()
            elif value != 1:                     # 1: purge host-to-chip (nothing buffered)
                raise _stall(f"reset value {value}")
        elif request == 0x01:
            mask, level = value >> 8, value & 0xFF
            port.modem_ctrl = (port.modem_ctrl & ~mask) | (level & mask)
        elif request == 0x02:
            port.flow = index >> 8
        elif request == 0x03:
            port.baudrate = decode_baudrate(value, index,
                                            high_speed_chip=self.high_speed)
        elif request == 0x04:
            port.data_value = value
        elif request in (0x06, 0x07):
            pass                                 # event / error characters: no effect here
        elif request == 0x09:
            port.latency = max(1, value & 0xFF)
        elif request == 0x0B:
            port.bitmask, port.bitmode = value & 0xFF, value >> 8
        else:
            raise _stall(f"vendor OUT request {request:#x}")

    def vendor_in(self, request, value, index, length):
        if request == 0x90:                      # read EEPROM word
            if not 0 <= 2 * index < len(self.eeprom):
                raise _stall(f"EEPROM word {index}")
            return bytes(self.eeprom[2 * index:2 * index + 2])
        port = self._port_of_index(index)
        if request == 0x05:
            return bytes(self.modem_status(port))
        if request == 0x0A:
            return bytes([port.latency])
        if request == 0x0C:
            return bytes([0xFF & ~port.bitmask])  # inputs pulled up
        raise _stall(f"vendor IN request {request:#x}")

    def modem_status(self, port):
        return MODEM_STATUS_IDLE[0], MODEM_STATUS_IDLE[1] | port.line_error

    # --- bulk data ---------------------------------------------------------------------------

    def bulk_out(self, ep, data):
        port = next((p for p in self.ports if p.out_ep == ep), None)
        if port is None:
            raise _stall(f"no OUT endpoint {ep:#x}")
        if port.device is None:
            return len(data)
        if port.uart_ok():
            port.device.write(bytes(data))
        else:
            port.framing_errors += len(data)
            port.line_error = _LINE_FE
        return len(data)

    def bulk_in(self, ep, size):
        port = next((p for p in self.ports if p.in_ep == ep), None)
        if port is None:
            raise _stall(f"no IN endpoint {ep:#x}")
        payload = self.max_packet - 2
        full, rest = divmod(size, self.max_packet)
        room = full * payload + max(0, rest - 2)
        if port.device is not None and port.uart_ok() and len(port.pending) < room:
            port.pending += port.device.read(room - len(port.pending))
        status = bytes(self.modem_status(port))
        port.line_error = 0
        take = bytes(port.pending[:room])
        del port.pending[:room]
        if not take:
            return status
        return b"".join(status + take[i:i + payload] for i in range(0, len(take), payload))


class _Handle:
    def __init__(self, chip):
        self.chip = chip


class EmulatedBackend(IBackend):
    """pyusb backend over a list of :class:`FtdiChip` (see the module doc)."""

    def __init__(self, chips):
        super().__init__()
        self.chips = list(chips)

    @staticmethod
    def _live(chip):
        if not chip.present:
            raise USBError("No such device (it may have been disconnected)", errno.ENODEV,
                           errno.ENODEV)
        return chip

    def enumerate_devices(self):
        return iter([c for c in self.chips if c.present])

    def get_parent(self, dev):
        return None

    def get_device_descriptor(self, dev):
        return dev.device_desc

    def get_configuration_descriptor(self, dev, config):
        if config != 0:
            raise IndexError(config)
        return dev.config_desc

    def get_interface_descriptor(self, dev, intf, alt, config):
        if config != 0 or alt != 0:
            raise IndexError((intf, alt, config))
        return dev.interfaces[intf]

    def get_endpoint_descriptor(self, dev, ep, intf, alt, config):
        if config != 0 or alt != 0:
            raise IndexError((ep, intf, alt, config))
        return dev.endpoints[intf][ep]

    def open_device(self, dev):
        self._live(dev)
        if dev.access_denied:
            raise USBError("Access denied (insufficient permissions)", errno.EACCES, errno.EACCES)
        return _Handle(dev)

    def close_device(self, dev_handle):
        pass

    def set_configuration(self, dev_handle, config_value):
        self._live(dev_handle.chip).configuration = config_value

    def get_configuration(self, dev_handle):
        return self._live(dev_handle.chip).configuration

    def set_interface_altsetting(self, dev_handle, intf, altsetting):
        if altsetting != 0:
            raise _stall(f"alternate setting {altsetting}")

    def claim_interface(self, dev_handle, intf):
        self._live(dev_handle.chip)

    def release_interface(self, dev_handle, intf):
        pass

    def is_kernel_driver_active(self, dev_handle, intf):
        return False

    def detach_kernel_driver(self, dev_handle, intf):
        pass

    def attach_kernel_driver(self, dev_handle, intf):
        pass

    def clear_halt(self, dev_handle, ep):
        self._live(dev_handle.chip)

    def reset_device(self, dev_handle):
        for port in self._live(dev_handle.chip).ports:
            port.pending.clear()

    def bulk_write(self, dev_handle, ep, intf, data, timeout):
        return self._live(dev_handle.chip).bulk_out(ep, bytes(data))

    def bulk_read(self, dev_handle, ep, intf, buff, timeout):
        data = self._live(dev_handle.chip).bulk_in(ep, len(buff) * buff.itemsize)
        buff[:len(data)] = type(buff)(buff.typecode, data)
        return len(data)

    def ctrl_transfer(self, dev_handle, bmRequestType, bRequest, wValue, wIndex, data, timeout):
        chip = self._live(dev_handle.chip)
        direction_in = bool(bmRequestType & 0x80)
        kind = (bmRequestType >> 5) & 3
        length = len(data) * data.itemsize
        if kind == 2:                            # vendor
            if direction_in:
                reply = chip.vendor_in(bRequest, wValue, wIndex, length)[:length]
            else:
                chip.vendor_out(bRequest, wValue, wIndex, bytes(data))
                return length
        elif kind == 0 and direction_in and bRequest == 0x06:
            reply = chip.descriptor_bytes(wValue >> 8, wValue & 0xFF, wIndex)[:length]
        elif kind == 0 and direction_in and bRequest == 0x00:
            reply = b"\x00\x00"[:length]
        else:
            raise _stall(f"request type {bmRequestType:#x} request {bRequest:#x}")
        data[:len(reply)] = type(data)(data.typecode, reply)
        return len(reply)


def ft231x(device, **kwargs):
    """The ULX3S's bridge: an FT231X with ``device`` on its one port."""
    return FtdiChip("ft231x", {1: device}, **{"serial": "FT231X-SIM", **kwargs})


def ft2232h(device_b, *, device_a=None, **kwargs):
    """The iCE40HX8K-B-EVN's bridge: an FT2232H with ``device_b`` on port B (port A, the
    board's SPI flash in MPSSE mode, unconnected by default). No EEPROM serial by default."""
    return FtdiChip("ft2232h", {1: device_a, 2: device_b}, **kwargs)


@contextlib.contextmanager
def emulated_usb(*chips):
    """Make pyftdi see exactly ``chips`` (and no real USB) inside the ``with`` block; yields
    the backend."""
    global _installed
    from pyftdi.usbtools import UsbTools

    saved = (UsbTools.BACKENDS, _installed)
    backend = EmulatedBackend(chips)
    with UsbTools.Lock:
        UsbTools.release_all_devices()
        UsbTools.flush_cache()
        UsbTools.BACKENDS = (__name__,)
        _installed = backend
    try:
        yield backend
    finally:
        with UsbTools.Lock:
            UsbTools.release_all_devices()
            UsbTools.flush_cache()
            UsbTools.BACKENDS, _installed = saved
