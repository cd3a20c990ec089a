"""Read and check a table file: a time column and named signal columns with their units.

The file is CSV (comma separated, UTF-8). Lines starting with ``#`` are comments (where a
recording says what it is and where it comes from); the first other line is the header, one
cell per column written ``name [unit]``; every further line is one row of numbers::

    # load torque recorded on the rig, 2 ms
    time [s], tau_load [N.m]
    0.0, 0.02
    0.002, 0.021

The first column is the time in s, strictly increasing from row to row. The other columns
are signals, named like Python identifiers (they become FMU outputs), each in one of
:data:`UNITS`. :func:`parse_table` checks all of it and raises :class:`TableError` with one
line that names the row (its line in the file) and the column.

Standard library only: this module runs inside the TableSource FMU.
"""
import csv
import io
import math
import re

__all__ = ["TIME_COLUMN", "TIME_TOLERANCE", "UNITS", "Table", "TableError", "format_table", "parse_table", "read_table"]

#: Name and unit of the first column.
TIME_COLUMN = ("time", "s")

#: [s] A source time within this of a row's time is that row's time: the source sums its
#: communication steps, a master may multiply them, and the two can differ in the last bit.
#: Rows must lie further apart than twice this.
TIME_TOLERANCE = 1e-9

#: Unit of a signal column -> units of its first and second time derivatives (FMI notation;
#: build_fmus.BASE_UNITS defines each of them in SI base units).
UNITS = {
    "1": ("1/s", "1/s2"),
    "rad": ("rad/s", "rad/s2"),
    "rad/s": ("rad/s2", "rad/s3"),
    "rad/s2": ("rad/s3", "rad/s4"),
    "N.m": ("N.m/s", "N.m/s2"),
}

_CELL = re.compile(r"^\s*([A-Za-z][A-Za-z0-9_]*)\s*\[\s*([^\]]*?)\s*\]\s*$")
#: Suffixes of the derivative outputs; a column may not end in one (its name would clash).
DERIVATIVE_SUFFIXES = ("_der", "_der2")


class TableError(ValueError):
    """A table file that cannot be played; the message is one line naming the row and column."""


class Table:
    """A checked table: the times and, per signal column, its unit and values.

    Attributes
    ----------
    times : list of float
        [s], strictly increasing, at least one.
    columns : list of str
        Signal names, in file order (without the time column).
    units : dict
        Column name -> unit (a key of :data:`UNITS`).
    values : dict
        Column name -> list of float, one per time.
    """

    def __init__(self, times, columns, units, values):
        self.times, self.columns, self.units, self.values = times, columns, units, values

    def __len__(self):
        return len(self.times)


def read_table(path):
    """:func:`parse_table` of the file ``path`` (UTF-8)."""
    with open(path, encoding="utf-8", newline="") as stream:
        return parse_table(stream.read())


def parse_table(text, reserved=()):
    """Check the text of a table file and return its :class:`Table`.

    Parameters
    ----------
    text : str
        The file's content.
    reserved : iterable of str
        Names a signal column may not have (those of the player's own attributes).

    Returns
    -------
    Table

    Raises
    ------
    TableError
        No header, a bad header cell or unit, a duplicate or reserved column name, a row with
        too few or too many cells, a cell that is not a finite number, times not strictly
        increasing (a duplicate or an unsorted row), or no data row.
    """
    lines = [(number, line) for number, line in enumerate(text.splitlines(), start=1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise TableError("no header line; the first line that is not a # comment must be "
                         "'time [s], NAME [UNIT], ...'")
    rows = csv.reader(io.StringIO("\n".join(line for _, line in lines)))
    header_line = lines[0][0]
    columns, units = _header(next(rows), header_line, set(reserved))
    times, values = [], {name: [] for name in columns}
    previous = None
    for (line, _), cells in zip(lines[1:], rows):
        row = len(times) + 1
        if len(cells) != len(columns) + 1:
            raise TableError(f"row {row} (line {line}) has {len(cells)} cells, the header {len(columns) + 1} "
                             f"(time, {', '.join(columns)}); give one number per column")
        numbers = [_number(cell, row, line, name) for cell, name in zip(cells, ("time",) + tuple(columns))]
        t = numbers[0]
        if previous is not None and not t - previous > 2.0 * TIME_TOLERANCE:
            problem = "repeats" if t == previous else "is earlier than" if t < previous else "lies within 2 ns of"
            raise TableError(f"row {row} (line {line}), column time: {t!r} s {problem} the time of the row "
                             f"before ({previous!r} s); the times must increase strictly from row to row")
        previous = t
        times.append(t)
        for name, value in zip(columns, numbers[1:]):
            values[name].append(value)
    if not times:
        raise TableError(f"no data row after the header (line {header_line}); give at least one row of numbers")
    return Table(times, list(columns), units, values)


def _header(cells, line, reserved):
    """``(columns, units)`` of the header cells, the time column checked and left out."""
    parsed = []
    for position, cell in enumerate(cells, start=1):
        match = _CELL.match(cell)
        if not match:
            raise TableError(f"header (line {line}), column {position}: {cell.strip()!r} is not 'NAME [UNIT]'; "
                             f"write e.g. 'tau_load [N.m]' (a name of letters, digits and _, its unit in brackets)")
        parsed.append(match.groups())
    if not parsed or parsed[0] != TIME_COLUMN:
        first = f"'{cells[0].strip()}'" if cells else "nothing"
        raise TableError(f"header (line {line}), column 1: the first column must be 'time [s]', not {first}")
    if len(parsed) < 2:
        raise TableError(f"header (line {line}): only the time column; add at least one signal column 'NAME [UNIT]'")
    columns, units = [], {}
    for name, unit in parsed[1:]:
        where = f"header (line {line}), column {name}"
        if name in units or name == TIME_COLUMN[0]:
            raise TableError(f"{where}: the name appears twice; give every column its own name")
        if name in reserved or name.startswith("_"):
            raise TableError(f"{where}: the name is reserved by the player; choose another")
        if name.endswith(DERIVATIVE_SUFFIXES):
            raise TableError(f"{where}: a name may not end in {' or '.join(DERIVATIVE_SUFFIXES)}, which name the "
                             f"derivative outputs; choose another")
        if unit not in UNITS:
            raise TableError(f"{where}: unit [{unit}] is not one of [{'], ['.join(UNITS)}]; "
                             f"give the values in SI units")
        columns.append(name)
        units[name] = unit
    return columns, units


def _number(cell, row, line, column):
    try:
        value = float(cell)
    except ValueError:
        raise TableError(f"row {row} (line {line}), column {column}: {cell.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise TableError(f"row {row} (line {line}), column {column}: {cell.strip()!r} is not a finite number; "
                         f"fill the gap or drop the row")
    return value


def format_table(columns, rows, comments=()):
    """The text of a table file: comment lines, the header, the rows at full precision.

    Parameters
    ----------
    columns : sequence of (str, str)
        ``(name, unit)`` of every signal column (the time column comes first by itself).
    rows : iterable of sequence of float
        ``(time [s], value, ...)``, one value per column; written with ``repr``, so they read
        back to the same doubles.
    comments : iterable of str
        Lines written first, each after ``# ``: what the table is and where it comes from.

    Returns
    -------
    str
    """
    lines = [f"# {line}" for line in comments]
    lines.append(", ".join(f"{name} [{unit}]" for name, unit in (TIME_COLUMN,) + tuple(columns)))
    lines += [", ".join(repr(float(x)) for x in row) for row in rows]
    return "\n".join(lines) + "\n"
