"""The board contract (contract/): plain Python the host and the twin run on without Amaranth, and
bitfields the gateware, the twin and the fake board agree with."""

import importlib
import json
import pkgutil
import random
import subprocess
import sys
from pathlib import Path

import pytest

import contract
from contract.registers import REGISTERS, Register, Field, Access, Command
from contract.states import SeqState, MotionState

ROOT = Path(__file__).resolve().parents[1]

#: Run before the code under test: every import of amaranth (or a submodule) fails, and each
#: attempt is reported on stderr at exit.
BLOCK_AMARANTH = """
import atexit, sys
attempts = []
class _NoAmaranth:
    def find_spec(self, name, path=None, target=None):
        if name == "amaranth" or name.startswith("amaranth."):
            attempts.append(name)
            raise ImportError(f"amaranth is blocked ({name})")
        return None
sys.meta_path.insert(0, _NoAmaranth())
atexit.register(lambda: attempts and print("AMARANTH IMPORTED:", attempts, file=sys.stderr))
"""


def _run(code, *args):
    return subprocess.run([sys.executable, "-c", BLOCK_AMARANTH + code, *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def test_find_runs_without_amaranth():
    """``nf-host find --sim`` (host and twin) with amaranth unimportable: exit 0, an azimuth."""
    proc = _run("import runpy; sys.argv = ['nf-host', *sys.argv[1:]]\n"
                "runpy.run_module('host', run_name='__main__', alter_sys=True)",
                "find", "--sim", "--dwell", "8", "--json")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "AMARANTH IMPORTED" not in proc.stderr
    result = json.loads(proc.stdout)
    assert result["ok"] and 0 <= result["azimuth_deg"] < 360


def test_contract_imports_no_amaranth():
    """Every module of the contract imports without amaranth and without the gateware."""
    proc = _run("import importlib, pkgutil, contract\n"
                "names = [m.name for m in pkgutil.iter_modules(contract.__path__, 'contract.')]\n"
                "for n in names: importlib.import_module(n)\n"
                "print(len(names), sorted(m for m in sys.modules if m.split('.')[0] in "
                "('amaranth', 'hdl')))")
    assert proc.returncode == 0, proc.stderr
    count, loaded = proc.stdout.split(" ", 1)
    assert int(count) >= 8 and loaded.strip() == "[]"
    assert "AMARANTH IMPORTED" not in proc.stderr


def test_contract_modules_say_what_they_are():
    for mod in pkgutil.iter_modules(contract.__path__, "contract."):
        assert importlib.import_module(mod.name).__doc__, mod.name


# --- bitfields -----------------------------------------------------------------------------

FIELDED = [reg for reg in REGISTERS if reg.fields]


def test_every_register_with_bit_ranges_has_fields():
    assert {reg.name for reg in FIELDED} >= {
        "CORE_STATUS", "BIAS_STATUS", "PLAT_STATUS", "ACC_STATUS", "DECODER_ERRORS",
        "LINK_UART_ERRORS", "STREAM_CTRL", "PLAT_CONFIG"}
    for reg in REGISTERS:                 # no hand-written bit range is left in a doc
        assert "[" not in reg.doc and "bit " not in reg.doc, reg.name


@pytest.mark.parametrize("reg", FIELDED, ids=lambda r: r.name)
def test_fields_fit_and_do_not_overlap(reg):
    used = 0
    for f in reg.fields:
        assert f.width >= 1 and f.offset >= 0 and f.offset + f.width <= reg.width, f
        mask = ((1 << f.width) - 1) << f.offset
        assert not used & mask, f
        used |= mask
    assert len({f.name for f in reg.fields}) == len(reg.fields)
    assert reg.fields == tuple(sorted(reg.fields, key=lambda f: f.offset))


@pytest.mark.parametrize("reg", FIELDED, ids=lambda r: r.name)
def test_pack_unpack_round_trip(reg):
    rng = random.Random(reg.name)
    for _ in range(200):
        values = {f.name: rng.randrange(1 << f.width) for f in reg.fields}
        word = reg.pack(**values)
        assert 0 <= word < 1 << reg.width
        assert reg.unpack(word) == values
        junk = rng.randrange(1 << reg.width)             # bits outside the fields are ignored
        assert reg.pack(**reg.unpack(junk)) == junk & sum(((1 << f.width) - 1) << f.offset
                                                          for f in reg.fields)


def test_pack_refuses_what_does_not_fit():
    reg = REGISTERS["BIAS_STATUS"]
    with pytest.raises(ValueError):
        reg.pack(state=8)
    with pytest.raises(ValueError):
        reg.pack(turn=-1)
    with pytest.raises(KeyError):
        reg.pack(running=1)
    with pytest.raises(KeyError):
        reg.field("running")


def test_bad_fields_are_refused():
    from contract.registers import RegisterMap
    for fields in ((Field("a", 0, 4, ""), Field("b", 3, 2, "")),      # overlap
                   (Field("a", 30, 4, ""),),                            # beyond 32 bits
                   (Field("a", 4, 1, ""), Field("b", 0, 1, ""))):       # out of order
        with pytest.raises(ValueError):
            RegisterMap([Register("X", 32, Access.RO, "", fields=fields)])


def test_register_doc_comes_from_fields():
    reg = REGISTERS["BIAS_STATUS"]
    assert reg.description.startswith("[2:0] SeqState, [15:8] turn in this direction, [16] fault")
    assert REGISTERS["DECODER_ERRORS"].description == \
        "illegal transitions, wrapping: [15:0] RLG, [31:16] bias encoder"


# --- the gateware, the twin and the fake board agree with the contract ----------------------

# concrete values: (register, fields)
CASES = [
    ("BIAS_STATUS", dict(state=SeqState.BACKWARD, turn=5, fault=0, fault_cause=0, motor_en=1,
                         motor_dir=0)),
    ("BIAS_STATUS", dict(state=SeqState.FAULT, turn=255, fault=1, fault_cause=6, motor_en=0,
                         motor_dir=1)),
    ("PLAT_STATUS", dict(state=MotionState.APPROACH, moving=1, settled=0, fault=0, fault_cause=0,
                         enable=1, dir=1)),
    ("PLAT_STATUS", dict(state=MotionState.FAULT, moving=0, settled=0, fault=1, fault_cause=9,
                         enable=0, dir=0)),
    ("CORE_STATUS", dict(error_flags=5, index_seen=1, plat_homed=0, fifo_level=16)),
    ("ACC_STATUS", dict(busy=0, done=1, count=48, flags=0b10_0000_0101)),
    ("DECODER_ERRORS", dict(rlg=0xFFFF, bias=3)),
    ("LINK_UART_ERRORS", dict(frame_errors=7, overruns=0x8001)),
]


def test_concrete_words():
    """A few words written out bit by bit from the gateware's layout."""
    assert REGISTERS["BIAS_STATUS"].pack(**CASES[0][1]) == 2 | 5 << 8 | 1 << 20
    assert REGISTERS["PLAT_STATUS"].pack(**CASES[2][1]) == 4 | 1 << 4 | 1 << 12 | 1 << 13
    assert REGISTERS["ACC_STATUS"].pack(**CASES[5][1]) == 2 | 48 << 2 | 0b10_0000_0101 << 16


@pytest.mark.parametrize("name, values", CASES)
def test_gateware_status_word_matches_pack(name, values):
    """hdl.instrument composes its status words with hdl.status.status_word; with constants of the
    gateware signals' widths it gives the contract's word."""
    amaranth = pytest.importorskip("amaranth")
    from hdl.status import status_word
    reg = REGISTERS[name]
    widths = {"state": 3} if name in ("BIAS_STATUS", "PLAT_STATUS") else {}  # 3-bit state ports
    consts = {f.name: amaranth.Const(int(values[f.name]), widths.get(f.name, f.width))
              for f in reg.fields}
    assert amaranth.Const.cast(status_word(reg, **consts)).value == reg.pack(**values)


def test_twin_status_words_match_contract():
    """The twin's instrument model encodes BIAS_STATUS, PLAT_STATUS and ACC_STATUS by the
    contract."""
    from sim.instrument_model import InstrumentModel
    from sim.twin import build_setup
    model = InstrumentModel(build_setup("ideal", seed=1))
    for name, values in CASES[:2]:
        for key, value in values.items():
            setattr(model.seq, key, value)
        assert REGISTERS[name].unpack(model.status(name)) == values
    for name, values in CASES[2:4]:
        for key, value in values.items():
            if key != "moving":
                setattr(model.motion, key, value)
        got = REGISTERS[name].unpack(model.status(name))
        assert got == {**values, "moving": int(values["state"] in range(1, 6))}
    core = REGISTERS["CORE_STATUS"].unpack(model.status("CORE_STATUS"))
    assert core["error_flags"] == 0 and core["fifo_level"] == 0


def test_fake_board_status_words_match_gateware():
    """The fake board's BIAS_STATUS bit 20 is the motor enable and its PLAT_STATUS has dir,
    as in the gateware."""
    from sim.doubles.fake_board import FakeBoard
    fake = FakeBoard()
    bias = REGISTERS["BIAS_STATUS"]
    assert bias.unpack(fake._status(bias))["motor_en"] == 0
    fake.bias_state, fake.bias_dir = SeqState.BACKWARD, 0
    got = bias.unpack(fake._status(bias))
    assert got["state"] == SeqState.BACKWARD and got["motor_en"] == 1 and got["motor_dir"] == 0
    plat = REGISTERS["PLAT_STATUS"]
    assert plat.unpack(fake._status(plat))["dir"] == 0
    fake.regfile["PLAT_TARGET"] = 1000
    fake.regfile["PLAT_MOVE_STEPS"] = 900
    fake._command(REGISTERS["COMMAND"], Command.PLAT_GO)
    got = plat.unpack(fake._status(plat))
    assert got["state"] == MotionState.CRUISE and got["enable"] == 1 and got["dir"] == 1
    fake.regfile["PLAT_CONFIG"] = 1                     # dir_invert
    fake.plat_state = MotionState.DONE
    fake._command(REGISTERS["COMMAND"], Command.PLAT_GO)
    assert plat.unpack(fake._status(plat))["dir"] == 0
