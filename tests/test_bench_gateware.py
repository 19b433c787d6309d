"""The bench's gateware section (bench/gateware.py, ``python -m bench --only-gateware``): every
variant's report read from its build directory, what is missing named, and the section made
again alone with the rest of the last report kept as it was."""

import argparse
import json
import shutil
from pathlib import Path

from bench import gateware, report
from bench.__main__ import only_gateware
from contract.builds import build_dir

RESULTS = Path(__file__).resolve().parent.parent / "bench" / "results"


def _fake_report(root, board, variant, *, fmax, seed, luts):
    folder = root / build_dir(board, variant)
    folder.mkdir(parents=True)
    (folder / "report.json").write_text(json.dumps({
        "board": board, "variant": variant, "device": "DEV", "clock_mhz": 48.0,
        "fmax_mhz": fmax, "timing_met": True, "nextpnr_seed": seed, "git_commit": "ab" * 20,
        "luts_used": luts, "luts_total": 7680, "ffs_used": 1, "ffs_total": 7680,
        "brams_used": 2, "brams_total": 32, "lutram_used": None, "lutram_total": None,
        "build_hash": "00", "built_at": "2026-12-21T00:00:00+00:00", "toolchain_time_s": 1.0,
        "toolchain_error": None}))


def test_collect_reads_every_variant_and_names_what_is_missing(tmp_path):
    _fake_report(tmp_path, "icehx8k-evn", "bringup", fmax=84.4, seed=1, luts=1981)
    _fake_report(tmp_path, "icehx8k-evn", "selftest", fmax=55.0, seed=3, luts=6500)
    got = gateware.collect(tmp_path, build_missing=False)
    rows = {(b["board"], b["variant"]): b for b in got["builds"]}
    assert set(rows) == {("icehx8k-evn", "bringup"), ("icehx8k-evn", "selftest")}
    st = rows["icehx8k-evn", "selftest"]
    assert (st["fmax_mhz"], st["nextpnr_seed"], st["luts_used"]) == (55.0, 3, 6500)
    assert abs(st["fmax_margin"] - (55.0 / 48.0 - 1)) < 1e-12
    missing = " | ".join(got["missing"])
    for board, variant in [("ulx3s-25f", "bringup"), ("ulx3s-25f", "instrument"),
                           ("ulx3s-25f", "selftest"), ("icehx8k-evn", "instrument")]:
        assert f"{board} {variant}" in missing, missing
    assert len(got["missing"]) == 4


def test_only_gateware_rewrites_section_3_and_keeps_the_rest(tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    shutil.copy(RESULTS / "report.json", out / "report.json")
    before = json.loads((out / "report.json").read_text())
    _fake_report(tmp_path, "ulx3s-25f", "selftest", fmax=118.5, seed=2, luts=9000)
    args = argparse.Namespace(out=out, no_build=True, build_instrument=False)
    assert only_gateware(args, root=tmp_path) == 0
    after = json.loads((out / "report.json").read_text())
    assert {k: v for k, v in after.items() if k != "gateware"} == \
        {k: v for k, v in before.items() if k != "gateware"}
    assert [(b["board"], b["variant"]) for b in after["gateware"]["builds"]] == \
        [("ulx3s-25f", "selftest")]
    text = (out / "report.md").read_text()
    assert "| ulx3s-25f | selftest | DEV | 48 MHz | 118.5 MHz | +147 % | 2 | met |" in text
    assert "Regenerated alone" in text
    # every section but the gateware's is the same text as the last report's
    def without_section_3(md):
        head, rest = md.split("## 3. Gateware", 1)
        return head + rest[rest.index("\n## 4."):]
    assert without_section_3(text) == without_section_3(report.markdown(before) + "\n")


def test_only_gateware_without_a_report_says_so(tmp_path, capsys):
    args = argparse.Namespace(out=tmp_path, no_build=True, build_instrument=False)
    assert only_gateware(args, root=tmp_path) == 2
    assert "needs a full report first" in capsys.readouterr().err
