"""Gateware of the north finder's acquisition board (Amaranth 0.5).

The board contract it implements (record, register map and bitfields, protocol, widths) is
:mod:`contract`, which the host (`host`) and the twin (`sim`) import without Amaranth.
"""
