"""A stop request (SIGINT, SIGTERM) that cannot be lost.

The CLI's signal handler raises :class:`Stopped` at once; but an exception raised by a signal
handler can be swallowed where it lands: numpy, for one, drops errors raised while it looks up
an object's special attributes. So the request is also remembered, and the link to the board
raises it again at its next request or poll (:func:`check`), until the procedure's clean-up
takes it (:func:`clear`): the clean-up itself talks to the board.
"""

import signal

__all__ = ["Stopped", "request", "check", "clear", "pending"]

_pending = None


class Stopped(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived: unwinds the procedure like Ctrl-C (motion stopped, data file
    closed as interrupted)."""

    def __init__(self, signum):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def request(signum):
    """Remember a stop request and raise it (call from the signal handler)."""
    global _pending
    _pending = signum
    raise Stopped(signum)


def check():
    """Raise the pending stop request, if any."""
    if _pending is not None:
        raise Stopped(_pending)


def pending():
    """The signal number of the pending stop request, or None."""
    return _pending


def clear():
    """The stop request has reached the clean-up: forget it."""
    global _pending
    _pending = None
