"""Metadata of a core's parameter fields and the range check ``validate()`` applies.

A parameters dataclass declares every field with ``metadata=meta(...)``: its SI unit
(FMI notation), a one-line description, for list fields the fixed number of FMU
variables ``name[1]..name[size]``, and the allowed range. The FMU build writes the
range as ``min`` and ``max`` into ``modelDescription.xml`` and ``validate()``
enforces it with :func:`range_problem`: one source for a range.

Standard library only: this module runs inside the FMUs.
"""

__all__ = ["meta", "range_problem"]


def meta(unit, description, size=None, *, low=None, high=None, low_open=False, rule=None):
    """Field metadata: SI unit, one-line description, array size and the allowed range.

    Parameters
    ----------
    unit : str
        SI unit in FMI notation (``"N.m"``, ``"rad/s"``, ``"1"`` for none).
    description : str
        One line, as the FMU's variable description.
    size : int, optional
        Number of FMU variables of a list field.
    low, high : float or int, optional
        Inclusive bounds (``low_open``: ``low`` itself is excluded).
    rule : str, optional
        The allowed range in words for the error message (default: from the bounds).

    Returns
    -------
    dict
        ``{"unit", "description"}`` and, when given, ``"size"``, ``"min"``, ``"max"``,
        ``"min_open"``, ``"rule"``.
    """
    metadata = {"unit": unit, "description": description}
    if size is not None:
        metadata["size"] = size
    if low is not None:
        metadata["min"] = low
    if high is not None:
        metadata["max"] = high
    if low_open:
        metadata["min_open"] = True
    if rule is not None:
        metadata["rule"] = rule
    return metadata


def range_problem(f, value):
    """The allowed range of dataclass field ``f`` in words when ``value`` is outside it, else None."""
    low, high, low_open = f.metadata.get("min"), f.metadata.get("max"), f.metadata.get("min_open", False)
    if (low is None or (value > low if low_open else value >= low)) and (high is None or value <= high):
        return None
    if "rule" in f.metadata:
        return f.metadata["rule"]
    if high is None:
        return f"{'>' if low_open else '>='} {low:g}"
    if low is None:
        return f"<= {high:g}"
    if isinstance(low, int) and isinstance(high, int):
        return f"{low}..{high}"
    return f"in [{low:g}, {high:g}]"
