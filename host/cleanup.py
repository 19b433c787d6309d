"""What every procedure does around its open session (:class:`host.session.Session`): report a
progress step, clean up after it (on an error or Ctrl-C stop the platform and the bias table; save
the records received, close the data file with the reason, close the board; a lost link's message
says where and how many records were saved), and the link's counters for its result.
"""

import contextlib

import numpy as np

from contract.registers import Command
from . import interrupt
from .errors import LinkLost


def _step(progress, done, total, label):
    if progress is not None:
        progress.step(done, total, label)


@contextlib.contextmanager
def finished(session):
    """``with finished(session):`` a procedure's body, then :func:`_finish` with the exception
    that ended it (None when it ran to the end), which it re-raises."""
    try:
        yield session
    except BaseException as exc:
        _finish(session, exc)
        raise
    _finish(session, None)


def _finish(session, exc):
    """Clean up after a procedure: on an error or Ctrl-C stop the platform and the bias table;
    save every record received; close the data file (``end`` with the reason); close the
    board; nothing if the session is closed already (``session.closed``)."""
    if getattr(session, "closed", False):
        return
    if isinstance(exc, KeyboardInterrupt):
        interrupt.clear()           # the stop request has arrived: the clean-up may talk
    if isinstance(exc, LinkLost) and not getattr(exc, "_nf_context", False):
        n = sum(len(p) for p in session.parts) + session.board.link.pending_records
        where = f"; they are saved in {session.writer.path}" if session.writer is not None else ""
        exc.args = (f"link to the board lost during {session.phase}: {exc}. "
                    f"{n} records had arrived{where}",)
        exc._nf_context = True
    try:
        if exc is not None:
            _safe_stop(session)
        try:
            session.take()
        except Exception:
            pass
    finally:
        try:
            if session.writer is not None:
                if exc is None:
                    session.writer.close()
                elif isinstance(exc, KeyboardInterrupt):
                    session.writer.close(reason="interrupted")
                else:
                    session.writer.close(reason="error",
                                         summary={"error": f"{type(exc).__name__}: {exc}"})
        finally:
            session.closed = True
            session.board.close()


def _link_summary(session):
    """The link's counters and the records missing from the sequence (lost on the way)."""
    c = session.board.link.counters
    seq = session.records()["seq"].astype(np.int64)
    steps = np.diff(seq) % (1 << 32)
    return {k: c[k] for k in ("records", "frames_ok", "crc_errors", "framing_errors", "timeouts",
                              "corrupt_replies", "retries", "command_resends")} | {"records_missing": int(np.sum(steps[steps > 0] - 1))}


def _safe_stop(session):
    """Stop the platform and the bias table; errors (a lost link) are ignored."""
    try:
        session.board.command(Command.PLAT_STOP | Command.BIAS_STOP)
    except Exception:
        pass
