"""Compare two result folders of the same scenario, run by run and variable by variable.

The code behind ``servo-cosim compare A B``. Every run with a CSV in both
folders is compared on every variable both record: the largest difference
``|b - a|`` and the time of its first occurrence; a variable is equal when
``|b - a| <= atol + rtol |a|`` at every row (NaN equals NaN only). The
defaults, ``rtol = atol = 0``, ask for the same doubles: the CSVs hold every
digit (:func:`servo_cosim.scenarios.output.results.csv_rows`), so two runs
that agree bit for bit compare equal and any other pair does not. A run or a
variable only one folder has, or a different time grid, is a difference too.
"""
from dataclasses import dataclass, field

import numpy as np

from servo_cosim.scenarios.language.errors import ScenarioError

__all__ = ["Difference", "FolderComparison", "compare_folders"]


@dataclass
class Difference:
    """The largest difference of one variable of one run between the folders.

    Attributes
    ----------
    run, variable : str
    unit : str
        ``""`` for none.
    largest : float
        max ``|b - a|`` over the rows, in the variable's unit (inf: NaN in one folder only).
    time : float
        [s] of the first row where it occurs (NaN when the variable never differs).
    equal : bool
        Inside ``atol + rtol |a|`` at every row.
    note : str
        Why it could not be compared value by value (a missing run, variable or row), else ``""``.
    """

    run: str
    variable: str
    unit: str
    largest: float
    time: float
    equal: bool
    note: str = ""

    def line(self):
        """One line for the terminal."""
        if self.note:
            return f"run {self.run}: {self.variable}: {self.note}"
        unit = f" {self.unit}" if self.unit and self.unit != "1" else ""
        where = f" at t = {self.time:.6g} s" if np.isfinite(self.time) else ""
        return f"run {self.run}: {self.variable}: largest difference {self.largest:.3e}{unit}{where}"


@dataclass
class FolderComparison:
    """What :func:`compare_folders` found; true when every variable of every run is equal."""

    a: object
    b: object
    rtol: float
    atol: float
    differences: list = field(default_factory=list)  # one Difference per run and variable
    runs: list = field(default_factory=list)  # the runs compared value by value

    @property
    def mismatches(self):
        """The differences outside the tolerances."""
        return [d for d in self.differences if not d.equal]

    @property
    def ok(self):
        return not self.mismatches

    def __bool__(self):
        return self.ok


def _compare_columns(run, name, unit, time, a, b, rtol, atol):
    """The :class:`Difference` of one column, values ``a`` and ``b`` on the same rows."""
    deviation = np.abs(b - a)
    both_nan = np.isnan(a) & np.isnan(b)
    deviation = np.where(both_nan, 0.0, np.where(np.isnan(deviation), np.inf, deviation))
    outside = deviation > atol + rtol * np.abs(np.nan_to_num(a))
    largest = float(deviation.max()) if deviation.size else 0.0
    at = float(time[int(np.argmax(deviation))]) if largest > 0.0 else float("nan")
    return Difference(run, name, unit, largest, at, not outside.any())


def compare_folders(a, b, rtol=0.0, atol=0.0, runs=None):
    """Compare the runs of two result folders (module doc).

    Parameters
    ----------
    a, b : servo_cosim.scenarios.output.result_folder.ResultFolder
    rtol, atol : float
        Tolerances, relative to ``|a|`` and absolute (in each variable's unit); default exact.
    runs : list of str, optional
        Compare only these runs (each must have a CSV in both folders); default every run of either.

    Returns
    -------
    FolderComparison

    Raises
    ------
    servo_cosim.scenarios.language.errors.ScenarioError
        The folders hold different scenarios, or a run asked for is not in both.
    """
    if a.scenario != b.scenario:
        raise ScenarioError(None, "B", f"{b.path} holds the scenario '{b.scenario}', {a.path} holds "
                                       f"'{a.scenario}'; compare two result folders of the same scenario")
    names = a.check_runs(runs, "--runs") if runs is not None else list(dict.fromkeys(a.runs + b.runs))
    if runs is not None:
        b.check_runs(runs, "--runs")
    comparison = FolderComparison(a, b, rtol, atol)
    units = {**b.units, **a.units}
    for run in names:
        if run not in a.runs or run not in b.runs:
            missing = a if run not in a.runs else b
            comparison.differences.append(Difference(run, "run", "", np.inf, np.nan, False,
                                                     note=f"no CSV in {missing.path}"))
            continue
        columns_a, data_a = a.read(run)
        columns_b, data_b = b.read(run)
        for name in [c for c in columns_a if c not in columns_b] + [c for c in columns_b if c not in columns_a]:
            where = b if name not in columns_b else a
            comparison.differences.append(Difference(run, name, units.get(name, ""), np.inf, np.nan, False,
                                                     note=f"not recorded in {where.path}"))
        if len(data_a) != len(data_b):
            comparison.differences.append(Difference(run, "time", "s", np.inf, np.nan, False, note=(
                f"{a.path} has {len(data_a)} rows, {b.path} {len(data_b)} (another stop time, step or "
                f"decimation)")))
            continue
        comparison.runs.append(run)
        time = data_a[:, 0]
        for index, name in enumerate(columns_a):
            if name in columns_b:
                column_b = data_b[:, columns_b.index(name)]
                exact = (0.0, 0.0) if name == "time" else (rtol, atol)  # the same time grid, or the rows differ
                comparison.differences.append(_compare_columns(run, name, units.get(name, ""), time,
                                                               data_a[:, index], column_b, *exact))
    return comparison
