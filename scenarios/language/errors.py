"""The error of a scenario that cannot run as written, and the helpers its messages use.

:class:`ScenarioError` is one line that names the file, the dotted key and
the fix; :func:`closest` suggests the nearest known name for a misspelt one;
:func:`kind_of` names a TOML value's type as a user would.
"""
import difflib

__all__ = ["ScenarioError", "closest", "kind_of"]


class ScenarioError(Exception):
    """A scenario that cannot run as written: one line naming the file, the key and the fix.

    Parameters
    ----------
    path : str or pathlib.Path or None
        The scenario file.
    key : str or None
        Dotted key of the offending value, e.g. ``"experiment.step"`` or
        ``"connections[3].to"``.
    message : str
        What is wrong and the expected form.
    """

    def __init__(self, path, key, message):
        self.path = None if path is None else str(path)
        self.key = key
        self.message = message
        parts = [p for p in (self.path, key) if p]
        super().__init__(": ".join(parts + [message]))


def closest(word, choices):
    """`` (did you mean 'x'?)`` for the closest of ``choices``, or ``""``."""
    choices = list(choices)
    match = difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    if not match and len(word) >= 3:  # an abbreviation such as "gauss" for "gauss-seidel"
        match = [c for c in choices if c.lower().startswith(word.lower())][:1]
    return f" (did you mean '{match[0]}'?)" if match else ""


def kind_of(value):
    """Name of a TOML value's type, as a user would say it."""
    return {bool: "a boolean", int: "an integer", float: "a number with a decimal point", str: "a string",
            list: "an array", dict: "a table"}.get(type(value), type(value).__name__)
