"""docs/presets.md against the tool: every key its tables list exists in the preset's section,
and its "paper" column is the paper preset's value (sim/presets/paper.toml, else the field's
default), in the file's units."""

import dataclasses
import json
import re
import tomllib
from pathlib import Path

from sim.preset import load_preset

ROOT = Path(__file__).resolve().parents[1]


def _rows(column=2):
    """``(section, key, text)`` of each table row: ``text`` the row's ``column`` (0 the key; 2
    the paper's value, 3 the range)."""
    section = None
    for line in (ROOT / "docs" / "presets.md").read_text().splitlines():
        m = re.match(r"## `\[(\w+)\]`", line)
        if m:
            section = m.group(1)
            continue
        m = re.match(r"\| `(\w+)` \|" + r" [^|]* \|" * (column - 1) + r" ([^|]*) \|", line)
        if m and section:
            yield section, m.group(1), m.group(2).strip().strip("`")


def _same(text, want):
    try:
        got = json.loads(text.replace(" ", ""))
    except ValueError:
        got = text
    if isinstance(want, bool) or isinstance(got, bool):
        return got == want
    if isinstance(want, (int, float)):
        try:
            return float(got) == float(want)
        except (TypeError, ValueError):
            return False
    if isinstance(want, (list, tuple)):
        return json.loads(json.dumps(want)) == got
    return got == want


def test_presets_doc_gives_the_paper_preset():
    toml = tomllib.loads((ROOT / "sim" / "presets" / "paper.toml").read_text())
    preset = load_preset("paper")
    rows = list(_rows())
    assert len(rows) >= 40
    wrong = []
    for section, key, text in rows:
        fields = {f.name: f for f in dataclasses.fields(type(getattr(preset, section)))}
        assert key in fields, f"docs/presets.md lists [{section}] {key}, which the preset lacks"
        want = toml.get(section, {}).get(key, fields[key].default)
        if not _same(text, want):
            wrong.append((section, key, text, want))
    assert not wrong, wrong


def test_presets_doc_gives_the_ranges_the_loader_checks():
    """Each row's range column is the key's range in :data:`sim.preset.LIMITS`."""
    from sim.preset import LIMITS
    text = lambda x: str(x) if isinstance(x, int) and abs(x) < 1e12 else f"{x:g}"  # noqa: E731
    seen = set()
    for section, key, shown in _rows(column=3):
        if f"{section}.{key}" in LIMITS:
            lo, hi = LIMITS[f"{section}.{key}"]
            assert shown == f"{text(lo)} … {text(hi)}", (section, key, shown)
            seen.add(f"{section}.{key}")
    assert seen == set(LIMITS)
