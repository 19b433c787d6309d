"""Typed board API over a :class:`host.link.Link`: registers by name, identification,
configuration, bias table, platform, accumulator, record stream, faults and a status summary.

Registers and their bitfields come from :data:`contract.registers.REGISTERS`; a register wider
than 32 bits is read in one burst from its first word (the gateware latches the rest) and written
word by word, least significant first. Times given to this API are seconds and converted to ticks of the board's clock
(``CLOCK_HZ``, read by :meth:`Board.identify`). Waits are measured in board time (``TIMEBASE``),
so they mean the same on hardware and on a simulated board that runs faster than real time.
A board that restarts under the host (its TIMEBASE going back, or its record sequence starting
again) raises :class:`host.errors.LinkLost` saying so: its configuration and state are gone.

The value types, register word coding and status decoding are :mod:`host.board_values`
(:class:`BoardInfo`, :class:`PlatformProfile`, :class:`AccResult` and :func:`fault_error` are
importable from here too).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np

from contract.accumulator import FRAC_BITS, ACC_FLAG_NAMES
from contract.states import MotionState
from contract.protocol import PROTOCOL_VERSION, MAX_BURST
from contract.record import RECORD_DTYPE
from contract.registers import (REGISTERS, Access, Command, FaultBit, BoardFlag, MAGIC,
                                GATEWARE_VERSION)

from .board_values import (BoardInfo, PlatformProfile, AccResult, fault_error, board_reset,
                           reg_value, reg_words, STATUS_READS, status_summary)
from .errors import (NfError, NoBoard, PermissionDenied, ProtocolMismatch, GatewareMismatch,
                     LinkTimeout, PlatformFault, RecordLoss)
from .link import Link
from .transport import DeviceTransport, open_transport, ftdi_candidates

_log = logging.getLogger("host.board")

__all__ = ["Board", "BoardInfo", "PlatformProfile", "AccResult", "open_board", "fault_error"]

_TIMEBASE_MOD = 1 << REGISTERS["TIMEBASE"].width
_R = REGISTERS


class Board:
    """A board behind a link. Call :meth:`identify` first (``open_board`` does)."""

    def __init__(self, link: Link, *, regs: Any = REGISTERS):
        self.link = link
        self.regs = regs
        self.info = None
        self.streaming = False
        self.last_seq = None
        self.seq_gaps = 0
        self.last_timebase = None

    @property
    def clock_hz(self) -> int:
        if self.info is None:
            raise NfError("identify() the board first")
        return self.info.clock_hz

    # --- registers ---------------------------------------------------------------------------

    def read_reg(self, name: str) -> int:
        """Value of register ``name`` (sign-extended if it is signed)."""
        reg = self.regs[name]
        if reg.access is Access.CMD:
            raise ValueError(f"{name} is a command register: it reads 0")
        words = self.link.read(reg.address, reg.words)
        value = reg_value(reg, words)
        _log.debug("read %s = %#x", name, value & ((1 << reg.width) - 1))
        if name == "TIMEBASE":
            self._check_timebase(value)
        return value

    def _check_timebase(self, now):
        """LinkLost if TIMEBASE went back (the 64-bit count never wraps in practice: 5800
        years at 100 MHz): the board restarted."""
        last = self.last_timebase
        self.last_timebase = now
        if last is not None and now < last:
            raise board_reset(f"its time base went back from {last} to {now} ticks")

    def read_regs(self, names: Iterable[str]) -> dict[str, int]:
        """``{name: value}`` for several registers, read in as few bursts as possible."""
        regs = sorted((self.regs[n] for n in names), key=lambda r: r.address)
        out = {}
        i = 0
        while i < len(regs):
            j = i
            while (j + 1 < len(regs) and regs[j + 1].address == regs[j].address + regs[j].words
                   and regs[j + 1].address + regs[j + 1].words - regs[i].address <= MAX_BURST):
                j += 1
            base = regs[i].address
            words = self.link.read(base, regs[j].address + regs[j].words - base)
            for reg in regs[i:j + 1]:
                out[reg.name] = reg_value(reg, words[reg.address - base:][:reg.words])
            i = j + 1
        _log.debug("read %s", " ".join(f"{k}={v:#x}" for k, v in out.items()))
        if "TIMEBASE" in out:
            self._check_timebase(out["TIMEBASE"])
        return out

    def write_reg(self, name: str, value: int) -> None:
        """Write register ``name`` (resent on a lost answer; the board does it once)."""
        reg = self.regs[name]
        if reg.access is Access.RO:
            raise ValueError(f"{name} is read-only")
        words = reg_words(reg, value)
        _log.debug("write %s = %#x", name, value & ((1 << reg.width) - 1))
        self.link.write(reg.address, words)

    def command(self, bits: int) -> None:
        """Pulse the COMMAND bits (:class:`contract.registers.Command`), once: a resend after a
        lost answer is acknowledged by the board without a second pulse."""
        self.write_reg("COMMAND", int(Command(bits)))

    # --- identification ----------------------------------------------------------------------

    def identify(self, *, expected_build_hash: int | None = None) -> BoardInfo:
        """Read and check the identification registers; returns (and keeps) a :class:`BoardInfo`.
        Raises GatewareMismatch (magic, gateware major version or minor too old, build hash) or
        ProtocolMismatch."""
        names = ("MAGIC", "PROTOCOL_VERSION", "GATEWARE_VERSION", "BUILD_HASH", "CLOCK_HZ",
                 "BOARD_FLAGS")
        v = self.read_regs(names)
        url = self.link.transport.url
        if v["MAGIC"] != MAGIC:
            raise GatewareMismatch(f"{url} answers but is not a north-finder board "
                                   f"(MAGIC {v['MAGIC']:#010x}, expected {MAGIC:#010x})")
        if v["PROTOCOL_VERSION"] != PROTOCOL_VERSION:
            raise ProtocolMismatch(f"{url} speaks protocol version {v['PROTOCOL_VERSION']}, "
                                   f"this host {PROTOCOL_VERSION}")
        major, minor = v["GATEWARE_VERSION"] >> 16, v["GATEWARE_VERSION"] & 0xFFFF
        want = (GATEWARE_VERSION >> 16, GATEWARE_VERSION & 0xFFFF)
        if major != want[0] or minor < want[1]:
            raise GatewareMismatch(f"{url} has gateware version {major}.{minor}, this host needs "
                                   f"{want[0]}.{want[1]} or a later {want[0]}.x")
        if expected_build_hash is not None and v["BUILD_HASH"] != expected_build_hash:
            raise GatewareMismatch(f"{url} has build hash {v['BUILD_HASH']:016x}, expected "
                                   f"{expected_build_hash:016x}")
        if v["CLOCK_HZ"] == 0:
            raise GatewareMismatch(f"{url} reports a 0 Hz clock")
        flags = BoardFlag(v["BOARD_FLAGS"] & int(BoardFlag.SIMULATED | BoardFlag.RTL
                                                  | BoardFlag.SELFTEST))
        self.info = BoardInfo(url=url, magic=v["MAGIC"], protocol_version=v["PROTOCOL_VERSION"],
                              gateware_version=(major, minor), build_hash=v["BUILD_HASH"],
                              clock_hz=v["CLOCK_HZ"], simulated=bool(flags & BoardFlag.SIMULATED),
                              rtl=bool(flags & BoardFlag.RTL),
                              selftest=bool(flags & BoardFlag.SELFTEST))
        return self.info

    # --- configuration -----------------------------------------------------------------------

    def ticks(self, seconds: float) -> int:
        """Board clock ticks in ``seconds``."""
        return round(seconds * self.clock_hz)

    def configure(self, *, bias_turns: int | None = None, bias_mark_timeout: float | None = None,
                  bias_cpr: int | None = None, mark_pos: int | None = None,
                  acc_n: int | None = None, acc_m: int | None = None, acc_k: float | None = None,
                  platform: PlatformProfile | None = None) -> None:
        """Write the given settings (None = leave as is). ``bias_mark_timeout`` in s (0: never),
        ``acc_k`` in RLG counts per bias-table revolution (float, 16 fractional bits kept),
        ``platform`` a :class:`PlatformProfile`."""
        if bias_turns is not None:
            self.write_reg("BIAS_TURNS", bias_turns)
        if bias_mark_timeout is not None:
            self.write_reg("BIAS_MARK_TIMEOUT", self.ticks(bias_mark_timeout))
        if bias_cpr is not None:
            self.write_reg("BIAS_CPR", bias_cpr)
        if mark_pos is not None:
            self.write_reg("MARK_POS", mark_pos)
        if acc_n is not None:
            self.write_reg("ACC_N", acc_n)
        if acc_m is not None:
            self.write_reg("ACC_M", acc_m)
        if acc_k is not None:
            self.write_reg("ACC_K", round(acc_k * (1 << FRAC_BITS)))
        if platform is not None:
            self.set_platform_profile(platform)

    def set_platform_profile(self, p: PlatformProfile) -> None:
        """Write a :class:`PlatformProfile` (NCO increments from steps/s with the board clock)."""
        f = self.clock_hz
        self._profile = p
        self.write_reg("PLAT_V_MAX", round(p.v_max / f * 2 ** 32))
        self.write_reg("PLAT_V_APPROACH", round(p.v_approach / f * 2 ** 32))
        self.write_reg("PLAT_ACCEL", max(1, round(p.accel / f ** 2 * 2 ** 48)))
        self.write_reg("PLAT_TOLERANCE", p.tolerance)
        self.write_reg("PLAT_SETTLE", self.ticks(p.settle))
        self.write_reg("PLAT_TIMEOUT", self.ticks(p.timeout))
        self.write_reg("PLAT_FOLLOW_STEPS", p.follow_steps)
        self.write_reg("PLAT_CONFIG", int(p.dir_invert))

    _profile = None

    # --- bias table, platform, accumulator ---------------------------------------------------

    def clear_faults(self) -> None:
        """Clear sequencer and motion faults (level causes such as the e-stop persist) and forget
        the FAULT frames received so far."""
        self.command(Command.CLEAR_FAULTS)
        self.link.take_faults()

    def bias_start(self) -> None:
        self.command(Command.BIAS_START)

    def bias_stop(self) -> None:
        self.command(Command.BIAS_STOP)

    def move_platform(self, target: int, *, wait: bool = True, timeout: float = 60.0) -> int | None:
        """Move the platform to encoder position ``target``; with ``wait``, return the settled
        position (faults raise PlatformFault / EStop). ``timeout`` in s of board time."""
        position = self.read_reg("PLAT_COUNT")
        steps = 0
        if self._profile is not None:
            steps = round((target - position) * self._profile.steps_per_count)
        self.write_reg("PLAT_TARGET", target)
        self.write_reg("PLAT_MOVE_STEPS", steps)
        self.command(Command.PLAT_GO)
        if wait:
            return self.wait_settled(timeout=timeout)
        return None

    def platform_state(self) -> dict[str, Any]:
        """Decoded PLAT_STATUS: state, moving, settled, fault, cause bits."""
        s = _R["PLAT_STATUS"].unpack(self.read_reg("PLAT_STATUS"))
        return {"state": MotionState(s["state"]).name, "moving": bool(s["moving"]),
                "settled": bool(s["settled"]), "fault": bool(s["fault"]), "cause": s["fault_cause"]}

    def platform_state_checked(self, *, doing: str = "") -> dict[str, Any]:
        """:meth:`platform_state`, or the board's fault as an error (PlatformFault, EStop, ...)
        when the motion controller is in FAULT; ``doing`` (e.g. " while homing") goes into the
        message."""
        st = self.platform_state()
        if st["fault"]:
            self.link.take_faults()
            status = self.read_reg("FAULT_STATUS") | FaultBit.PLAT_FAULT
            raise fault_error(status, f"platform cause bits {st['cause']:#x}{doing}: 1 timeout, "
                                      "2 not following, 4 e-stop, 8 drive fault")
        return st

    def wait_settled(self, *, timeout: float = 60.0) -> int:
        """Wait until the platform has settled; returns PLAT_COUNT."""
        def settled():
            return self.platform_state_checked()["settled"]
        self._wait_for(settled, timeout, "the platform to settle", PlatformFault)
        return self.read_reg("PLAT_COUNT")

    def acc_start(self) -> None:
        """Start an accumulator dwell at the next mark."""
        self.command(Command.ACC_START)

    def acc_read(self) -> AccResult:
        """The accumulator's registers as an :class:`AccResult`."""
        v = self.read_regs(("ACC_STATUS", "ACC_FIRST_SEQ"))
        for name in ("ACC_SUM_A", "ACC_SUM_D", "ACC_START_A", "ACC_END_A", "ACC_START_D",
                     "ACC_END_D"):
            v[name] = self.read_reg(name)          # one burst each: the shared latch
        s = _R["ACC_STATUS"].unpack(v["ACC_STATUS"])
        flags = {n: bool(s["flags"] >> i & 1) for i, n in enumerate(ACC_FLAG_NAMES)}
        return AccResult(busy=bool(s["busy"]), done=bool(s["done"]), count=s["count"],
                         flags=flags, first_seq=v["ACC_FIRST_SEQ"], sum_a=v["ACC_SUM_A"],
                         sum_d=v["ACC_SUM_D"], start_a=v["ACC_START_A"], end_a=v["ACC_END_A"],
                         start_d=v["ACC_START_D"], end_d=v["ACC_END_D"])

    def acc_wait(self, *, timeout: float) -> AccResult:
        """Wait (board time, s) until the dwell is done; returns :meth:`acc_read`."""
        acc = _R["ACC_STATUS"]
        self._wait_for(lambda: acc.unpack(self.read_reg("ACC_STATUS"))["done"], timeout,
                       "the accumulator dwell", LinkTimeout)
        return self.acc_read()

    def board_time(self) -> float:
        """TIMEBASE in s."""
        return self.read_reg("TIMEBASE") / self.clock_hz

    def _wait_for(self, predicate, timeout, what, error):
        start = self.read_reg("TIMEBASE")
        while not predicate():
            self.link.poll()
            self.check_faults(ignore=0 if self.streaming else FaultBit.RECORD_LOST)
            elapsed = ((self.read_reg("TIMEBASE") - start) % _TIMEBASE_MOD) / self.clock_hz
            if elapsed > timeout:
                raise error(f"timed out after {timeout:g} s of board time waiting for {what}")

    # --- records and faults ------------------------------------------------------------------

    def stream(self, enable: bool) -> bool:
        """Switch the record stream on or off."""
        self.streaming = self.link.stream(enable)
        if not enable:
            self.last_seq = None
        return self.streaming

    def iter_records(self, *, max_idle: float = 10.0, strict: bool = False) -> Iterator[np.ndarray]:
        """Yield arrays of records (RECORD_DTYPE) as they arrive; FAULT frames raise. If no
        record comes for ``max_idle`` s of board time, LinkTimeout. ``strict``: a sequence gap
        or a ``lost`` flag raises RecordLoss (otherwise they are counted in ``seq_gaps``)."""
        idle_since = None
        empty = 0
        while True:
            self.link.poll()
            self.check_faults(ignore=0 if strict else FaultBit.RECORD_LOST)
            recs = self.link.take_records()
            if recs.size:
                self._check_seq(recs, strict)
                idle_since, empty = None, 0
                yield recs
                continue
            empty += 1
            if empty % 8 == 0:              # look at the board clock now and then
                now = self.read_reg("TIMEBASE")
                if idle_since is None:
                    idle_since = now
                elif ((now - idle_since) % _TIMEBASE_MOD) / self.clock_hz > max_idle:
                    raise LinkTimeout(f"no records for {max_idle:g} s of board time "
                                      "(is the bias table running?)")

    def collect(self, count: int, *, max_idle: float = 10.0, strict: bool = False) -> np.ndarray:
        """At least ``count`` records (all that arrived), as one array."""
        parts, total = [], 0
        for recs in self.iter_records(max_idle=max_idle, strict=strict):
            parts.append(recs)
            total += recs.size
            if total >= count:
                break
        return np.concatenate(parts) if parts else np.zeros(0, dtype=RECORD_DTYPE)

    def _check_seq(self, recs, strict):
        seq = recs["seq"].astype(np.int64)
        prev = np.concatenate(([self.last_seq if self.last_seq is not None else seq[0] - 1],
                               seq[:-1]))
        back = (prev - seq) % (1 << 32)
        if np.any((back > 0) & (back < 1 << 31)):      # the link drops duplicates and reorders
            i = int(np.argmax((back > 0) & (back < 1 << 31)))
            raise board_reset(f"its record sequence went back from {int(prev[i])} to "
                               f"{int(seq[i])}")
        gaps = int(np.count_nonzero((seq - prev) % (1 << 32) != 1))
        lost = int(np.count_nonzero(recs["lost"]))
        self.last_seq = int(seq[-1])
        self.seq_gaps += gaps
        if strict and (gaps or lost):
            raise RecordLoss(f"{gaps} sequence gap(s), {lost} record(s) flagged lost",
                             status=FaultBit.RECORD_LOST)

    def check_faults(self, *, ignore: int = 0) -> None:
        """Raise the exception for the FAULT frames received (bits in ``ignore`` excepted)."""
        status = 0
        for value in self.link.take_faults():
            status |= value
        status &= ~int(ignore)
        if status:
            raise fault_error(status)

    # --- summary -----------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """A summary dict of the board's state (JSON-friendly)."""
        v = {}
        for names in STATUS_READS:
            v.update(self.read_regs(names))
        return status_summary(v, self.info, self.clock_hz, self.link.counters)

    def close(self) -> None:
        self.link.close()

    def __enter__(self) -> Board:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_board(url: str | None = None, *, device: Any = None,
               expected_build_hash: int | None = None, timeout: float = 0.5, retries: int = 2,
               trace: Callable[..., Any] | None = None) -> Board:
    """Open and identify a board: an in-process byte ``device`` (``--sim``), a ``url``, or
    (neither) the first FTDI bridge of a supported board that answers with the right MAGIC.
    Returns an identified :class:`Board`."""
    def attempt(transport):
        board = Board(Link(transport, timeout=timeout, retries=retries, trace=trace))
        try:
            board.identify(expected_build_hash=expected_build_hash)
        except BaseException:
            transport.close()
            raise
        return board

    if device is not None:
        return attempt(DeviceTransport(device))
    if url:
        return attempt(open_transport(url))
    candidates = ftdi_candidates()
    tried = []
    for cand, desc in candidates:
        try:
            return attempt(open_transport(cand))
        except PermissionDenied:
            raise
        except (NoBoard, LinkTimeout, GatewareMismatch) as exc:
            tried.append(f"{cand} ({desc}): {exc}")
    if tried:
        raise NoBoard("no FTDI bridge answered as a north-finder board: " + "; ".join(tried))
    raise NoBoard("no board found: no FT231X (0403:6015) or FT2232H (0403:6010) USB bridge")
