"""Writing a parameter file (``docs/scenarios.md#parameter-files``); reading it is :mod:`servo_cosim.controller.parameter_file`.

A parameter file is TOML: a comment header, then one table per block
(``[controller]`` ...), each value followed by a comment with its unit and
where it comes from. ``servo-cosim identify`` and ``servo-cosim design``
write it; a scenario reads it with ``parameters_file``.
"""
import math
from pathlib import Path
import tomllib

from servo_cosim.scenarios.output.results import atomic_write


def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in value) + "]"
    raise TypeError(f"cannot write {value!r} to TOML")


#: Comments written after the controller parameters (units and where they come from).
CONTROLLER_COMMENTS = {
    "J": "kg.m2, known inertia (not identified)",
    "K": "N.m.s/rad, tracking gain (design choice, paper Appendix A)",
    "lambda": "1/s, error filter corner (design choice, paper Appendix A)",
    "sigma0": "N.m/rad, presliding stiffness (Dahl curve)",
    "d0": "N.m.s/rad, viscous slope",
    "n_rules": "number of fuzzy rules",
    "rule_velocity": "rad/s, rule velocities v_i",
    "rule_alpha": "1/s, alpha_i = -sigma0 |v_i| / g(v_i)",
    "rule_gain": "1, observer injection gains L_i, chosen by servo-cosim design",
    "sigma1": "N.m.s/rad, not identifiable here: sqrt(sigma0 J), presliding damping ratio 0.5",
    "sigma2": "N.m.s/rad, = d0",
    "Fc_pos": "N.m, Stribeck fit (modes 4, 5)",
    "Fs_pos": "N.m",
    "Fc_neg": "N.m (magnitude)",
    "Fs_neg": "N.m (magnitude)",
    "vs": "rad/s",
    "stribeck_exponent": "1 (delta)",
}


def write_parameter_file(path, header, tables, comments=None):
    """Write a parameter file: comment lines, then TOML tables.

    Parameters
    ----------
    path : str or pathlib.Path
    header : list of str
        Comment lines at the top (without ``#``).
    tables : dict
        ``{table name: {key: value}}``; values are numbers, strings, booleans
        or lists of them. The ``controller`` table holds FuzzyFrictionController
        parameters by FMI name (arrays as lists of ``n_rules`` entries).
    comments : dict, optional
        ``{table name: {key: comment}}`` written after the values.
    """
    comments = comments or {}
    lines = [f"# {line}".rstrip() for line in header]
    for name, table in tables.items():
        lines += ["", f"[{name}]"]
        notes = comments.get(name, {})
        for key, value in table.items():
            line = f"{key} = {_toml_value(value)}"
            if key in notes:
                line += f"  # {notes[key]}"
            lines.append(line)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)  # never write a file the loaders cannot read
    with atomic_write(path) as handle:
        handle.write(text)
