"""Result files that Dymola's and OpenModelica's (OMEdit's) plot windows open: MAT v4 in their trajectory layout.

Both tools write a simulation result (Dymola's ``dsres.mat``, OpenModelica's
``<model>_res.mat``) as six MAT v4 matrices, in this order, and read a file
of that layout back into their plot windows. :func:`write_mat` writes it in
the transposed form (``binTrans``) both write by default:

``Aclass``
    4 x 11 characters, the rows ``Atrajectory`` (a trajectory result),
    ``1.1`` (the layout's version), an empty row and ``binTrans`` (the
    matrices below are stored transposed), padded with blanks.
``name``
    characters, one column per variable (longest name x variables), padded
    with blanks: ``time`` first, then ``component.variable`` (the tools'
    variable browser shows the dots as a tree), then the parameters.
``description``
    the same layout; each ends with the variable's unit in brackets,
    ``text [unit]``, where both tools read the unit (Dymola adds
    ``|displayUnit``; none is written here).
``dataInfo``
    int32, 4 x variables, one column per variable: the matrix holding it
    (0 time, 1 ``data_1``, 2 ``data_2``), its 1-based row there (a negative
    row would mean the negated values, an alias; none is written), the
    interpolation (0 linear) and the extrapolation outside the time range
    (-1 undefined, for time; 0 hold the first/last value). Time is
    ``(0, 1, 0, -1)``, a recorded variable ``(2, k, 0, 0)`` with ``k >= 2``,
    a parameter ``(1, k, 0, 0)`` with ``k >= 2``.
``data_1``
    doubles, (1 + parameters) x 2: row 1 the start and stop time [s], each
    further row one parameter's value at start and at stop (the same value).
``data_2``
    doubles, (1 + recorded variables) x time points: row 1 time [s], each
    further row one recorded variable; the doubles given, bit for bit (for
    ``run --mat`` those of the run's CSV).

:func:`read_mat` reads the layout back the way those tools do (for tests and
for users without them).
"""
from pathlib import Path

import numpy as np

from servo_cosim.scenarios.output.results import atomic_write

__all__ = ["write_mat", "read_mat", "ACLASS_ROWS"]

#: The rows of ``Aclass``: a trajectory result, layout version 1.1, stored transposed.
ACLASS_ROWS = ("Atrajectory", "1.1", "", "binTrans")

_TIME, _PARAMETERS, _SERIES = 0, 1, 2  # dataInfo row 1: which matrix holds the variable
_UNDEFINED_OUTSIDE, _HOLD_OUTSIDE = -1, 0  # dataInfo row 4: extrapolation outside the time range


def _char_columns(texts):
    """A MAT v4 character matrix with one text per column, padded with blanks (UTF-8 bytes)."""
    encoded = [text.encode("utf-8") for text in texts]
    width = max(1, max(len(text) for text in encoded))
    rows = np.frombuffer(b"".join(text.ljust(width) for text in encoded), dtype="S1").reshape(len(texts), width)
    return np.ascontiguousarray(rows.T)


def _description(text, unit):
    """``text [unit]``: where Dymola and OpenModelica read a variable's unit; ``text`` alone without one."""
    return f"{text} [{unit}]".strip() if unit else text


def write_mat(path, columns, data, units=None, descriptions=None, parameters=None):
    """Write recorded rows as a MAT v4 trajectory result (module doc), atomically.

    Parameters
    ----------
    path : str or pathlib.Path
    columns : list of str
        ``"time"`` then ``component.variable`` names, as in the CSV.
    data : numpy.ndarray
        Shape ``(rows, len(columns))``, rows >= 1; time [s] in column 0.
    units : dict, optional
        Name (column or parameter) -> unit (``""`` or missing: none).
    descriptions : dict, optional
        Name -> description text (missing: none).
    parameters : dict, optional
        ``component.variable`` -> value (a number or bool), constant over the run.

    Raises
    ------
    ValueError
        No rows, or the first column is not time.
    """
    import scipy.io  # here, not at the top: the command line starts without it

    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 2 or data.shape[0] == 0 or data.shape[1] != len(columns):
        raise ValueError(f"expected at least one row of {len(columns)} values; got the shape {data.shape}")
    if columns[0] != "time":
        raise ValueError(f"the first column must be time; got {columns[0]!r}")
    units, descriptions, parameters = units or {}, descriptions or {}, parameters or {}
    names = list(columns) + list(parameters)
    info = [(_TIME, 1, 0, _UNDEFINED_OUTSIDE)]
    info += [(_SERIES, k, 0, _HOLD_OUTSIDE) for k in range(2, len(columns) + 1)]
    info += [(_PARAMETERS, k, 0, _HOLD_OUTSIDE) for k in range(2, len(parameters) + 2)]
    span = (data[0, 0], data[-1, 0])
    constants = np.array([span] + [(float(value), float(value)) for value in parameters.values()], dtype=np.float64)
    matrices = {  # savemat writes them in this order, the one the tools' readers expect
        "Aclass": _char_columns(ACLASS_ROWS).T.copy(),  # 4 rows of 11: the one matrix stored as rows
        "name": _char_columns(names),
        "description": _char_columns([_description(descriptions.get(n, ""), units.get(n, "")) for n in names]),
        "dataInfo": np.array(info, dtype=np.int32).T.copy(),
        "data_1": constants,
        "data_2": np.ascontiguousarray(data.T),
    }
    with atomic_write(Path(path), binary=True) as handle:
        scipy.io.savemat(handle, matrices, format="4")


def _texts(matrix, transposed):
    """The texts of a character matrix read by scipy (``chars_as_strings=False``), trailing blanks removed."""
    matrix = np.asarray(matrix)
    rows = matrix.T if transposed else matrix
    return ["".join(row).encode("latin-1").decode("utf-8").rstrip(" \0") for row in rows]


def read_mat(path):
    """Read a MAT v4 trajectory result the way Dymola and OpenModelica do.

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    dict
        ``"aclass"``: the rows of ``Aclass``; ``"series"``: name -> values
        (time included) of ``data_2``; ``"parameters"``: name -> value of
        ``data_1``; ``"units"`` and ``"descriptions"``: name -> text (the
        unit taken from the description's trailing ``[unit]``).
    """
    import scipy.io

    mat = scipy.io.loadmat(path, chars_as_strings=False, appendmat=False)
    aclass = _texts(mat["Aclass"], transposed=False)
    transposed = aclass[3] == "binTrans"
    names = _texts(mat["name"], transposed)
    texts = _texts(mat["description"], transposed)
    info = mat["dataInfo"] if transposed else mat["dataInfo"].T
    blocks = {k: (mat[f"data_{k}"] if transposed else mat[f"data_{k}"].T) for k in (1, 2)}
    series, constants, units, descriptions = {}, {}, {}, {}
    for index, name in enumerate(names):
        block, row = int(info[0, index]), int(info[1, index])
        block = 2 if block == _TIME else block  # time is the first row of data_2
        values = blocks[block][abs(row) - 1]
        values = values if row > 0 else -values  # a negative row: the negated values (an alias)
        if block == _PARAMETERS:
            constants[name] = float(values[0])
        else:
            series[name] = values
        text, _, unit = texts[index].rstrip("]").rpartition("[") if texts[index].endswith("]") else (
            texts[index], "", "")
        descriptions[name], units[name] = text.strip(), unit.split("|")[0]
    return {"aclass": aclass, "series": series, "parameters": constants, "units": units,
            "descriptions": descriptions}
