"""Scenario tests: run a scenario's checked run and compare it with a reference CSV.

The code behind ``servo-cosim check``, :func:`servo_cosim.scenarios.api.check` (the way
to check a scenario from Python, docs/api.md) and the bundled reference
results. :func:`simulate` runs the run named by the scenario's ``[check]``
table (default its principal run) over the check window (``[check]``
``stop`` and ``decimation``); :func:`compare` compares every recorded
variable with the reference, ``|run - reference| <= atol + rtol |reference|``
with the tolerances of ``[check]`` (per variable in ``[check.tolerances]``);
:func:`write_reference` writes the reference (atomically).
"""
from dataclasses import dataclass, field
from pathlib import Path
import warnings

import numpy as np

from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.engine.master import simulate as simulate_run
from servo_cosim.scenarios.output.results import read_csv, write_csv
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.scenarios.language.settings import apply_settings
from servo_cosim.scenarios.workflows.run_files import recorded_units

__all__ = ["Trajectory", "Mismatch", "Comparison", "simulate", "compare", "reference_path", "read_reference",
           "write_reference"]


@dataclass
class Trajectory:
    """The recorded rows of one run.

    Attributes
    ----------
    scenario : servo_cosim.scenarios.language.scenario.Scenario
    run : str
    columns : list of str
        ``"time"`` then ``component.variable``.
    data : numpy.ndarray
        Shape ``(rows, len(columns))``; time in s, each variable in its unit.
    status, message : str
        The run's status (``"ok"``, ``"failed"``, ``"diverged"``) and why.
    units : dict
        Column -> its unit as the FMU declares it (``"s"`` for time, ``""`` for none).
    """

    scenario: object
    run: str
    columns: list
    data: np.ndarray
    status: str = "ok"
    message: str = ""
    units: dict = field(default_factory=dict)

    def __getitem__(self, name):
        """The column ``name`` (``"time"`` or ``"component.variable"``) as a numpy array."""
        if name not in self.columns:
            raise KeyError(f"{name!r} is not recorded; recorded: {', '.join(self.columns)}")
        return self.data[:, self.columns.index(name)]

    @property
    def time(self):
        """Time of each row [s]."""
        return self["time"]


@dataclass
class Mismatch:
    """A variable outside its band: first time outside, largest deviation and where."""

    variable: str
    first_time: float
    max_deviation: float
    max_time: float
    rtol: float
    atol: float
    note: str = ""

    def line(self):
        """One line for the terminal."""
        if self.note:
            return f"{self.variable}: {self.note}"
        return (f"{self.variable}: outside the band (rtol {self.rtol:g}, atol {self.atol:g}) from t = "
                f"{self.first_time:.6g} s; largest deviation {self.max_deviation:.3e} at t = {self.max_time:.6g} s")


@dataclass
class Comparison:
    """The result of :func:`compare`; true when every variable is inside its band."""

    reference: Path
    mismatches: list = field(default_factory=list)
    compared: list = field(default_factory=list)  # the variables compared

    @property
    def ok(self):
        return not self.mismatches

    def __bool__(self):
        return self.ok

    def report(self):
        """One line per failing variable (empty when ok)."""
        return "\n".join(m.line() for m in self.mismatches)


def reference_path(scenario):
    """The reference CSV of a scenario: ``[check] reference``, else ``<name>_ref.csv`` beside the file."""
    if scenario.check.reference is not None:
        return Path(scenario.check.reference)
    return Path(scenario.path).parent / f"{scenario.name}_ref.csv"


def read_reference(path, key="check.reference", name="NAME"):
    """The ``(columns, data)`` of a reference CSV, checked: a ``time`` column first, one number per column and row.

    Parameters
    ----------
    path : str or pathlib.Path
    key : str
        Where the file was named (``"check.reference"``, ``"--reference"``), for the message.
    name : str
        The scenario, for the command in the message.

    Raises
    ------
    FileNotFoundError
        No such file.
    servo_cosim.scenarios.language.errors.ScenarioError
        The file is no CSV that :func:`~servo_cosim.scenarios.output.results.write_csv` writes (the fix:
        write it again with ``--update``).
    """
    def bad(why):
        return ScenarioError(None, key, f"{path} is not a reference CSV: {why}; write it again with "
                                        f"`servo-cosim check {name} --update` (or restore it)")
    try:
        with warnings.catch_warnings():  # numpy warns of a file without rows: said below
            warnings.simplefilter("ignore")
            columns, data = read_csv(path)
    except UnicodeDecodeError:
        raise bad("it is not text") from None
    except ValueError as error:  # numpy: a cell that is no number, rows of different lengths
        raise bad(str(error).splitlines()[0].split(";")[0].rstrip(".")) from None
    if not columns or columns[0] != "time":
        raise bad(f"its header must begin with 'time', not {columns[0] if columns else ''!r}")
    if len(set(columns)) != len(columns):
        raise bad("a column name is there twice")
    if data.size == 0:
        raise bad("it has no row of values")
    if data.shape[1] != len(columns):
        raise bad(f"its header names {len(columns)} columns, its rows hold {data.shape[1]} values")
    return columns, data


def simulate(source, *, settings=None, run=None, stop=None, fmu_dir=None, build=True, native=False):
    """Run the checked run of a scenario over its check window and return its recorded rows.

    Parameters
    ----------
    source : str or pathlib.Path
        A bundled name or a scenario file.
    settings : list of str, optional
        ``"component.variable=value"`` texts, as ``--set`` (e.g.
        ``["plant.Fc_pos=0.2"]``), checked against the FMU like the file's values.
    run : str, optional
        Default ``[check] run`` (the principal run).
    stop : float, optional
        Stop time [s]; default ``[check] stop``, else the experiment's.
    fmu_dir : str or pathlib.Path, optional
        Folder of the servo-cosim FMUs (default ``dist/``, built when stale).
    native : bool
        Every servo-cosim FMU in its native build (``<fmu_dir>/native``).

    Returns
    -------
    Trajectory
        Also when the run failed (``status`` says so; the rows up to the failure).
    """
    scenario = load(source)
    scenario = apply_settings(load(source, stop=stop if stop is not None else scenario.check.stop, native=native),
                              settings)
    run = run or scenario.check.run
    if scenario.check.decimation is not None:
        scenario.decimation = scenario.check.decimation
    try:
        chosen = scenario.run(run)
    except KeyError:
        raise ScenarioError(scenario.path, "run", f"no run named '{run}'; runs: "
                                                  f"{', '.join(r.name for r in scenario.runs)}") from None
    scenario.runs = [chosen]
    scenario.principal_run = run
    system = load_system(scenario, fmu_dir=fmu_dir, build=build)
    result = simulate_run(system, run)
    units = recorded_units(system)
    return Trajectory(scenario, run, list(result.columns), result.data, result.status, result.message,
                      {column: units.get(column, "") for column in result.columns})


def compare(trajectory, reference=None, *, rtol=None, atol=None):
    """Compare every recorded variable of a trajectory with a reference CSV.

    Parameters
    ----------
    trajectory : Trajectory
    reference : str or pathlib.Path, optional
        Default :func:`reference_path` of the trajectory's scenario.
    rtol, atol : float, optional
        Override every variable's tolerance (default the ``[check]`` table's);
        time is always compared to 12 significant digits (what reference
        CSVs written before the CSVs carried every digit hold).

    Returns
    -------
    Comparison
        A mismatch per variable outside ``atol + rtol |reference|`` (NaN
        matches NaN only), and one for a variable or row count that differs.

    Raises
    ------
    FileNotFoundError
        No reference file (``servo-cosim check --update`` writes it).
    servo_cosim.scenarios.language.errors.ScenarioError
        The reference file is malformed (:func:`read_reference`).
    """
    spec = trajectory.scenario.check
    path = Path(reference) if reference is not None else reference_path(trajectory.scenario)
    columns, data = read_reference(path, name=trajectory.scenario.name)
    comparison = Comparison(path)
    if trajectory.status != "ok":
        comparison.mismatches.append(Mismatch("run", np.nan, np.nan, np.nan, 0, 0,
                                              note=f"the run is {trajectory.status}: {trajectory.message}"))
    missing = [c for c in columns if c not in trajectory.columns]
    extra = [c for c in trajectory.columns if c not in columns]
    for name in missing:
        comparison.mismatches.append(Mismatch(name, np.nan, np.nan, np.nan, 0, 0,
                                              note=f"in the reference {path} but not recorded by the run"))
    for name in extra:
        comparison.mismatches.append(Mismatch(name, np.nan, np.nan, np.nan, 0, 0,
                                              note=f"recorded by the run but not in the reference {path}"))
    rows = min(len(data), len(trajectory.data))
    if len(data) != len(trajectory.data):
        comparison.mismatches.append(Mismatch("time", np.nan, np.nan, np.nan, 0, 0, note=(
            f"the run has {len(trajectory.data)} rows, the reference {len(data)} (a different window or "
            f"decimation); the first {rows} are compared")))
    time = data[:rows, 0]
    for index, name in enumerate(columns):
        if name in missing:
            continue
        # time: to 12 significant digits, so that a reference written with 12 digits (before the CSVs held
        # every digit, servo_cosim.scenarios.output.results.csv_rows) still matches
        run_rtol, run_atol = spec.tolerance(name) if name != "time" else (1e-11, 1e-12)
        if name != "time":
            run_rtol = run_rtol if rtol is None else rtol
            run_atol = run_atol if atol is None else atol
        expected, actual = data[:rows, index], trajectory[name][:rows]
        deviation = np.abs(actual - expected)
        both_nan = np.isnan(expected) & np.isnan(actual)
        deviation = np.where(both_nan, 0.0, np.where(np.isnan(deviation), np.inf, deviation))
        outside = deviation > run_atol + run_rtol * np.abs(np.nan_to_num(expected))
        comparison.compared.append(name)
        if outside.any():
            worst = int(np.argmax(deviation))
            comparison.mismatches.append(Mismatch(name, float(time[np.argmax(outside)]), float(deviation[worst]),
                                                  float(time[worst]), run_rtol, run_atol))
    return comparison


def write_reference(trajectory, path=None):
    """Write a trajectory as the reference CSV (atomically: a file at its name is always whole).

    Returns
    -------
    pathlib.Path
    """
    path = Path(path) if path is not None else reference_path(trajectory.scenario)
    if trajectory.status != "ok":
        raise ScenarioError(trajectory.scenario.path, "check", f"run '{trajectory.run}' is {trajectory.status}; "
                                                               f"no reference written: {trajectory.message}")
    write_csv(path, trajectory.columns, trajectory.data)
    return path
