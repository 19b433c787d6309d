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


def _imports_of(path):
    """The top-level package of every module that ``path`` imports (absolute imports only; a
    relative import stays inside its own package)."""
    import ast
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_imports_run_one_way():
    """contract imports nothing of ours, hdl only contract, sim only contract (and itself): the
    page's table, checked on every import statement, lazy ones inside functions included."""
    ours = {"contract", "hdl", "host", "sim", "bench", "tests"}
    allowed = {"contract": set(), "hdl": {"contract"}, "sim": {"contract"}}
    wrong = []
    for package, may in allowed.items():
        for path in sorted((ROOT / package).rglob("*.py")):
            bad = (_imports_of(path) & ours) - may - {package}
            if bad:
                wrong.append((str(path.relative_to(ROOT)), sorted(bad)))
    assert not wrong, wrong
