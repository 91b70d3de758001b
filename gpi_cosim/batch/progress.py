"""Progress of long work on stderr: a tqdm bar on a terminal, a whole line now and then
anywhere else.

A bar redraws itself with carriage returns: in a log file (a batch job's, CI's) that is
one endless line, and the sweep's own messages run into it. Off a terminal
:class:`ProgressLines` writes a line at most every :data:`EVERY` seconds and one at the
end, with the same count, rate and postfix.

Imports: nothing of gpi_cosim (tqdm on use).
"""

from __future__ import annotations

import sys
import time

#: Seconds between two progress lines off a terminal.
EVERY = 30.0


def progress_bar(*, total: int, desc: str, unit: str, initial: int = 0, **bar_options):
    """A progress display of ``total`` ``unit``\\ s on stderr, ``initial`` of them done:
    tqdm's bar (with ``bar_options``) on a terminal, :class:`ProgressLines` elsewhere."""
    if getattr(sys.stderr, "isatty", lambda: False)():
        from tqdm import tqdm

        tqdm.monitor_interval = 0
        return tqdm(total=total, initial=initial, unit=unit, desc=desc, file=sys.stderr,
                    **bar_options)
    return ProgressLines(total, desc, unit, initial)


class ProgressLines:
    """What a tqdm bar says, as a line every :data:`EVERY` seconds and at the end:
    ``sweep_gains: 120/400 runs (30%), 8.1 run/s, 15 s``.

    The subset of tqdm's interface the sweeps and tunes use: :meth:`update`,
    :meth:`set_postfix_str`, :meth:`close`, ``leave`` (False: no line at the end, so that
    an error is the last line) and the context manager.
    """

    def __init__(self, total: int, desc: str, unit: str, initial: int = 0):
        self.total, self.desc, self.unit = total, desc, unit
        self.n = self.initial = initial
        self.leave = True
        self.postfix = ""
        self.started = self.written = time.monotonic()
        self.shown: int | None = None  # the count the last line gave

    def update(self, n: int = 1) -> None:
        self.n += n
        if time.monotonic() - self.written >= EVERY:
            self._write()

    def set_postfix_str(self, text: str = "", refresh: bool = True) -> None:
        self.postfix = text

    def close(self) -> None:
        """The last line, unless the one before said the same (or ``leave`` is False)."""
        if self.leave and self.shown != self.n:
            self._write()
        self.leave = False  # once

    def _write(self) -> None:
        now = time.monotonic()
        elapsed = now - self.started
        rate = (self.n - self.initial) / elapsed if elapsed > 0 else 0.0
        share = f" ({self.n / self.total:.0%})" if self.total else ""
        postfix = f", {self.postfix}" if self.postfix else ""
        print(f"{self.desc}: {self.n}/{self.total} {self.unit}s{share}, {rate:.3g} "
              f"{self.unit}/s, {elapsed:.0f} s{postfix}", file=sys.stderr, flush=True)
        self.written, self.shown = now, self.n

    def __enter__(self) -> ProgressLines:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
