"""Reading a controller parameter file: the TOML file that ``servo-cosim identify``
and ``servo-cosim design`` write, whose ``[controller]`` table holds controller
parameters by FMI variable name.

Standard library only: the FMU build reads these files too.
"""
from pathlib import Path
import tomllib

from .parameters import MAX_RULES

__all__ = ["CONTROLLER_TABLE", "read_parameter_file", "load_parameter_file"]

#: Name of the table that holds the controller parameters.
CONTROLLER_TABLE = "controller"


def read_parameter_file(path):
    """The whole parameter file as a dict of tables (see :func:`write_parameter_file`).

    Raises
    ------
    ValueError
        The file is unreadable, not TOML, or has no ``[controller]`` table.
    """
    path = Path(path)
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise ValueError(f"{path}: cannot read the parameter file: {error.strerror}") from None
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{path}: TOML syntax error: {error}") from None
    if not isinstance(document.get(CONTROLLER_TABLE), dict):
        raise ValueError(f"{path}: no [{CONTROLLER_TABLE}] table; a parameter file written by "
                         f"`servo-cosim identify` or `servo-cosim design` has one")
    return document


def load_parameter_file(path):
    """The controller parameters of a parameter file, by FMI variable name.

    Arrays are expanded to their elements: ``rule_alpha = [a, b]`` gives
    ``{"rule_alpha[1]": a, "rule_alpha[2]": b}`` (elements beyond the list
    keep the FMU's values; with ``n_rules`` set they are unused).

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    dict
        ``{FMI name: float or int}``, ready for a scenario component's parameters.

    Raises
    ------
    ValueError
        Unreadable file, no ``[controller]`` table, a value that is not a
        number (or a list of numbers), or a list longer than 15 entries.
    """
    table = read_parameter_file(path)[CONTROLLER_TABLE]
    values = {}
    for key, value in table.items():
        items = value if isinstance(value, list) else [value]
        for x in items:
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise ValueError(f"{path}: [{CONTROLLER_TABLE}] {key} = {value!r}: expected a number "
                                 f"or a list of numbers")
        if isinstance(value, list):
            if len(value) > MAX_RULES:
                raise ValueError(f"{path}: [{CONTROLLER_TABLE}] {key} has {len(value)} entries; at most {MAX_RULES}")
            for i, x in enumerate(value):
                values[f"{key}[{i + 1}]"] = x
        else:
            values[key] = value
    return values
