"""The board contract, defined once in plain Python: record layout, register map and bitfields,
framed protocol, state enums, widths and parameters, the accumulator's interface, the quadrature
convention and the emulator's kinematics.

The gateware (hdl), the host (host) and the twin (sim) all import it; it imports no Amaranth, so
the host and the twin run without it.
"""
