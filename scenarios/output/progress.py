"""Progress of a long job: a tqdm bar with its ETA on a terminal, plain lines otherwise (CI logs)."""
import math
import sys
import time

__all__ = ["Progress"]


class Progress:
    """Progress of ``total`` units of work (runs, cases), drawn by tqdm or printed as plain lines.

    On a terminal: a tqdm bar (ETA included). Elsewhere (a pipe, a CI log):
    one line ``label: done/total units, elapsed s, ETA s`` each time another
    ``1/lines`` of the work is done (the end included).

    Parameters
    ----------
    label : str
        First on the line (the scenario's or command's name).
    total : int
        Units of work.
    unit : str
        Name of one unit (``"run"``, ``"case"``).
    stream : file, optional
        Default ``sys.stdout``, in order with the command's other lines (errors and warnings go to stderr).
    initial : float
        Units done before this process started (resumed work); no ETA is based on them.
    started : float, optional
        ``time.perf_counter()`` when the job started (e.g. before building
        the FMUs), default now; the elapsed time counts from there.
    leave : bool
        Keep the bar on the terminal when closed (False: erase it).
    delay : float
        [s] before a bar is first drawn (short jobs stay quiet on a terminal).
    lines : int
        Plain lines for the whole job.
    shown : bool
        False: show nothing (the work is done quietly).
    fractional : bool
        The work is done in fractions of a unit (the runs' steps): the
        count is shown with one decimal.
    every : float, optional
        [s]: plain lines also this often at least while work gets done, the
        first when the first unit is done (a long job whose ``1/lines``
        takes minutes shows from the start that it moves).
    """

    def __init__(self, label, total, unit, stream=None, initial=0, started=None, leave=True, delay=0.0,
                 lines=20, shown=True, fractional=False, every=None):
        self.label, self.total, self.unit = label, total, unit
        self.stream = stream if stream is not None else sys.stdout
        self.started = time.perf_counter() if started is None else started
        self.initial, self.done, self.lines = initial, initial, lines
        self.last_tick = int(lines * initial / max(total, 1))  # a line once some work is done
        self.shown, self.every = shown, every
        self.last_line = -math.inf  # with ``every``, the first unit done prints a line
        self.bar, self.printed = None, None
        if shown and getattr(self.stream, "isatty", lambda: False)():
            from tqdm import tqdm  # on a terminal only: a run in a CI log or a worker needs no tqdm
            count = "{l_bar}{bar}| {n:.1f}/{total_fmt} [{elapsed}<{remaining}]" if fractional else None
            self.bar = tqdm(total=total, initial=initial, unit=unit, desc=label, file=self.stream,
                            dynamic_ncols=True, leave=leave, delay=delay, bar_format=count)
            self.bar.start_t -= time.perf_counter() - self.started  # the clock includes what came first

    def update(self, done):
        """Report ``done`` units of work so far (fractions allowed; it never goes back)."""
        done = min(max(done, self.done), self.total)
        if self.bar is not None:
            self.bar.update(done - self.done)
            self.done = done
            return
        self.done = done
        if not self.shown:
            return
        tick = int(self.lines * done / max(self.total, 1))
        if tick != self.last_tick:  # the end is a tick of its own
            self.last_tick = tick
            self._line()
        elif self.every is not None and time.perf_counter() - self.last_line >= self.every:
            self._line()

    def skip(self):
        """Count one unit found done already (resumed work): shown as done, not in the ETA."""
        self.initial += 1
        if self.bar is not None:
            self.bar.update(1)
            self.done += 1
            return
        self.update(self.done + 1)

    def _line(self):
        self.printed, self.last_line = self.done, time.perf_counter()
        elapsed = time.perf_counter() - self.started
        ran = self.done - self.initial
        eta = elapsed / ran * (self.total - self.done) if ran > 0 else math.nan
        count = f"{self.done:g}" if float(self.done).is_integer() else f"{self.done:.1f}"
        print(f"{self.label}: {count}/{self.total} {self.unit}s, {elapsed:.1f} s, ETA {eta:.0f} s",
              file=self.stream, flush=True)

    def close(self):
        """Finish the bar, or print the last line (of work that stopped short) if not printed yet."""
        if self.bar is not None:
            self.bar.close()
        elif self.printed is not None and self.printed != self.done:
            self._line()
