"""The self-test board's contract (contract/selftest.py) against the twin's physics, the host's
side of a self-test board (host.selftest: session, verdict, report), and the self-test top's
elaboration for both boards. The board itself runs in tests/hdl/test_selftest.py."""

import math
import random

import pytest

from contract import selftest as ST
from contract.emulator import ONE
from contract.registers import BoardFlag
from host import selftest as HS
from host.output import format_result
from sim.physics.earth import earth_rate


@pytest.mark.parametrize("clock_hz", [100_000_000, 48_000_000, 1_000_000])
def test_rate_table_is_the_twins_earth_rate_and_bias(clock_hz):
    entries, shift = ST.rate_table(ST.INSTRUMENT, clock_hz)
    n = ST.INSTRUMENT.plat_cpr
    assert len(entries) == n
    half = 1 << (ST.ENTRY_WIDTH - 1)
    assert all(-half <= e < half for e in entries)
    assert max(abs(e) for e in entries) >= half // 2       # the smallest shift
    unit = ST.INSTRUMENT.q * clock_hz / ONE                  # rad/s per 2^-64 count per tick
    for c in (0, 1, 77, n // 3, n - 1):
        h = ST.TRUE_AZIMUTH + 2 * math.pi * (c + 0.5) / n
        want = float(earth_rate(latitude=ST.LATITUDE, heading=h)) + ST.BIAS
        assert abs((entries[c] << shift) * unit - want) <= 2 ** shift * unit / 2 * 1.0001


def test_azimuth_quantisation_bound():
    # one table unit of rate difference over 2 Omega_h: 0.2″ at 20-bit entries
    q = ST.azimuth_quantisation(ST.INSTRUMENT, 100_000_000)
    assert 0.02 < math.degrees(q) * 3600 < 0.5


def _rates_tick_by_tick(entries, shift, counts, bias_en):
    """The rate generator's registers stepped tick by tick (the RTL's description: a ROM read,
    an entry register zeroed until ``bias_en`` was high, a sticky ``started``)."""
    rom = entry = started = 0
    out = []
    for c, en in zip(counts, bias_en):
        out.append(entry << shift)
        rom, entry, started = entries[c % len(entries)], rom if started else 0, started | en
    return out


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_reference_rates_against_the_registers_tick_by_tick(seed):
    rng = random.Random(seed)
    entries = [rng.randrange(-1000, 1000) for _ in range(16)]
    n = 400
    counts, c = [], rng.randrange(-40, 40)
    for t in range(n):
        if rng.random() < 0.2:
            c += rng.choice((-1, 1, 17))
        counts.append(c)
    start = rng.randrange(0, 200) if seed != 7 else None
    bias_en = [int(start is not None and t >= start and rng.random() < 0.7) for t in range(n)]
    if start is not None:
        bias_en[start] = 1
    want = _rates_tick_by_tick(entries, 3, counts, bias_en)
    changes = [(t, c) for t, c in enumerate(counts) if t == 0 or c != counts[t - 1]]
    got = ST.reference_rates(entries, 3, changes, start)
    per_tick = [r for (t0, r), (t1, _) in zip(got, got[1:] + [(n, None)]) for _ in range(t1 - t0)]
    assert per_tick[:n] == want
    assert got[0] == (0, 0) and all(a[1] != b[1] for a, b in zip(got, got[1:]))


def test_emulator_params_run_the_instrument_at_its_rates():
    emu = ST.INSTRUMENT.emulator_params(100_000_000)
    rev_ticks = ONE / emu.omega_max
    assert rev_ticks == pytest.approx(2e8, rel=1e-9)
    assert emu.plat_position(emu.pi0) == ST.INSTRUMENT.plat_start
    assert emu.omega_max <= emu.max_omega(4)


def test_host_on_a_selftest_board():
    inst = HS.instrument()
    assert (inst.plat_cpr, inst.turns, inst.steps_per_count) == (1024, 8, 1.0)
    assert HS.latitude(None) == ST.LATITUDE == HS.latitude(ST.LATITUDE)
    with pytest.raises(ValueError, match="self-test"):
        HS.latitude(math.radians(45.0))
    assert HS.truth()["selftest"] and HS.truth()["true_azimuth"] == ST.TRUE_AZIMUTH
    sigma = math.radians(3 / 3600)
    ok = HS.verdict(azimuth=ST.TRUE_AZIMUTH + 2 * sigma, sigma=sigma, bias=ST.BIAS,
                    clock_hz=100_000_000)
    bad = HS.verdict(azimuth=ST.TRUE_AZIMUTH - 5 * sigma, sigma=sigma, bias=0.0,
                     clock_hz=100_000_000)
    assert ok["passed"] and not bad["passed"]
    assert bad["error_angle"] == pytest.approx(-5 * sigma)
    assert ok["tolerance_angle"] == pytest.approx(4 * sigma + ok["quantisation_angle"])
    text = format_result("find", {"azimuth": ST.TRUE_AZIMUTH, "azimuth_sigma": sigma,
                                  "selftest": bad})
    assert text.startswith("SELF-TEST board") and "not a north find" in text
    assert "self-test FAILED" in text and "123°27′24.1″" in text


def test_board_flag():
    assert BoardFlag.SELFTEST not in (BoardFlag.SIMULATED | BoardFlag.RTL)


@pytest.mark.parametrize("board", ["ulx3s-25f", "icehx8k-evn"])
def test_selftest_top_elaborates(board):
    from hdl.build import BOARDS, load_pinout, pinout_resources
    from hdl.top import AcquisitionTop
    b = BOARDS[board]
    platform = b.make_platform()
    platform.add_resources(pinout_resources(b, platform, load_pinout(b.pinout_path)))
    top = AcquisitionTop(variant="selftest")
    plan = platform.prepare(top, name="top")
    text = plan.files["top.il"]
    assert "selftest" in text and "rate" in text
    assert top.divisor == round(top.clock.f_out_hz / top.baud)


@pytest.mark.parametrize("flags", [BoardFlag.SELFTEST, BoardFlag(0)])
def test_open_session_on_a_selftest_board(monkeypatch, flags):
    """A board that says SELFTEST gets the emulated instrument, latitude and truth; any other
    board still needs --latitude (and gets the preset's instrument)."""
    import host.session
    from host.board import open_board
    from host.errors import UsageError
    from sim.doubles.fake_board import FakeBoard
    monkeypatch.setattr(host.session, "open_board",
                        lambda url: open_board(device=FakeBoard(board_flags=flags)))
    if not flags:
        with pytest.raises(UsageError, match="--latitude"):
            host.session.open_session(device="fake")
        s = host.session.open_session(device="fake", latitude=math.radians(45.0))
        assert s.truth is None and s.inst.plat_cpr != 1024
        s.close()
        return
    with host.session.open_session(device="fake") as s:
        assert s.board.info.selftest and s.latitude == ST.LATITUDE
        assert s.inst == HS.instrument() and s.truth == HS.truth()
    with pytest.raises(UsageError, match="self-test"):
        host.session.open_session(device="fake", latitude=math.radians(45.0))


def test_selftest_clock_is_a_pll_setting():
    """The ECP5 self-test's PLL makes its clock from the oscillator, its VCO in 400-800 MHz
    (the ECP5 EHXPLLL's range) and the UART divisor at 3 Mbaud whole."""
    from contract.params import BAUD
    from hdl.top import SELFTEST_CLOCKS, SYSTEM_CLOCKS
    clock = SELFTEST_CLOCKS["ecp5"]
    p = clock.params
    assert clock.f_in_hz == SYSTEM_CLOCKS["ecp5"].f_in_hz
    assert clock.f_in_hz * p["CLKFB_DIV"] / p["CLKI_DIV"] == clock.f_out_hz
    assert 400e6 <= clock.f_out_hz * p["CLKOP_DIV"] <= 800e6
    assert clock.f_out_hz % BAUD == 0


def test_replay_of_a_selftest_file_takes_the_emulated_instrument():
    """A data file whose truth says it is a self-test board's is replayed with the emulated
    instrument (not the header's preset), and takes no --set; any other with its preset."""
    from host.errors import UsageError
    from host.replay import replay_instrument
    from host.session import Instrument
    from sim.preset import load_preset
    preset = load_preset("paper", {})
    header = {"metadata": {"truth": HS.truth()}}
    assert replay_instrument(header, preset) == HS.instrument()
    assert replay_instrument(header, preset, arw=1e-6) == HS.instrument(arw=1e-6)
    with pytest.raises(UsageError, match="self-test"):
        replay_instrument(header, preset, settings={"gyro.q": 1e-6})
    plain = replay_instrument({"metadata": {"truth": {"true_azimuth": 1.0}}}, preset)
    assert plain == Instrument.from_preset(preset) != HS.instrument()
    assert replay_instrument({}, preset) == plain
