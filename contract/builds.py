"""Where a build puts its bitstream: ``hdl.build`` writes there and ``nf-host load`` reads there."""

from pathlib import Path

__all__ = ["BOARD_FAMILIES", "build_dir", "bitstream_path"]

#: FPGA family of each board that has a build.
BOARD_FAMILIES = {"ulx3s-25f": "ecp5", "icehx8k-evn": "ice40"}


def build_dir(board, variant):
    """The build directory of ``board``'s ``variant``: ``build/BOARD`` for the bring-up
    bitstream, ``build/BOARD-VARIANT`` for the others."""
    return Path("build") / (board if variant == "bringup" else f"{board}-{variant}")


def bitstream_path(board, variant, out_dir=None):
    """The bitstream file of a build: ``top.bit`` (ECP5) or ``top.bin`` (iCE40) in ``out_dir``
    (default :func:`build_dir`)."""
    folder = Path(out_dir) if out_dir is not None else build_dir(board, variant)
    return folder / ("top.bit" if BOARD_FAMILIES[board] == "ecp5" else "top.bin")
