"""Result files: one CSV per run (header row, ``time`` first) and ``summary.json``.

Every output file of servo-cosim (CSV, ``summary.json``, figures, parameter
files) is written through :func:`atomic_write`: into a temporary file in the
same folder, renamed over the target when complete. A writer that stops half
way (an exception, Ctrl-C) leaves the previous file as it was and no
temporary file behind, so a file at its final name is always whole. This
guards against interrupted processes, not against power loss (no fsync).

Every number of a result CSV is written in Python's shortest repr (``repr(float)``):
the fewest digits that read back as the same double, so a CSV read back
(:func:`read_csv`) holds exactly the values the master computed and two runs
that agree bit for bit give the same files.

A run's CSV is streamed (:class:`CsvWriter`): whole rows are appended and
flushed after every block of steps, into the temporary file, which becomes
``<run>.csv`` when the run ends, however it ends. If the process is killed
outright, the rows written so far are in ``.<run>.csv.<random>.tmp``.
"""
from contextlib import contextmanager
import errno
import io
import json
import math
import os
from pathlib import Path
import re
import tempfile

try:
    import fcntl
except ImportError:  # not POSIX: folders are not locked
    fcntl = None

import numpy as np

from servo_cosim.fmu_src import PLAIN_FILE_MODE
from servo_cosim.scenarios.engine import stepping
from servo_cosim.scenarios.language.errors import ScenarioError

__all__ = ["default_output_folder", "check_output_folder", "claim_output_folder", "LOCK_FILE", "atomic_write",
           "CsvWriter", "CsvSink", "csv_rows", "repr_rows", "write_csv",
           "read_csv", "write_summary"]



def csv_rows(data):
    """The CSV text of rows of doubles: each value as its shortest repr, which reads back exactly.

    Written by the master's C library when it is built
    (:func:`servo_cosim.scenarios.engine.stepping.csv_text`, much faster),
    else by :func:`repr_rows`: the same text either way.

    Parameters
    ----------
    data : numpy.ndarray
        Shape ``(rows, columns)``.

    Returns
    -------
    str
        One line per row, values separated by ``,``, each line ending in a
        newline; NaN as ``nan``, infinities as ``inf`` and ``-inf``.
    """
    data = np.ascontiguousarray(data, dtype=np.float64)
    if data.size == 0:
        return ""
    text = stepping.csv_text(data)
    return repr_rows(data) if text is None else text


def repr_rows(data):
    """:func:`csv_rows` in Python: ``repr`` of each value (the definition of the text).

    Parameters
    ----------
    data : numpy.ndarray
        Shape ``(rows, columns)``, not empty.

    Returns
    -------
    str
    """
    # one % operation over all the values: a fast run's CSV otherwise costs as much as its steps
    line = ",".join(["%r"] * data.shape[1]) + "\n"
    return (line * data.shape[0]) % tuple(np.asarray(data, dtype=float).ravel().tolist())


def default_output_folder(scenario, option="--out"):
    """``results/<scenario name>``, for a name that is a plain folder name; else a ScenarioError.

    The name is the scenario file's stem: a file called ``...toml`` has the
    stem ``..``, which would make the default folder the current one's parent.

    Raises
    ------
    servo_cosim.scenarios.language.errors.ScenarioError
        The stem is not letters, digits, ``_``, ``-`` and ``.`` starting with
        a letter, digit or ``_``.
    """
    name = scenario.name
    if not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]*", name):
        raise ScenarioError(scenario.path, option, f"the file name {name!r} is no plain folder name for the "
                                                   f"default results/<name>/ folder; give {option} FOLDER or "
                                                   f"rename the file (letters, digits, _, - and .)")
    return Path("results") / name


def check_output_folder(path, option="--out"):
    """Check, before any work, that ``path`` is a folder this process can write in or create.

    Parameters
    ----------
    path : str or pathlib.Path
    option : str
        The command-line option that gave it, for the message.

    Raises
    ------
    servo_cosim.scenarios.language.errors.ScenarioError
        ``path`` is a file, lies under a file, or its nearest existing
        folder is not writable.
    """

    path = Path(path)
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if existing == path and not path.is_dir():
        raise ScenarioError(None, option, f"{path} is a file, not a folder; give a folder for the results")
    if not existing.is_dir():
        raise ScenarioError(None, option, f"cannot create the folder {path}: {existing} is a file; "
                                          f"give a folder for the results")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ScenarioError(None, option, f"cannot write in {existing} (permission denied); "
                                          f"give a folder you can write to")


#: The file in an output folder that a command holds locked while it writes there.
LOCK_FILE = ".servo-cosim.lock"

_claimed = {}  # folder (resolved) -> [times claimed, its open lock file], in this process


@contextmanager
def claim_output_folder(path, option="--out"):
    """Own the output folder ``path`` while inside: one command at a time writes there.

    Creates the folder and locks ``.servo-cosim.lock`` in it (``flock``: the
    lock ends with the process, however it ends, so a killed command never
    leaves the folder locked), writing this process's id into it; that write
    is also the proof, before any work, that the folder can be written. A
    process may claim a folder it holds again (nested claims). Left by an
    exception, a folder this claim created is removed again if nothing but
    the lock file is in it (a refused command leaves no folder behind).

    Raises
    ------
    servo_cosim.scenarios.language.errors.ScenarioError
        Another process holds the folder, or it cannot be created or written.
    """
    check_output_folder(path, option)
    path = Path(path)
    created = [folder for folder in [path, *path.parents] if not folder.exists()]  # deepest first
    try:
        path.mkdir(parents=True, exist_ok=True)
        key = path.resolve()
        if key in _claimed:
            _claimed[key][0] += 1
            handle = None
        else:
            handle = open(key / LOCK_FILE, "a+", encoding="utf-8")
    except OSError as error:
        _remove_created(created)
        raise ScenarioError(None, option, f"cannot write in {path}: {error.strerror or error}; "
                                          f"give a folder you can write to") from None
    if handle is not None:
        try:
            _lock(handle, path, option)
            handle.seek(0)
            handle.truncate()
            handle.write(f"{os.getpid()}\n")
            handle.flush()
        except OSError as error:
            handle.close()
            _remove_created(created)
            raise ScenarioError(None, option, f"cannot write in {path}: {error.strerror or error}; "
                                              f"give a folder you can write to (with free space)") from None
        except BaseException:
            handle.close()
            raise
        _claimed[key] = [1, handle]
    try:
        yield path
    except BaseException:
        if _claimed[key][0] == 1:
            _remove_created(created)  # while still locked: nobody else can have begun there
        raise
    finally:
        _claimed[key][0] -= 1
        if _claimed[key][0] == 0:
            _claimed.pop(key)[1].close()  # the lock goes with the file; the file stays (another may hold it now)


def _remove_created(created):
    """Remove the folders a claim created (deepest first) while they hold no file but the lock file."""
    for folder in created:
        try:
            if {p.name for p in folder.iterdir()} <= {LOCK_FILE}:
                (folder / LOCK_FILE).unlink(missing_ok=True)
                folder.rmdir()
        except OSError:  # not there, or not empty (another's): left alone
            return


def _lock(handle, path, option):
    """Lock ``handle`` for this process, or say which process holds it."""
    if fcntl is None:
        return
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as error:
        if error.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
            raise
        handle.seek(0)
        holder = handle.read().strip()
        handle.close()
        who = f"process {holder}" if holder.isdigit() else "another process"
        raise ScenarioError(None, option, f"{path} is in use: {who} (another servo-cosim command) writes its "
                                          f"results there; wait for it to end or give another folder") from None


def _temporary(path, binary):
    """``(file object, temporary path)`` beside ``path``, with a plain file's permissions."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(handle, PLAIN_FILE_MODE)  # mkstemp makes it private (0600)
    except (AttributeError, OSError):  # no fchmod (Windows) or a file system without modes
        pass
    if binary:
        return os.fdopen(handle, "wb"), Path(temporary)
    return os.fdopen(handle, "w", encoding="utf-8", newline="\n"), Path(temporary)


@contextmanager
def atomic_write(path, binary=False):
    """Write ``path`` all at once: yield a file in the same folder, rename it to ``path`` at the end.

    Parameters
    ----------
    path : str or pathlib.Path
        The target; its folder is created when missing.
    binary : bool
        Yield a binary file (e.g. for ``figure.savefig(handle, format="png")``);
        default a UTF-8 text file.

    Yields
    ------
    file object
        Write the whole content to it. When the ``with`` body raises (or
        is interrupted), the temporary file is removed and ``path`` keeps
        its previous content.
    """
    path = Path(path)
    handle, temporary = _temporary(path, binary)
    try:
        with handle:
            yield handle
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


class CsvWriter:
    """A run's CSV, streamed: a header, then blocks of whole rows, each flushed at once.

    The rows go to a temporary file beside ``path`` (see the module doc);
    :meth:`close` renames it to ``path``. Use as a context manager: on a
    normal exit or a ``KeyboardInterrupt`` the whole rows written so far
    become ``path`` (the run is marked incomplete in ``summary.json``); on
    any other exception (e.g. a full disk) nothing is published and ``path``
    is left as it was.

    Parameters
    ----------
    path : str or pathlib.Path
    """

    def __init__(self, path):
        self.path = Path(path)
        self.rows = 0
        self._handle, self._temporary = _temporary(self.path, binary=False)
        self._good = 0  # bytes of whole rows in the file

    def write(self, columns, data):
        """Append rows (the header first, on the first call).

        Parameters
        ----------
        columns : list of str
            ``"time"`` then ``component.variable`` names.
        data : numpy.ndarray
            Shape ``(rows, len(columns))``; NaN is written as ``nan``.
        """
        text = io.StringIO()
        if self._good == 0:
            text.write(",".join(columns) + "\n")
        text.write(csv_rows(data))
        self._handle.write(text.getvalue())
        self._handle.flush()
        self._good = self._handle.tell()
        self.rows += len(data)

    def close(self):
        """Publish the rows written so far as ``path`` (a partial last block is cut off).

        If that fails (e.g. a full disk), the temporary file is removed and
        the error raised.
        """
        if self._handle.closed:
            return
        try:
            self._handle.truncate(self._good)
            self._handle.close()
            if self._good == 0:  # not even a header: nothing to publish
                self._temporary.unlink(missing_ok=True)
                return
            os.replace(self._temporary, self.path)
        except BaseException:
            self.discard()
            raise

    def discard(self):
        """Remove the temporary file; ``path`` keeps its previous content. Never fails for a full disk."""
        try:
            self._handle.close()  # flushes what is buffered: fails again on a full disk
        except OSError:
            pass
        finally:
            self._temporary.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, kind, error, trace):
        if kind is None or issubclass(kind, KeyboardInterrupt):
            self.close()
        else:
            self.discard()


class CsvSink:
    """Where the runs of a scenario stream their rows: ``<out_dir>/<run>.csv``, one :class:`CsvWriter` per run.

    Picklable (a folder name): worker processes stream their runs' CSVs themselves.

    Parameters
    ----------
    out_dir : str or pathlib.Path
    """

    def __init__(self, out_dir):
        self.out_dir = Path(out_dir)

    def open(self, run):
        """The :class:`CsvWriter` of ``run`` (a context manager; ``write(columns, data)``, ``discard()``)."""
        return CsvWriter(self.out_dir / f"{run}.csv")


def write_csv(path, columns, data):
    """Write recorded rows with a header row, atomically.

    Parameters
    ----------
    path : str or pathlib.Path
    columns : list of str
        ``"time"`` then ``component.variable`` names.
    data : numpy.ndarray
        Shape ``(rows, len(columns))``; NaN is written as ``nan``.
    """
    with atomic_write(path) as handle:
        handle.write(",".join(columns) + "\n")
        handle.write(csv_rows(data))


def read_csv(path):
    """Read a CSV written by :func:`write_csv` or :class:`CsvWriter`.

    Returns
    -------
    tuple
        ``(columns, data)``: list of str and a 2-D numpy array.
    """
    path = Path(path)
    with path.open() as handle:
        columns = handle.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return columns, data


def _finite_or_none(value):
    """JSON has no NaN or Infinity: write those as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite_or_none(v) for v in value]
    return value


def write_summary(path, summary):
    """Write ``summary.json`` atomically (a partial file never replaces a good one)."""
    with atomic_write(path) as handle:
        handle.write(json.dumps(_finite_or_none(summary), indent=2) + "\n")
