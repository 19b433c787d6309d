"""Where and on what the bench ran: machine, Python and packages, git commit; and the wall time
of ``make test`` from a log of it, when one is given."""

import os
import platform
import re
import subprocess
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

__all__ = ["machine_info", "git_info", "make_test_time"]

_ENV_README = Path("/work/.library/env/README.md")
_PACKAGES = ("numpy", "amaranth", "matplotlib", "allantools")


def _cpu_model():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def _memory_gib():
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2 ** 20, 1)
    except (OSError, ValueError):
        pass
    return None


def _machine_kind():
    """The workplace's machine kind (its env README says "Now: `kind`"), if there is one."""
    try:
        m = re.search(r"Now: `([^`]+)`", _ENV_README.read_text())
        return m.group(1) if m else None
    except OSError:
        return None


def machine_info():
    """Machine, OS, Python and package versions, and the time (UTC)."""
    try:
        load = os.getloadavg()
    except OSError:
        load = None
    return {"machine_kind": _machine_kind(), "cpu": _cpu_model(), "cpus": os.cpu_count(),
            "memory_gib": _memory_gib(), "system": platform.platform(),
            "python": platform.python_version(),
            "packages": {p: _version(p) for p in _PACKAGES},
            "load_average_at_start": list(load) if load else None,
            "date": datetime.now(timezone.utc).isoformat(timespec="seconds")}


def _version(name):
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def git_info(root="."):
    """``{"commit", "dirty", "subject"}`` of the work tree (None where git is not there)."""
    def git(*args):
        try:
            return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True,
                                  check=True).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return None
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": git("rev-parse", "HEAD"), "subject": git("log", "-1", "--format=%s"),
            "dirty": None if status is None else bool(status),
            "dirty_files": None if not status else [ln[3:] for ln in status.splitlines()]}


def make_test_time(log_path):
    """From a saved log of ``make test`` (pytest's summary, optionally ``time``'s ``real``):
    ``{"pytest_seconds", "passed", "real_seconds", "log"}``; None without a log."""
    if log_path is None:
        return None
    text = Path(log_path).read_text(errors="replace")
    out = {"log": str(log_path), "pytest_seconds": None, "passed": None, "real_seconds": None}
    m = re.findall(r"=+ (.*?) in ([\d.]+)s", text)
    if m:
        summary, secs = m[-1]
        out["pytest_seconds"] = float(secs)
        out["summary"] = summary
        p = re.search(r"(\d+) passed", summary)
        out["passed"] = int(p.group(1)) if p else None
    r = re.findall(r"^real\s+(\d+)m([\d.]+)s", text, re.M)
    if r:
        mins, secs = r[-1]
        out["real_seconds"] = 60 * int(mins) + float(secs)
    return out
