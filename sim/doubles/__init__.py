"""Test doubles: :mod:`sim.doubles.fake_board`, a fake board speaking the host's board API (the
real link protocol and register file over a small hand-written instrument), and
:mod:`sim.doubles.usb_ftdi`, an emulated FTDI/pyusb device for the USB path (pyftdi's own code
over an emulated bridge). Used by the tests and the bench, never by nf-host itself.
"""
