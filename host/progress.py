"""A progress bar on stderr for long procedures, and the callback interface they report through.

Procedures call ``progress.step(done, total, label)`` (``total`` None when unknown) and
``progress.message(text)`` for a line of news; they never check whether anything is shown. The bar
is drawn only on a terminal and never with ``--json``; :data:`SILENT` does nothing at all.
"""

import numbers
import sys
import time

__all__ = ["Progress", "SILENT"]


class Progress:
    """One-line progress bar on ``stream`` (default stderr).

    ``enabled`` None: draw only when ``stream`` is a TTY. ``min_interval`` (s) limits redraws;
    the last step (``done == total``) is always drawn. ``width`` is the bar's width in characters.
    """

    def __init__(self, *, stream=None, enabled=None, width=30, min_interval=0.1):
        self.stream = sys.stderr if stream is None else stream
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self.width = width
        self.min_interval = min_interval
        self._last = None          # monotonic time of the last draw
        self._drawn = 0            # length of the line on screen, 0 if none

    def step(self, done, total=None, label=""):
        """Report ``done`` of ``total`` units (samples, finds, seconds...) of the task ``label``."""
        if not self.enabled:
            return
        now = time.monotonic()
        final = total is not None and done >= total
        if not final and self._last is not None and now - self._last < self.min_interval:
            return
        self._last = now
        self._draw(self.render(done, total, label))

    def render(self, done, total=None, label=""):
        """The text of the bar for these values (no drawing)."""
        head = f"{label} " if label else ""
        if not total or total <= 0:
            return f"{head}{_num(done)}"
        frac = min(max(done / total, 0.0), 1.0)
        fill = int(frac * self.width)           # never more than done
        bar = "#" * fill + "." * (self.width - fill)
        return f"{head}[{bar}] {_num(done)}/{_num(total)} {100 * frac:3.0f}%"

    def message(self, text):
        """A line of news above the bar (shown only when the bar is)."""
        if not self.enabled:
            return
        self._clear()
        self.stream.write(f"{text}\n")
        self.stream.flush()

    def close(self):
        """End the bar's line."""
        if self.enabled and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = 0

    def _clear(self):
        if self._drawn:
            self.stream.write("\r" + " " * self._drawn + "\r")
            self._drawn = 0

    def _draw(self, line):
        pad = max(0, self._drawn - len(line))
        self.stream.write("\r" + line + " " * pad)
        self.stream.flush()
        self._drawn = len(line)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _num(x):
    return f"{int(x)}" if isinstance(x, numbers.Integral) else f"{float(x):.1f}"


#: A progress reporter that shows nothing.
SILENT = Progress(enabled=False)
