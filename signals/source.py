"""The table player: a table's columns, and their time derivatives, as outputs over time.

:class:`TableSource` plays one :class:`~servo_cosim.signals.table.Table`. It keeps the time
like the other sources (the start time plus the communication steps, summed with a carry)
and after ``step(h)`` its outputs belong to the new time. Every column ``c`` of the table
gives three outputs: ``c`` (the interpolated value), ``c_der`` and ``c_der2`` (its first and
second time derivatives under the chosen interpolation). At a row's time (within
:data:`~servo_cosim.signals.table.TIME_TOLERANCE`) the value is the row's value exactly,
whatever the interpolation. Before the first row and after the last one the
``extrapolation`` parameter decides: hold the end row, continue the end slope, or refuse.
A table of one row is a constant.

A table is bound to the class (:meth:`TableSource.playing`), because the outputs, and so
the FMU's variables, are the table's columns.

Standard library only: this module runs inside the TableSource FMU.
"""
from bisect import bisect_right
from dataclasses import dataclass, field, fields
import math

from ..common.declarations import meta, range_problem
from .interpolation import METHODS
from .table import DERIVATIVE_SUFFIXES, TIME_TOLERANCE, UNITS, parse_table

__all__ = ["EXTRAPOLATIONS", "TableParameters", "TableSource", "table_of"]

#: ``extrapolation`` parameter value -> what happens before the first and after the last row.
EXTRAPOLATIONS = {
    1: "hold: the end row's values, derivatives 0",
    2: "extrapolate: continue the end row's value along its slope (the interpolation's end tangent)",
    3: "error: a time outside the table is refused (the step fails)",
}

#: [s] The largest communication step accepted, as for the other sources.
MAX_COMMUNICATION_STEP = 1.0


@dataclass
class TableParameters:
    """Parameters of :class:`TableSource` (field order = FMU variable order)."""

    interpolation: int = field(default=2, metadata=meta(
        "1", "Between rows: " + ", ".join(f"{k} {name}" for k, (name, _) in METHODS.items())
        + " (monotone cubic, Fritsch-Carlson)",
        low=min(METHODS), high=max(METHODS),
        rule=", ".join(f"{k} ({name})" for k, (name, _) in METHODS.items())))
    extrapolation: int = field(default=1, metadata=meta(
        "1", "Before the first and after the last row: 1 hold the end row, 2 extrapolate along the "
        "end slope, 3 error",
        low=min(EXTRAPOLATIONS), high=max(EXTRAPOLATIONS), rule="1 (hold), 2 (extrapolate), 3 (error)"))

    def validate(self):
        """Check every parameter.

        Raises
        ------
        ValueError
            Naming the first offending parameter, its value and the allowed range.
        """
        for f in fields(self):
            value = getattr(self, f.name)
            is_integer = (not isinstance(value, bool) and isinstance(value, (int, float))
                          and math.isfinite(value) and value == int(value))
            allowed = "an integer" if not is_integer else range_problem(f, value)
            if allowed:
                raise ValueError(f"TableParameters: {f.name} = {value!r} is invalid; allowed: {allowed}")


class TableSource:
    """Plays a table's columns as outputs, interpolated, with their first two derivatives.

    Parameters
    ----------
    parameters : TableParameters, optional
        Read on :meth:`reset`.

    Attributes
    ----------
    time : float
        Current time [s]; the outputs belong to it.
    <column>, <column>_der, <column>_der2 : float
        Per column of the table: the value [its unit] and its derivatives [unit/s, unit/s2].
    """

    MAX_COMMUNICATION_STEP = MAX_COMMUNICATION_STEP
    INPUTS = ()
    OUTPUTS = ()  # the bound table's: see playing()
    TABLE = None

    def __init__(self, parameters=None):
        if self.TABLE is None:
            raise TypeError("TableSource plays a table: use TableSource.playing(table)")
        self.parameters = parameters if parameters is not None else TableParameters()
        self.time = 0.0
        self._carry = 0.0
        self._methods = None
        for name, *_ in self.OUTPUTS:
            setattr(self, name, 0.0)

    @classmethod
    def playing(cls, table):
        """The player class of ``table``: ``OUTPUTS`` its columns and their derivatives.

        Parameters
        ----------
        table : servo_cosim.signals.table.Table

        Returns
        -------
        type
            A subclass of :class:`TableSource` with ``TABLE`` and ``OUTPUTS`` set.
        """
        outputs = []
        for name in table.columns:
            unit = table.units[name]
            first, second = UNITS[unit]
            outputs += [(name, unit, f"Column {name} of the table, interpolated"),
                        (name + DERIVATIVE_SUFFIXES[0], first, f"First time derivative of {name}"),
                        (name + DERIVATIVE_SUFFIXES[1], second, f"Second time derivative of {name}")]
        return type(cls.__name__, (cls,), {"TABLE": table, "OUTPUTS": tuple(outputs), "__doc__": cls.__doc__,
                                           "__module__": cls.__module__, "__qualname__": cls.__qualname__})

    @staticmethod
    def reserved_names():
        """Names a column may not have: the player's own attributes."""
        return {"time", "parameters"} | {name for name in dir(TableSource) if not name.startswith("__")}

    def reset(self, start_time=0.0):
        """Validate the parameters, set the time and the outputs at ``start_time`` [s].

        Raises
        ------
        ValueError
            If a parameter or ``start_time`` is invalid, or ``start_time`` lies outside the
            table with ``extrapolation = 3``.
        """
        start_time = float(start_time)
        if not math.isfinite(start_time):
            raise ValueError(f"TableSource: start_time = {start_time!r} is invalid; allowed: finite")
        p = self.parameters
        p.validate()
        table = self.TABLE
        # one row is a constant, whatever the interpolation
        method = METHODS[int(p.interpolation)][1] if len(table) > 1 else METHODS[1][1]
        self._extrapolation = int(p.extrapolation)
        self._methods = [method(table.times, table.values[name]) for name in table.columns]
        self._write(self._outputs(start_time))
        self.time = start_time
        self._carry = 0.0

    def step(self, h):
        """Advance time by ``h`` [s]; the outputs then belong to the new time.

        Raises
        ------
        ValueError
            If ``h`` is out of range, or the new time lies outside the table with
            ``extrapolation = 3``; then the state is as before the call.
        """
        if not 0.0 < h <= MAX_COMMUNICATION_STEP:
            raise ValueError(f"h = {h!r} is out of range: the communication step must be > 0 and "
                             f"<= {MAX_COMMUNICATION_STEP} s")
        y = h - self._carry  # Kahan summation, as the trajectory source sums its time
        t = self.time + y
        outputs = self._outputs(t)
        self._carry = (t - self.time) - y
        self.time = t
        self._write(outputs)

    def evaluate(self, t):
        """``{output name: value}`` at time ``t`` [s], without changing the state (after :meth:`reset`)."""
        return dict(zip((name for name, *_ in self.OUTPUTS), self._outputs(t)))

    def _outputs(self, t):
        """The outputs at ``t`` in ``OUTPUTS`` order (value, first, second derivative per column)."""
        times = self.TABLE.times
        k = bisect_right(times, t + TIME_TOLERANCE) - 1  # the last row at or before t
        outside = k < 0 or (k == len(times) - 1 and t > times[k] + TIME_TOLERANCE)
        if outside:
            return self._extrapolated(t, k < 0)
        if t - times[k] <= TIME_TOLERANCE:
            t = times[k]  # a row's time: its values exactly
        outputs = []
        for method in self._methods:
            outputs += method.at(k, t)
        return outputs

    def _extrapolated(self, t, before):
        times = self.TABLE.times
        k = 0 if before else len(times) - 1
        if self._extrapolation == 3:
            raise ValueError(f"TableSource: t = {t!r} s lies {'before' if before else 'after'} the table "
                             f"({times[0]!r} .. {times[-1]!r} s) and extrapolation = 3 (error); extend the "
                             f"table or choose extrapolation = 1 (hold) or 2")
        outputs = []
        for method in self._methods:
            value = method.values[k]
            slope = method.end_slope(not before) if self._extrapolation == 2 else 0.0
            outputs += (value + (t - times[k]) * slope if slope else value, slope, 0.0)
        return outputs

    def _write(self, outputs):
        for (name, *_), value in zip(self.OUTPUTS, outputs):
            setattr(self, name, value)

    def get_state(self):
        """Time and its summation carry as a dict of named JSON values (the outputs follow from them)."""
        return {"state_of": "TableSource", "version": 1, "time": self.time, "carry": self._carry}

    def set_state(self, state):
        """Restore a state from :meth:`get_state` (parameters are taken as they are now).

        Raises
        ------
        ValueError
            If ``state`` is not a TableSource state of this version, or its time lies outside
            the table with ``extrapolation = 3``; then nothing has changed.
        """
        expected = {"state_of": "TableSource", "version": 1}
        if not isinstance(state, dict) or set(state) != set(expected) | {"time", "carry"} \
                or any(state[key] != value for key, value in expected.items()):
            raise ValueError(f"not a TableSource state of version 1: {state!r}"[:200])
        numbers = [state["time"], state["carry"]]
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in numbers):
            raise ValueError(f"TableSource state: time and carry must be finite numbers, got {numbers!r}")
        if self._methods is None:
            self.reset(float(state["time"]))
        self._write(self._outputs(float(state["time"])))
        self.time, self._carry = float(state["time"]), float(state["carry"])


def table_of(text):
    """The :class:`~servo_cosim.signals.table.Table` of a table file's text, for :meth:`TableSource.playing`.

    :func:`~servo_cosim.signals.table.parse_table` with the player's own attribute names
    reserved; raises its :class:`~servo_cosim.signals.table.TableError`.
    """
    return parse_table(text, TableSource.reserved_names())
