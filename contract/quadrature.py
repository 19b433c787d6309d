"""The quadrature channel convention shared by the decoders (hdl.quadrature), the emulator and
the twin's stimulus and models.

Counting up, A leads B, and the states run (A,B) = (0,0) → (1,0) → (1,1) → (0,1) → (0,0). The
*reference edge* is the edge between (0,0) and (1,0): A rising when counting up, A falling (with
B low) when counting down, i.e. the same point of the fringe pattern in both directions. Its
canonical count is the count on the (1,0) side.
"""

__all__ = ["quadrature_phase", "REF_PHASE", "channel_levels"]


def quadrature_phase(a, b):
    """Gray-decoded position within one quadrature cycle (0..3) of the levels ``a``, ``b``:
    increasing when counting up."""
    return ((b & 1) << 1) | ((a ^ b) & 1)


#: Gray-decoded state on the count side of the reference edge: (A,B) = (1,0).
REF_PHASE = 1


def channel_levels(position):
    """(A, B) levels at ``position`` counts (x4): counting up, A leads B."""
    u = position % 4
    return int(u in (1, 2)), int(u in (2, 3))
