"""docs/architecture.md against the tree: every file it names exists, and every module of the
host's data path and command line is on the page (a newcomer finds each step's file there)."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGE = (ROOT / "docs" / "architecture.md").read_text()


def test_every_named_file_exists():
    named = set(re.findall(r"`((?:contract|hdl|host|sim|bench|tests)/[\w/]+\.py)`", PAGE))
    assert len(named) > 40
    missing = sorted(p for p in named if not (ROOT / p).is_file())
    assert not missing, missing


def test_every_host_module_is_on_the_page():
    skip = {"__init__.py", "__main__.py", "interrupt.py", "progress.py", "units.py", "plots.py"}
    absent = sorted(f"host/{p.name}" for p in (ROOT / "host").glob("*.py")
                    if p.name not in skip and f"`host/{p.name}`" not in PAGE)
    assert not absent, absent
