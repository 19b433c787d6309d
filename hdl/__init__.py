"""Gateware of the north finder's acquisition board (Amaranth 0.5).

The record layout (`hdl.record`) and the core's parameters (`hdl.params`) are the
definitions that the host (`host`) and the twin (`sim`) import as well.
"""
