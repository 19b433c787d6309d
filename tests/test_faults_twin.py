"""Faults injected into the twin (issue 7, ``docs/faults.md``) and what the host makes of them:
e-stop during a platform move and during a dwell, drive-fault inputs, a stalled bias motor (marks
stop: sequencer mark timeout), the board restarting under the host, and a host that stops reading
while the stream is on (the USB bridge drops bytes).

Each fault is injected by :class:`Injector`, a byte device in front of the twin's
:class:`sim.board.SimBoard` that runs ``action(board)`` once, in the first read after
``when(board)`` holds; the board's own fault hooks do the rest. Expected behaviour is checked on
the instrument model's state (the reference: what the gateware models did) and on the exit codes
of ``docs/exit-codes.md``."""

import math

import numpy as np
import pytest

import sim.twin
from contract.states import (MotionState, MOT_CAUSE_FOLLOW, SeqState, SEQ_CAUSE_ESTOP,
                             SEQ_CAUSE_DRIVE)
from contract.protocol import Deframer, FLAG, FrameType
from contract.record import decode_records
from contract.registers import FaultBit
from host import procedures
from host.cli import main
from host.datafile import read_datafile
from host.errors import EStop, BiasFault, PlatformFault, LinkLost

EAST = math.radians(42.75)          # platform angle of east for the paper preset


class Injector:
    """A byte device in front of a SimBoard: ``action(board)`` runs once, at the first read in
    which ``when(board)`` is true. Keeps every byte delivered (what "arrived")."""

    def __init__(self, dev, when, action):
        self.dev, self.when, self.action = dev, when, action
        self.fired_at = None
        self.delivered = bytearray()

    def __getattr__(self, name):
        return getattr(self.dev, name)

    def write(self, data):
        return self.dev.write(data)

    def read(self, size=65536):
        if self.fired_at is None and self.when(self.dev):
            self.fired_at = self.dev.model.tick
            self.action(self.dev)
        out = self.dev.read(size)
        self.delivered += out
        return out


@pytest.fixture
def inject(monkeypatch):
    """``inject(when, action, **board_options)``: the next ``--sim`` board is an Injector;
    returns the list it is appended to."""
    made = []
    real = sim.twin.make_board

    def install(when, action, *, fast_moves=True, **options):
        def make_board(*args, **kwargs):
            kwargs["fast_moves"] = fast_moves
            board = real(*args, **kwargs)
            for name, value in options.items():       # SimBoard options, e.g. bridge_buffer
                setattr(board, name, value)
            dev = Injector(board, when, action)
            made.append(dev)
            return dev
        monkeypatch.setattr(sim.twin, "make_board", make_board)
        return made
    return install


def moving(board):
    return board.model.motion.state not in (MotionState.IDLE, MotionState.DONE) \
        and board.model.motion.steps_issued > 200


def in_dwell(records):
    """``when``: once ``records`` records have been latched."""
    return lambda board: board.model.records_latched >= records


def records_in(data):
    frames = [f for f in Deframer().feed(bytes(data) + bytes([FLAG]))
              if f.type is FrameType.RECORD]
    return decode_records(b"".join(f.body for f in frames))


def settle(dev):
    """Run the board a little (the model acts on an input level in its next cycle; on the real
    board time runs on by itself); returns the model."""
    dev.run_for(1000)
    return dev.model


def stopped(model):
    """The motors are off: sequencer not driving the table, platform not stepping."""
    return not model.seq.motor_en and model.motion.state in (
        MotionState.IDLE, MotionState.DONE, MotionState.FAULT) and not model.motion.enable


# --- e-stop and drive faults -------------------------------------------------------------

def test_estop_during_a_platform_move(inject, tmp_path, capsys):
    made = inject(moving, lambda b: b.set_inputs(estop=1), fast_moves=False)
    out = tmp_path / "estop-move.nfr"
    code = main(["find", "--sim", "--seed", "2", "--east", "42.75", "--out", str(out)])
    assert code == EStop.exit_code == 8
    err = capsys.readouterr().err
    assert "ESTOP" in err and "hint:" in err
    dev = made[0]
    assert dev.fired_at is not None
    model = settle(dev)
    assert model.motion.state == MotionState.FAULT and model.seq.state == SeqState.FAULT
    assert model.seq.fault_cause & SEQ_CAUSE_ESTOP
    assert stopped(model)
    steps = model.motion.steps_issued
    dev.run_for(dev.idle_ticks * 8)                 # nothing moves afterwards
    assert model.motion.steps_issued == steps
    data = read_datafile(out)
    assert data.events[-1]["reason"] == "error" and "EStop" in data.events[-1]["summary"]["error"]
    assert np.array_equal(data.records, records_in(dev.delivered))


def test_estop_during_a_dwell(inject, tmp_path):
    made = inject(in_dwell(20), lambda b: b.set_inputs(estop=1))
    with pytest.raises(EStop, match="ESTOP"):
        procedures.find(sim=True, seed=3, east_angle=EAST, out=str(tmp_path / "e.nfr"))
    model = settle(made[0])
    assert model.seq.state == SeqState.FAULT and model.seq.fault_cause & SEQ_CAUSE_ESTOP
    assert stopped(model)
    assert model.fault_status() & FaultBit.ESTOP


def test_platform_drive_fault_during_a_move(inject, capsys):
    made = inject(moving, lambda b: b.set_inputs(plat_fault=1), fast_moves=False)
    assert main(["find", "--sim", "--seed", "2", "--east", "42.75"]) == PlatformFault.exit_code
    assert "PLAT_DRIVE" in capsys.readouterr().err
    model = settle(made[0])     # the bias table stopped by the host (the drive fault is the
                                # platform's only): the safe state after an error
    assert model.motion.state == MotionState.FAULT and stopped(model)


def test_bias_drive_fault_during_a_dwell(inject):
    made = inject(in_dwell(20), lambda b: b.set_inputs(bias_fault=1))
    with pytest.raises(BiasFault, match="BIAS_DRIVE"):
        procedures.find(sim=True, seed=3, east_angle=EAST)
    model = settle(made[0])
    assert model.seq.state == SeqState.FAULT and model.seq.fault_cause & SEQ_CAUSE_DRIVE
    assert stopped(model)


# --- a stalled bias motor --------------------------------------------------------------------

def test_bias_motor_stall_is_a_mark_timeout(inject, tmp_path, capsys):
    made = inject(in_dwell(20), lambda b: b.stall_table())
    out = tmp_path / "stall.nfr"
    assert main(["find", "--sim", "--seed", "5", "--east", "42.75", "--turns", "8",
                 "--out", str(out)]) == 8
    err = capsys.readouterr().err
    assert "BIAS_FAULT" in err
    dev = made[0]
    model = dev.model
    assert model.seq.state == SeqState.FAULT
    assert not model.seq.fault_cause & (SEQ_CAUSE_ESTOP | SEQ_CAUSE_DRIVE)   # the timeout
    # the fault came within the mark timeout the find configures (10 s) after the last mark
    last = read_datafile(out).records["t_mark"].astype(np.int64).max()
    assert (model.tick - last) / model.clock_hz < 10.0 + 2 * 0.25 * 16
    assert len(read_datafile(out).records) == len(records_in(dev.delivered))


# --- a stalled platform --------------------------------------------------------------------

def test_stalled_platform_is_a_following_error():
    from host.board import open_board, PlatformProfile
    dev = sim.twin.make_board("paper", seed=1, fast_moves=False)
    b = open_board(device=dev)
    try:
        inst = procedures.Instrument.from_preset(dev.model.twin.preset)
        p = inst.profile()
        b.set_platform_profile(PlatformProfile(
            v_max=p.v_max, v_approach=p.v_approach, accel=p.accel,
            steps_per_count=p.steps_per_count, timeout=20.0, follow_steps=64))
        b.bias_start()            # as in a find (with the table idle see docs/faults.md, open)
        dev.stall_platform()
        start = b.read_reg("PLAT_COUNT")
        with pytest.raises(PlatformFault, match="PLAT_FAULT"):
            b.move_platform(start + 20_000, timeout=30.0)
        model = settle(dev)
        assert model.motion.state == MotionState.FAULT
        assert model.motion.fault_cause & MOT_CAUSE_FOLLOW and not model.motion.enable
        assert b.read_reg("PLAT_COUNT") == start
        assert 64 <= model.motion.steps_issued < 64 + 8           # stopped at the limit
    finally:
        b.close()


# --- the board restarts ------------------------------------------------------------------

@pytest.mark.parametrize("when", ["dwell", "move"])
def test_board_reset_while_the_host_runs(inject, when, tmp_path, capsys):
    # "move": a move of the find, after homing (tests/test_homing.py resets in a homing move)
    cond = in_dwell(20) if when == "dwell" else lambda b: moving(b) and b.model.records_latched
    made = inject(cond, lambda b: b.reset(), fast_moves=when == "dwell")
    out = tmp_path / "reset.nfr"
    assert main(["find", "--sim", "--seed", "7", "--east", "42.75", "--out", str(out)]) == \
        LinkLost.exit_code == 7
    err = capsys.readouterr().err
    assert "restarted" in err and "time base went back" in err
    assert made[0].resets == 1
    data = read_datafile(out)
    assert data.events[-1]["reason"] == "error"
    assert np.array_equal(data.records, records_in(made[0].delivered))


# --- a host that stops reading -----------------------------------------------------------

class StallAt:
    """Progress that, once the first fine dwell has ``at`` samples, stops reading for
    ``seconds`` of board time while the board runs on (the host stalled)."""

    def __init__(self, devices, *, at=5, seconds=16.0):
        self.devices, self.at, self.seconds = devices, at, seconds
        self.stalled = False

    def step(self, done, total=None, label=""):
        if label.startswith("fine find 1/2") and done >= self.at and not self.stalled:
            self.stalled = True
            dev = self.devices[0]
            dev.run_for(round(self.seconds * dev.model.clock_hz))

    def message(self, text):
        pass


def test_host_stalled_with_the_stream_on(inject, tmp_path):
    made = inject(lambda b: False, None, bridge_buffer=128)
    progress = StallAt(made)
    out = tmp_path / "stall.nfr"
    res = procedures.find(sim=True, seed=9, east_angle=EAST, out=str(out), progress=progress)
    dev = made[0]
    assert progress.stalled and dev.bridge_drops > 0
    data = read_datafile(out)
    # every record latched and not in the file is counted missing
    missing = dev.model.records_latched - len(data.records)
    assert missing >= 2
    assert res["link"]["records_missing"] == missing
    assert res["link"]["crc_errors"] + res["link"]["framing_errors"] >= 1
    assert "seq_gap" in "".join(res["left_out_reasons"])
    err = (res["azimuth"] - res["true_azimuth"] + math.pi) % (2 * math.pi) - math.pi
    assert abs(err) < 4 * res["azimuth_sigma"]
