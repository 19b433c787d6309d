"""Verilator's runtime library (``verilated.cpp``, ``verilated_vpi.cpp``, ...) compiled once and
linked into every bench, instead of compiled again in each bench's build directory.

The runtime does not depend on the design: its objects are compiled from Verilator's own sources
with flags that come only from the verilator options (tracing, timing, coverage). It is about
20 s of compile a bench, most of a small bench's build. :func:`shared_runtime` builds it once
per Verilator installation and set of options, in ``build/sim/_runtime/<key>/``, from a design
with no logic built with the benches' own options; :func:`link_shared` then has a bench's
``make`` leave out its own copy and link the shared archive, and :func:`check_same_runtime`
proves, after the bench's Verilator run, that the bench would have compiled the runtime with
exactly the shared copy's commands.
"""

import contextlib
import fcntl
import hashlib
import os
import re
import shutil
import subprocess
from pathlib import Path

from cocotb_tools.runner import get_runner

__all__ = ["SharedRuntime", "shared_runtime", "link_shared", "check_same_runtime"]

#: The design the runtime is built with: no logic (a bench's runtime does not depend on it).
_EMPTY_TOP = "nf_runtime"
_EMPTY_SOURCE = f"module {_EMPTY_TOP}(input wire clk);\nendmodule\n"
#: The shared archive's file name.
_ARCHIVE = "libverilated_shared.a"


class SharedRuntime:
    """The runtime archive at ``archive`` and the compile commands it was built with
    (``commands``: the ``make -n`` lines of its objects, as :func:`_runtime_commands` gives)."""

    def __init__(self, archive, commands):
        self.archive = Path(archive)
        self.commands = commands

    def make_vars(self):
        """``make`` variables for a bench's Vtop.mk: no runtime objects of its own
        (``VK_GLOBAL_OBJS`` empty), the shared archive linked whole in their place."""
        return [
            "VK_GLOBAL_OBJS=",
            f"LOADLIBES=-Wl,--whole-archive,{self.archive},--no-whole-archive",
        ]


def _runtime_commands(build_dir):
    """The runtime objects of the Verilator build in ``build_dir`` and the commands its
    ``Vtop.mk`` would compile them with: ``(objects, commands)``."""
    # (--no-print-directory: under an outer make, as in `make test`, a make prints the
    # directory it works in, which differs from bench to bench)
    listing = subprocess.run(["make", "-s", "--no-print-directory", "-f", "Vtop.mk",
                              "debug-make"], cwd=build_dir, check=True, capture_output=True,
                             text=True).stdout
    names = []
    for line in listing.splitlines():
        match = re.match(r"VM_GLOBAL_(FAST|SLOW):(.*)", line)
        if match:
            names += match.group(2).split()
    objects = [f"{name}.o" for name in names]
    commands = subprocess.run(["make", "-n", "-B", "--no-print-directory", "-f", "Vtop.mk",
                               *objects], cwd=build_dir, check=True, capture_output=True,
                              text=True).stdout
    return objects, commands


def _key(build_args, waves, timescale):
    """Name of a runtime build: the Verilator installation, its version and the options."""
    root = os.environ["VERILATOR_ROOT"]
    version = subprocess.run(["verilator", "--version"], check=True, capture_output=True,
                             text=True).stdout
    text = "\n".join([root, version, repr(build_args), repr(waves), repr(timescale)])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def shared_runtime(root, *, build_args, waves, timescale):
    """The :class:`SharedRuntime` for benches built with ``build_args`` (the options that do not
    name a file), ``waves`` and ``timescale``, built under ``root`` if it is not there yet.

    Several pytest-xdist workers may ask at once: the first builds it while holding a lock on
    ``root/<key>.lock``, the others wait for it and use the same archive.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    key = _key(build_args, waves, timescale)
    folder = root / key
    with open(root / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        archive = folder / _ARCHIVE
        if not archive.exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            source = folder / f"{_EMPTY_TOP}.v"
            source.write_text(_EMPTY_SOURCE)
            get_runner("verilator").build(
                sources=[source], hdl_toplevel=_EMPTY_TOP, build_dir=folder,
                build_args=build_args, waves=waves, timescale=timescale)
            objects, _ = _runtime_commands(folder)
            partial = folder / f"{_ARCHIVE}.partial"
            subprocess.run(["ar", "rcs", str(partial), *objects], cwd=folder, check=True)
            os.replace(partial, archive)
        _, commands = _runtime_commands(folder)
    return SharedRuntime(archive, commands)


@contextlib.contextmanager
def link_shared(runtime):
    """While inside, every ``make`` run links ``runtime`` instead of compiling its own
    (through ``MAKEFLAGS``, which ``make`` reads from the environment)."""
    before = os.environ.get("MAKEFLAGS")
    os.environ["MAKEFLAGS"] = " ".join(filter(None, [before, *runtime.make_vars()]))
    try:
        yield
    finally:
        if before is None:
            del os.environ["MAKEFLAGS"]
        else:
            os.environ["MAKEFLAGS"] = before


def check_same_runtime(runtime, build_dir):
    """Raise if the bench in ``build_dir`` would have compiled its runtime with other commands
    than ``runtime`` was compiled with (then the shared archive is not the bench's runtime)."""
    _, commands = _runtime_commands(build_dir)
    if commands != runtime.commands:
        raise RuntimeError(
            f"{build_dir}: Verilator's runtime would be compiled with other flags than the "
            f"shared copy {runtime.archive} (delete build/sim/_runtime to rebuild it):\n"
            f"bench:\n{commands}\nshared:\n{runtime.commands}")
