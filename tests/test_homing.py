"""Homing the platform to its index before any move (issue 16, host/homing.py): finds on the twin
with the platform powered up at random angles from its index, the same without homing (wrong),
a missing index (HomingFailed, exit 8, nothing moved beyond the search), an e-stop while homing,
a board already homed (no move), and the twin's part: ``platform.start_angle`` and the core's
plat_homed while a move passes the index.

The truth is the twin's: the true azimuth of the platform's zero (its index), and the start
angle the preset set."""

import json
import math
import re

import numpy as np
import pytest

import host.homing
import sim.twin
from contract.registers import REGISTERS
from host.board import open_board
from host.cli import main
from host.datafile import read_datafile
from host.errors import EStop, HomingFailed, LinkLost, NfError
from host.homing import Homing, home_session, SEARCH_REVOLUTIONS
from host.procedures import find, open_session
from host.session import Instrument
from sim.twin import make_board

_CORE = REGISTERS["CORE_STATUS"]
#: Random (seeded) power-on angles from the index, degrees.
START_ANGLES = [float(a) for a in np.random.default_rng(16).uniform(0.0, 360.0, 3)]


def _wrapped_deg(a):
    return (a + 180.0) % 360.0 - 180.0


def _session(start_angle=0.0, **kw):
    s = open_session(sim=True, seed=2, settings={"platform.start_angle": start_angle}, **kw)
    s.board.set_platform_profile(s.inst.profile())
    return s


def _steps(session):
    """Step pulses the twin's platform has counted since power-on."""
    return session.board.link.transport.device.model.plat.steps


@pytest.mark.parametrize("start", START_ANGLES, ids=lambda a: f"{a:.1f}deg")
def test_find_from_a_random_start_angle_homes_then_finds_north(start):
    res = find(sim=True, seed=7, settings={"platform.start_angle": start}, samples=8)
    h = res.homing
    assert h.homed and h.steps > 0 and h.duration > 0
    assert abs(_wrapped_deg(math.degrees(h.start_angle) - start)) < 0.005     # 18″, 7 counts
    # the travel: the back-off and back, the way to the index, and what the platform ran on
    # until the host saw the index and stopped it (a poll at its cruise rate, < 8°)
    over = math.degrees(h.travel_angle) - (360.0 - start) % 360.0 - 0.2
    assert 0.0 <= over < 8.0, over
    assert abs(res.error_angle) < 4 * res.azimuth_sigma, (res.error_angle, res.azimuth_sigma)


def test_without_homing_the_same_start_angles_give_wrong_azimuths(monkeypatch):
    """home_platform made a no-op (the board's count left from where it powered up): the
    azimuths are off by degrees, far outside their 4σ. This is what the test above guards."""
    def no_homing(board, **_):
        count = board.read_reg("PLAT_COUNT")
        return Homing(homed=False, start_time=0.0, end_time=0.0, duration=0.0, steps=0,
                      travel_angle=0.0, stop_count=count, start_angle=0.0)
    monkeypatch.setattr(host.homing, "home_platform", no_homing)
    for start in START_ANGLES:
        try:
            res = find(sim=True, seed=7, settings={"platform.start_angle": start}, samples=8)
        except NfError:
            continue                                    # failing is right too
        assert abs(res.error_angle) > max(4 * res.azimuth_sigma, math.radians(0.5)), start


@pytest.mark.parametrize("start", [0.0, 0.05, 359.95])
def test_homing_next_to_the_index(start):
    """On the index (the default: the core takes only Z's rising edge), just past it (found while
    backing off) and just before it: a fraction of a degree of travel, the start angle right."""
    s = _session(start)
    h = home_session(s)
    s.close()
    assert h.homed and math.degrees(h.travel_angle) < 1.5
    assert abs(_wrapped_deg(math.degrees(h.start_angle) - start)) < 0.005


def test_already_homed_makes_no_move():
    s = _session(90.0)
    first = home_session(s)
    steps, t = _steps(s), s.board.board_time()
    again = home_session(s)
    assert first.homed and not again.homed
    assert again.steps == 0 and again.duration == 0.0 and again.stop_count == first.stop_count
    assert _steps(s) == steps and s.board.board_time() == t
    assert again.start_angle == pytest.approx(first.stop_count / s.inst.plat_cpr * 2 * math.pi)
    s.close()


def test_missing_index_fails_clearly_and_moves_nothing_further(monkeypatch, tmp_path, capsys):
    """The index line lost (``SimBoard.lose_platform_index``): ``nf-host find --sim`` exits 8
    (HomingFailed, a PlatformFault) with the message and the hint; the platform made the search
    and nothing more (no find move, the bias table never started)."""
    boards = []

    def board_without_index(*args, **kw):
        board = make_board(*args, **kw)
        board.lose_platform_index()
        boards.append(board)
        return board
    monkeypatch.setattr(sim.twin, "make_board", board_without_index)
    raw = tmp_path / "find.nfr"
    code = main(["find", "--sim", "--seed", "3", "-N", "8", "--out", str(raw)])
    err = capsys.readouterr().err
    assert code == HomingFailed.exit_code == 8
    assert "error: the platform's index was not seen in" in err
    assert "hint: check the platform encoder's index (Z) channel" in err
    model = boards[0].model
    cpr, spc = (1 << model.twin.emulator.plat_cpr_log2), model.twin.platform.params.steps_per_rev
    spc /= cpr
    search = SEARCH_REVOLUTIONS * cpr * spc
    assert search <= model.plat.steps <= search + 0.01 * cpr * spc      # and the back-off
    assert model.seq.motor_en == 0 and model.records_latched == 0
    data = read_datafile(raw)
    kinds = [e["type"] for e in data.events]
    assert "platform_move" not in kinds and "homing" not in kinds and "bias_start" not in kinds
    end = data.events[-1]
    assert end["reason"] == "error" and end["summary"]["error"].startswith("HomingFailed: ")
    # --json says the same
    assert main(["find", "--sim", "--seed", "3", "-N", "8", "--json"]) == 8
    doc = json.loads(capsys.readouterr().out)
    assert doc["error"]["type"] == "HomingFailed" and doc["error"]["exit_code"] == 8


def test_estop_while_homing_is_a_fault_and_no_step():
    s = _session(120.0)
    s.board.link.transport.device.set_inputs(estop=1)
    s.board.clear_faults()
    with pytest.raises(EStop):
        home_session(s)
    assert _steps(s) == 0
    s.close()


def test_find_reports_and_records_its_homing(tmp_path, capsys):
    """The text report's one line, the ``--json`` record and the data file's ``homing`` event;
    replay gives the same record."""
    raw = tmp_path / "find.nfr"
    argv = ["find", "--sim", "--seed", "3", "-N", "8", "--set", "platform.start_angle=300"]
    assert main(argv + ["--out", str(raw)]) == 0
    text = capsys.readouterr().out.splitlines()
    line = next(x for x in text if x.startswith("homing: "))
    assert text.index(line) == 2                     # after the azimuth and the summary
    travel = float(re.match(r"homing: index found after ([\d.]+)° of travel in", line).group(1))
    assert 60.0 < travel < 68.0 and line.endswith("; the platform had stood 300.0° from it")
    events = [e for e in read_datafile(raw).events if e["type"] == "homing"]
    assert len(events) == 1 and events[0]["homed"] is True
    assert main(["replay", str(raw), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["homing"]["homed"] is True
    assert doc["homing"]["start_angle_deg"] == pytest.approx(300.0, abs=0.005)
    assert doc["homing"]["stop_count"] == events[0]["stop_count"]


def test_campaign_homes_once():
    from host.procedures import campaign
    res = campaign(runs=2, sim=True, seed=4, samples=8, settings={"platform.start_angle": 45})
    assert [r["homing"]["homed"] for r in res["runs"]] == [True, False]


# --- the twin ---------------------------------------------------------------------------------

def test_start_angle_places_the_platform_and_defaults_to_the_index():
    default = sim.twin.build_setup("paper", seed=1)
    assert default.emulator.pi0 == 1 << 31          # the middle of count 0: as before
    setup = sim.twin.build_setup("paper", seed=1, overrides={"platform.start_angle": 90})
    cpr = 1 << setup.emulator.plat_cpr_log2
    assert setup.emulator.pi0 >> 32 == cpr // 4
    with pytest.raises(ValueError, match="start_angle"):
        sim.twin.build_setup("paper", overrides={"platform.start_angle": 400})


def test_a_start_angle_between_counts_stands_in_the_middle_of_its_count():
    # 105° of a 1024-count encoder is count 298.67: the platform stands at 298.5, where the
    # host takes a still platform to be (it was at 299.17: a third of a count, 7′, off)
    setup = sim.twin.build_setup("paper", seed=1, overrides={"platform.start_angle": 105,
                                                             "platform.encoder_cpr_log2": 10})
    assert setup.emulator.pi0 == (298 << 32) + (1 << 31)


def test_core_is_homed_when_a_fast_move_passes_the_index_not_before():
    """Polled during a fast move 20° across the index (it stands 10° before it), the core's
    plat_homed turns on when the platform has passed the index, while the move goes on."""
    dev = make_board("paper", seed=1, overrides={"platform.start_angle": 350})
    b = open_board(device=dev)
    b.set_platform_profile(Instrument.from_preset(dev.model.twin.preset).profile())
    cpr = 1 << dev.model.twin.emulator.plat_cpr_log2
    plat = dev.model.plat
    b.move_platform(cpr // 18, wait=False)
    seen = []
    while not b.platform_state()["settled"]:
        homed = bool(_CORE.unpack(b.read_reg("CORE_STATUS"))["plat_homed"])
        t = dev.model.tick          # the core sees the encoder a few cycles late
        seen.append((homed, plat.position(t - 1000) >= cpr, plat.position(t) >= cpr,
                     b.platform_state()["moving"]))
        b.link.poll()
    assert all(was_past <= homed <= past for homed, was_past, past, _ in seen), seen
    assert any(homed and moving for homed, _, _, moving in seen)
    assert any(not homed for homed, *_ in seen)
    b.close()


def test_board_reset_in_a_homing_move_is_link_lost():
    """Homing runs just after power-on, where the time base of a board that restarted may
    already be past the host's last reading: the controller idle in mid-move says it."""
    s = _session(180.0)
    dev = s.board.link.transport.device
    real_read = dev.read

    def read(size=65536):          # once the search has turned the platform past its start
        m = dev.model
        if not dev.resets and not dev.pending and m.plat.pi(m.tick) > m.twin.emulator.pi0:
            dev.reset()
            dev.run_for(dev.idle_ticks * 8)      # its time base is past the host's last read
        return real_read(size)
    dev.read = read
    with pytest.raises(LinkLost, match="restarted under the host: its platform controller is idle"):
        home_session(s)
    assert dev.resets == 1
    s.close()


def test_homing_with_stepped_moves():
    """The board model's exact stepping (fast moves off): the velocity settings written just
    before PLAT_GO take effect (a real link puts cycles between them; the in-process twin
    lets two pass, ``sim.board``), the search stops at the index."""
    dev = make_board("paper", seed=1, fast_moves=False, overrides={"platform.start_angle": 359})
    s = open_session(sim=True, seed=1)          # the instrument, then this board behind it
    s.board.close()
    s.board = open_board(device=dev)
    s.board.set_platform_profile(s.inst.profile())
    h = home_session(s)
    assert h.homed and abs(_wrapped_deg(math.degrees(h.start_angle) - 359)) < 0.005
    assert math.degrees(h.travel_angle) < 1.2 + 8.0        # and what it ran on past the index
    s.close()
