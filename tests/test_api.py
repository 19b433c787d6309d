"""host.api, the scripts' API: a find on a seeded twin gives the FindResult whose dict is what
``nf-host find --sim --json`` prints for the same seed and options; FindResult's dict round trip
and its read-only mapping; the session closed after the find, and after an error inside it."""

import dataclasses
import json
import math

import pytest

from host import api, output
from host.cli import main
from host.datafile import read_datafile
from host.errors import FindFailed, UsageError
from host.results import CoarsePosition, FindResult, Heading, NoiseSummary

SEED = 3
DWELL = 20.0                # s per fine position, after the coarse find: a find of ~1 s wall


@pytest.fixture(scope="module")
def found():
    """A find through the API on a fresh seeded twin: ``(result, session)``."""
    with api.open_twin(seed=SEED) as session:
        result = api.find(session, dwell=DWELL)
    return result, session


def test_find_agrees_with_the_cli_json(found, capsys):
    result, _ = found
    assert main(["find", "--sim", "--seed", str(SEED), "--dwell", str(DWELL), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert output.to_json("find", result) == doc            # the whole document, every field
    assert result.azimuth == doc["azimuth_rad"] and result.azimuth_sigma == doc["azimuth_sigma_rad"]
    assert [h.heading for h in result.headings] == [h["heading_rad"] for h in doc["headings"]]
    assert result.rates == doc["rates_rad_s"] and result.gyro_bias == doc["gyro_bias_rad_s"]
    assert result.samples_used == doc["samples_used"] and result.estimator == doc["estimator"]
    assert result.live_sigma == doc["live_sigma_rad"] and result.summary == doc["summary"]
    assert result.coarse_azimuth == doc["coarse_azimuth_rad"]
    assert [c.rate for c in result.coarse_positions] == [c["rate_rad_s"]
                                                         for c in doc["coarse_positions"]]
    assert result.noise.source == doc["noise"]["source"] and result.link == doc["link"]
    assert result.true_azimuth == doc["true_azimuth_rad"]
    assert result.error_angle == doc["error_angle_rad"]
    assert result.estimator in api.ESTIMATOR_NAMES


def test_round_trip_and_typed_parts(found):
    result, _ = found
    d = result.to_dict()
    again = FindResult.from_dict(d)
    assert again == result and again.to_dict() == d and list(again.to_dict()) == list(d)
    assert isinstance(again.headings[0], Heading) and isinstance(again.noise, NoiseSummary)
    assert isinstance(again.coarse_positions[0], CoarsePosition)
    assert isinstance(d["headings"][0], dict) and isinstance(d["noise"], dict)
    # keys that are not fields are kept, after the others
    more = {**d, "board_info": {"clock_hz": 100_000_000}}
    assert FindResult.from_dict(more).extra == {"board_info": {"clock_hz": 100_000_000}}
    assert list(FindResult.from_dict(more).to_dict().items()) == list(more.items())
    # the optional fields are absent from the dict while None
    short = {k: v for k, v in d.items() if k not in ("coarse_positions", "coarse_azimuth", "link")}
    assert list(FindResult.from_dict(short).to_dict()) == list(short)
    with pytest.raises(TypeError):
        FindResult.from_dict({k: v for k, v in d.items() if k != "summary"})


def test_a_read_only_mapping_of_its_dict(found):
    result, _ = found
    d = result.to_dict()
    assert dict(result) == d and list(result) == list(d) and len(result) == len(d)
    assert result["azimuth"] == result.azimuth and result.get("target_sigma") is None
    assert "link" in result and "target_sigma" not in result
    assert result["headings"][1]["heading"] == result.headings[1].heading
    with pytest.raises(TypeError):
        result["azimuth"] = 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.azimuth = 0.0


def test_session_closed_after_the_find(found, tmp_path):
    assert found[1].closed
    out = tmp_path / "api.nfr"
    with api.open_twin(seed=SEED, out=out) as session:
        api.find(session, east_angle=math.radians(42.75), samples=12)
        assert not session.closed
    assert session.closed
    data = read_datafile(out)
    assert data.complete and data.events[-1]["reason"] == "completed"


def _spy_close(monkeypatch, session):
    calls = []
    real = session.board.close
    monkeypatch.setattr(session.board, "close", lambda: (calls.append(1), real())[1])
    return calls


def test_session_closed_after_an_error_in_the_find(monkeypatch, tmp_path):
    def fail(*args, **kwargs):
        raise FindFailed("the final solve failed (injected)")

    monkeypatch.setattr("host.find._final_solve", fail)
    out = tmp_path / "error.nfr"
    with pytest.raises(api.NfError, match="injected"):
        with api.open_twin(seed=SEED, out=out) as session:
            closed = _spy_close(monkeypatch, session)
            api.find(session, east_angle=math.radians(42.75), samples=12)
    assert session.closed and closed == [1]
    end = read_datafile(out).events[-1]
    assert end["reason"] == "error" and "FindFailed" in end["summary"]["error"]


def test_a_bad_option_is_a_usage_error_and_closes(monkeypatch):
    with pytest.raises(UsageError, match="unknown estimator"):
        with api.open_twin(seed=SEED) as session:
            closed = _spy_close(monkeypatch, session)
            api.find(session, estimator="median")
    assert session.closed and closed == [1]
    assert issubclass(UsageError, api.NfError)
