"""The protocol's Python side: CRC, stuffing, the deframer's resynchronisation; the register map."""

import random
from pathlib import Path

import pytest

from contract.protocol import (crc16, stuff, encode_frame, decode_content, Deframer, Frame,
                               FrameType, ProtocolError, FLAG, ESC, MAX_CONTENT, read_command)
from contract.registers import REGISTERS, registers_markdown, Access

ROOT = Path(__file__).resolve().parents[1]


def test_crc16_check_value():
    # the catalogued check value of CRC-16/CCITT-FALSE
    assert crc16(b"123456789") == 0x29B1
    content = b"\x01\x02\x03"
    c = crc16(content)
    assert crc16(content + bytes([c >> 8, c & 0xFF])) == 0


def test_crc16_is_amaranths_catalogued_algorithm():
    """The contract's algorithm is amaranth.lib.crc's CRC-16/CCITT-FALSE (the gateware's CRC,
    hdl.framing), and the host's software CRC agrees with that library's on random content."""
    from amaranth.lib.crc import Algorithm, catalog
    from contract.protocol import CRC_ALGORITHM
    from hdl.framing import CRC_PARAMETERS
    assert repr(Algorithm(**CRC_ALGORITHM)) == repr(catalog.CRC16_CCITT_FALSE)
    assert repr(CRC_PARAMETERS.algorithm) == repr(catalog.CRC16_CCITT_FALSE)
    assert CRC_PARAMETERS.residue() == 0          # a good frame's content leaves 0: crc16(...) == 0
    rng = random.Random(7)
    for size in [0, 1, 2, 5, 64, MAX_CONTENT]:
        data = bytes(rng.randrange(256) for _ in range(size))
        assert crc16(data) == CRC_PARAMETERS.compute(data), size


def test_gateware_state_ports_take_the_contracts_enums():
    """The sequencer's and the motion controller's ``state`` ports are shaped by the contract's
    enums (3 bits), so a new state cannot outgrow the port unnoticed."""
    from amaranth import unsigned
    from amaranth.hdl import Fragment
    from contract.states import SeqState, MotionState
    from hdl.motion import PlatformMotion
    from hdl.sequencer import BiasSequencer
    for component, enum in ((BiasSequencer(), SeqState), (PlatformMotion(), MotionState)):
        assert component.signature.members["state"].shape is enum
        assert component.state.shape() == unsigned(3)
        Fragment.get(component, None)       # elaborated: it builds, and is not left unused
    assert max(SeqState) < 8 and max(MotionState) < 8


def test_stuffing_round_trip_with_flag_and_escape_bytes():
    rng = random.Random(0)
    frames = []
    for i in range(200):
        body = bytes(rng.choice([FLAG, ESC, rng.getrandbits(8)]) for _ in range(rng.randint(0, 60)))
        frames.append((rng.choice(list(FrameType)), i & 0xFF, body))
    wire = b"".join(encode_frame(*f) for f in frames)
    assert FLAG not in wire.replace(bytes([FLAG]), b"")          # trivially: flags only as delimiters
    got = Deframer().feed(wire)
    assert [(f.type, f.tag, f.body) for f in got] == frames


def test_deframer_resynchronises_and_counts():
    good = read_command(5, 3, 2)
    d = Deframer()
    wire = bytes(range(1, 100)) + good + good[:4] + bytes([FLAG]) + bytes([ESC, FLAG]) + good
    bad_crc = bytearray(good)
    bad_crc[4] ^= 0x01
    frames = d.feed(wire + bytes(bad_crc) + bytes(MAX_CONTENT + 10) + good)
    assert [f.tag for f in frames] == [5, 5, 5]
    # CRC errors: 99 garbage bytes before a flag, the flipped bit; framing errors: the runt (3
    # bytes), the aborted frame (escape then flag), the oversize frame
    assert d.crc_errors == 2 and d.framing_errors == 3


def test_decode_content_errors():
    with pytest.raises(ProtocolError):
        decode_content(b"\x01\x02")
    with pytest.raises(ProtocolError):
        decode_content(b"\x01\x02\x03\x00\x00")


def test_register_map_is_consistent():
    used = set()
    for reg in REGISTERS:
        span = set(range(reg.address, reg.address + reg.words))
        assert not span & used, reg.name
        used |= span
        assert reg.reset < (1 << reg.width)
    assert used == set(range(REGISTERS.size))
    assert REGISTERS["MAGIC"].address == 0 and REGISTERS["MAGIC"].access is Access.RO


def test_registers_doc_is_up_to_date():
    assert (ROOT / "docs" / "registers.md").read_text() == registers_markdown()
