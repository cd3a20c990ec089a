"""A one-line progress bar on the terminal; silent when the stream is not a terminal."""
import sys
import time

__all__ = ["ProgressBar"]


class ProgressBar:
    """Draws ``label [#####-----]  42%  2/5 runs done  12 s`` on one line.

    Parameters
    ----------
    label : str
        Shown first (the scenario name).
    n_runs : int
        Number of runs whose fractions are averaged.
    stream : file, optional
        Default ``sys.stderr``. Nothing is drawn unless it is a terminal.
    delay : float
        Seconds before the first draw, so that short runs stay quiet.
    """

    WIDTH = 30

    def __init__(self, label, n_runs, stream=None, delay=1.0):
        self.label, self.n_runs = label, max(n_runs, 1)
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.started = time.monotonic()
        self.delay = delay
        self.last_draw = 0.0
        self.drawn = False

    def update(self, fractions, force=False):
        """Redraw for the per-run fractions done (each 0..1), at most 10 times a second."""
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and (now - self.started < self.delay or now - self.last_draw < 0.1):
            return
        self.last_draw = now
        fractions = list(fractions)
        done = sum(fractions) / self.n_runs
        filled = int(round(done * self.WIDTH))
        finished = sum(1 for f in fractions if f >= 1.0)
        line = (f"\r{self.label} [{'#' * filled}{'-' * (self.WIDTH - filled)}] {100 * done:3.0f}%  "
                f"{finished}/{self.n_runs} runs done  {now - self.started:.0f} s")
        self.stream.write(line)
        self.stream.flush()
        self.drawn = True

    def clear(self):
        """Erase the bar (before printing anything else on the terminal)."""
        if self.drawn:
            self.stream.write("\r" + " " * (len(self.label) + self.WIDTH + 40) + "\r")
            self.stream.flush()
            self.drawn = False
