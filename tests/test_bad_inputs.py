"""docs/cli.md "Bad inputs": every row run in-process (host.cli.main) gives the table's exit status,
one error line holding the row's excerpt (and the hint's), and never a traceback or an
"internal error". The table is parsed from the docs, so docs and tool cannot drift apart."""

import json
import re
import shlex
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

from host.cli import main

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "cli.md"
#: The error line: ``nf-host: error:`` (an NfError) or ``nf-host find: error:`` (argparse).
ERROR_LINE = re.compile(r"^nf-host(?: [\w-]+)?: error: ")

#: Rows marked † in the table: what happens today, and where the fix belongs (not host/cli.py).
XFAIL = {
}


@dataclass(frozen=True)
class Row:
    command: str            # as in the table, placeholders unresolved
    exit: int
    error: tuple            # excerpts of the error line
    hint: tuple             # excerpts of the hint line
    known_bug: bool         # marked †


def _section():
    text = DOC.read_text(encoding="utf-8")
    return text.split("\n## Bad inputs\n", 1)[1].split("\n## ", 1)[0]


def table_rows():
    """The rows of the "Bad inputs" table."""
    rows = []
    for line in _section().splitlines():
        if not line.startswith("| `"):
            continue
        command, status, message = (c.strip() for c in line.strip().strip("|").split("|"))
        error, _, hint = message.partition("hint:")
        rows.append(Row(command.strip("`"), int(status.split()[0]),
                        tuple(re.findall(r"`([^`]*)`", error)),
                        tuple(re.findall(r"`([^`]*)`", hint)), "†" in status))
    return rows


ROWS = table_rows()


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """Two real data files from the twin, written once: 40 s (enough for allan) and 5 s."""
    from host.procedures import record
    folder = tmp_path_factory.mktemp("recordings")
    record(sim=True, duration=40, out=folder / "record.nfr")
    record(sim=True, duration=5, out=folder / "short.nfr")
    return folder


@pytest.fixture
def scratch(tmp_path, recordings, monkeypatch):
    """``{tmp}``: the files of the table's rows, also the working folder."""
    for name in ("record.nfr", "short.nfr"):
        shutil.copy(recordings / name, tmp_path / name)
    data = (recordings / "record.nfr").read_bytes()
    body = data.index(b"\n") + 1                     # cut inside the records, past the header
    (tmp_path / "truncated.nfr").write_bytes(data[:body + 3 * (len(data) - body) // 4 + 7])
    (tmp_path / "empty.nfr").write_bytes(b"")
    (tmp_path / "text.nfr").write_text("hello\nthis is not a data file\n")
    (tmp_path / "bad.toml").write_text("[rlg\narw = \n")
    (tmp_path / "folder").mkdir()
    monkeypatch.chdir(tmp_path)                      # allan --sim, load: relative paths land here
    monkeypatch.delenv("NF_DEVICE", raising=False)
    import sim.server                                # sim-board: build the board, never serve

    def serve_once(server):
        server.device = server.device or server.device_factory()
    monkeypatch.setattr(sim.server.BoardServer, "serve_forever", serve_once)
    return tmp_path


def _argv(command, tmp, monkeypatch):
    """argv of a table command: ``{tmp}`` resolved, leading ``NAME=value`` set in the environment."""
    words = shlex.split(command.replace("{tmp}", str(tmp)))
    while re.match(r"^[A-Z_]+=", words[0]):
        name, _, value = words.pop(0).partition("=")
        monkeypatch.setenv(name, value)
    assert words[0] == "nf-host", command
    return words[1:]


def _param(row):
    marks = [pytest.mark.xfail(strict=True, reason=XFAIL[row.command])] if row.known_bug else []
    return pytest.param(row, marks=marks, id=row.command.removeprefix("nf-host "))


@pytest.mark.parametrize("row", [_param(r) for r in ROWS])
def test_bad_input(row, scratch, monkeypatch, capsys):
    """The row's exit status and message; one error line; a hint for 3..10; no traceback."""
    code = main(_argv(row.command, scratch, monkeypatch))
    out, err = capsys.readouterr()
    said = out + err
    assert "Traceback" not in said and "internal error" not in said, said
    assert code == row.exit, f"exit {code}, not {row.exit}:\n{err}"
    errors = [line for line in err.splitlines() if ERROR_LINE.match(line)]
    assert len(errors) == 1, err
    for bit in row.error:
        assert bit.replace("{tmp}", str(scratch)) in errors[0], err
    hints = [line for line in err.splitlines() if line.startswith("hint: ")]
    if 3 <= code <= 10:
        assert hints, err
    for bit in row.hint:
        assert any(bit.replace("{tmp}", str(scratch)) in h for h in hints), err
    if out.strip():                                  # --json: the error as a JSON document too
        doc = json.loads(out)
        assert doc["ok"] is False and doc["error"]["exit_code"] == code


def test_the_table():
    """At least 40 distinct rows; every † row has its XFAIL reason and every reason its †."""
    commands = [r.command for r in ROWS]
    assert len(ROWS) >= 40 and len(set(commands)) == len(commands)
    assert all(r.error for r in ROWS)
    assert {r.command for r in ROWS if r.known_bug} == set(XFAIL)


@pytest.mark.parametrize("command", re.findall(r"`(nf-host [^`]*)`", _section().split(
    "Not a bad input:", 1)[1].replace("\n", " ")))
def test_not_bad_inputs(command, scratch, monkeypatch, capsys):
    """The good inputs named below the table run (exit 0)."""
    assert main(_argv(command, scratch, monkeypatch)) == 0, capsys.readouterr().err
