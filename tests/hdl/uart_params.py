"""Parameters of the UART cocotb bench (tb_uart.py), in one place for the pytest runner and the
cocotb module."""

#: Lanes of the bench, all in one design (one Verilator build) and exercised at once:
#: ``(name, divisor, counters_init)``. Each lane holds a UARTTransmitter and a UARTReceiver of
#: that divisor (clock cycles per bit); the receiver's error counters start at ``counters_init``
#: (near the wrap on some lanes, so the directed fault tests cross it). 33 is 3 Mbaud at 100 MHz.
UART_LANES = (("d4", 4, 0), ("d7", 7, 0xFFFF), ("d16", 16, 0xFFFD), ("d33", 33, 0))

#: Random seed of the bench (each test and lane derives its own generator from it).
UART_SEED = 20260404

#: Bytes sent per lane by the loopback and TX timing tests, and by the baud-error tests.
LOOPBACK_BYTES = 160
BAUD_BYTES = 120

#: Sender bit-rate errors of the baud-error tests (fraction: +0.02 = bits 2 % longer, i.e. a
#: slower sender).
BAUD_ERRORS = (+0.02, -0.02)

#: Peak edge jitter of the bench's line driver, as a fraction of a bit (each bit edge moves
#: uniformly within +-jitter), by divisor; the default for divisors not listed. At divisor 4 the
#: receiver's slow-side margin at -2 % is only 0.2 cycles, so its jitter is smaller.
LINE_JITTER = {4: 0.01}
DEFAULT_JITTER = 0.03
