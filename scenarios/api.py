"""The Python API of servo-cosim: run a scenario, check it against its reference, run a study, build the FMUs.

Four functions, each the Python form of a ``servo-cosim`` command
(docs/api.md has examples)::

    from servo_cosim.scenarios.api import build, check, run, sweep

    result = run("paper", runs=["pd_only", "fuzzy_observer"], stop_time=5.0)
    result["fuzzy_observer"].metrics["rms_error"]          # [rad]
    result["fuzzy_observer"]["plant.q"]                     # numpy array, one value per recorded row
    result["fuzzy_observer"].units["plant.q"]               # "rad"

A scenario is a bundled name (``"paper"``) or the path of a scenario file;
a study likewise (``"robustness"`` or a path). A user's mistake (an unknown
scenario, run or variable, a value the FMU refuses, a missing reference)
raises :class:`ScenarioError` with the one-line message the command line
prints; nothing is written before the scenario is checked.
"""
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
import tempfile

import numpy as np

from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.output.results import check_output_folder
from servo_cosim.scenarios.language.errors import ScenarioError, closest
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.scenarios.language.settings import apply_settings, format_value
from servo_cosim.scenarios.language.study import load_study
from servo_cosim.scenarios.workflows import check as checking, sweep as sweeping
from servo_cosim.fmu_src.native_fmus import NATIVE_FOLDER
from servo_cosim.scenarios.workflows.build import build_into, build_native_into
from servo_cosim.scenarios.workflows.run import check_memory, chosen_runs, run_runs, run_scenario, select_runs
from servo_cosim.scenarios.workflows.run_files import recorded_units

__all__ = ["run", "check", "sweep", "build", "Result", "RunData", "Verdict", "StudyResult", "ScenarioError"]


@dataclass
class RunData:
    """One run of a scenario: its status, metrics and recorded trajectories.

    Attributes
    ----------
    name : str
    status : str
        ``"ok"``, ``"failed"``, ``"diverged"`` or ``"interrupted"``.
    message : str
        Why, when not ok (empty when ok).
    metrics : dict
        ``rms_error``, ``max_error``, ``reversal_peak_error`` [rad] and
        ``improvement_over_baseline`` (RMS(baseline) / RMS of this run); None
        each when the scenario has no ``[metrics]`` or the run has no sample.
    time : numpy.ndarray
        Time of each recorded row [s], shape ``(rows,)``.
    trajectories : dict
        ``"component.variable"`` -> numpy array of shape ``(rows,)``, each in
        its unit (:attr:`units`).
    units : dict
        ``"time"`` and every ``"component.variable"`` -> its unit as the FMU
        declares it (``""`` when none).
    steps_done, n_steps : int
        Communication steps done and planned.
    """

    name: str
    status: str
    message: str
    metrics: dict
    time: np.ndarray
    trajectories: dict
    units: dict
    steps_done: int
    n_steps: int

    def __getitem__(self, variable):
        """The trajectory of ``"component.variable"`` (or ``"time"``)."""
        if variable == "time":
            return self.time
        if variable not in self.trajectories:
            raise KeyError(f"{variable!r} is not recorded; recorded: {', '.join(self.trajectories)}")
        return self.trajectories[variable]

    @property
    def ok(self):
        return self.status == "ok"


class Result(Mapping):
    """The runs of :func:`run`: a mapping run name -> :class:`RunData`, in the order they ran.

    Attributes
    ----------
    scenario : str
        The scenario's name.
    summary : dict or None
        The content of ``summary.json`` when :func:`run` wrote files (``out``), else None.
    out : pathlib.Path or None
        The folder written.
    figures : list of pathlib.Path
    """

    def __init__(self, scenario, runs, summary=None, out=None, figures=()):
        self.scenario, self._runs = scenario, runs
        self.summary, self.out, self.figures = summary, out, list(figures)

    def __getitem__(self, name):
        if name not in self._runs:
            raise KeyError(f"no run {name!r}{closest(name, self._runs)}; runs: {', '.join(self._runs)}")
        return self._runs[name]

    def __iter__(self):
        return iter(self._runs)

    def __len__(self):
        return len(self._runs)

    @property
    def ok(self):
        """Every run is ok."""
        return all(data.ok for data in self._runs.values())

    def __repr__(self):
        runs = ", ".join(f"{name}: {data.status}" for name, data in self._runs.items())
        return f"<Result of {self.scenario}: {runs}>"


def _settings_texts(settings):
    """``{"component.variable": value}`` as ``--set`` texts (one way to check them: the command line's)."""
    if settings is None:
        return []
    if not isinstance(settings, Mapping):
        raise ScenarioError(None, "settings", f"expected a mapping {{'component.variable': value}}, e.g. "
                                              f"{{'plant.sigma0': 490.0}}; got {type(settings).__name__}")
    return [f"{name}={format_value(value)}" for name, value in settings.items()]


def _run_names(scenario, runs):
    """The runs asked for (None: all), each checked."""
    if runs is None:
        return None
    return select_runs(scenario, [runs] if isinstance(runs, str) else list(runs), key="runs")


def _run_data(result, metrics, units):
    columns, data = result.columns, result.data
    if data is None:  # it never started
        columns, data = ["time"], np.zeros((0, 1))
    return RunData(name=result.name, status=result.status, message=result.message, metrics=dict(metrics),
                   time=data[:, 0], trajectories={c: data[:, i] for i, c in enumerate(columns) if c != "time"},
                   units={c: units.get(c, "") for c in columns}, steps_done=result.steps_done,
                   n_steps=result.n_steps)


def run(scenario, *, runs=None, stop_time=None, step=None, settings=None, fmu_dir=None, out=None, jobs=1,
        ordering=None, clock=None, plots=True, native=False):
    """Run a scenario's runs and return each run's metrics and trajectories (``servo-cosim run``).

    Parameters
    ----------
    scenario : str or pathlib.Path
        A bundled scenario name (``"paper"``) or a scenario file.
    runs : str or list of str, optional
        The runs to run; default all, in file order.
    stop_time, step : float, optional
        Override the experiment's stop time and communication step [s].
    settings : dict, optional
        ``{"component.variable": value}`` for every run, as ``--set`` (e.g.
        ``{"plant.sigma0": 490.0}``): checked against the FMU, winning over
        the file's values.
    fmu_dir : str or pathlib.Path, optional
        Folder of ready-built servo-cosim FMUs, used as they are (default:
        the one the command line uses, built when stale).
    out : str or pathlib.Path, optional
        Also write the results there as ``servo-cosim run --out`` does (one
        CSV per run, ``summary.json``, the figures); default write nothing.
    jobs : int
        Worker processes (1: the runs run in this process).
    ordering, clock : str, optional
        Override the experiment's ordering and clock.
    plots : bool
        With ``out``: draw the figures.
    native : bool
        Every servo-cosim FMU in its native build (``native/`` in the FMU folder; ``--native``).

    Returns
    -------
    Result
        Run name -> :class:`RunData`, also for a run that failed (its
        ``status`` and ``message`` say why; its rows up to the failure).

    Raises
    ------
    ScenarioError
        The scenario, a run name, a setting or a value the FMU refuses, an
        ``out`` that is no writable folder, recorded values that would not
        fit in memory.
    """
    loaded = load(scenario, stop=stop_time, step=step, ordering=ordering, clock=clock, native=native)
    apply_settings(loaded, _settings_texts(settings))
    names = _run_names(loaded, runs)
    if out is not None:
        check_output_folder(out, option="out")
    system = load_system(loaded, fmu_dir=fmu_dir)
    units = recorded_units(system)
    summary, figures = None, []
    if out is None:
        check_memory(system, *chosen_runs(system, names, jobs), keep_rows=True)
        done = run_runs(system, names, jobs)
    else:
        outcome = run_scenario(system, out, jobs=jobs, runs=names, plots=plots, keep_rows=True, show_progress=False)
        done, summary, figures = outcome.runs, outcome.summary, outcome.figures
    runs_data = {name: _run_data(done.results[name], done.metrics[name], units) for name in done.names}
    return Result(loaded.name, runs_data, summary, Path(out) if out is not None else None, figures)


@dataclass
class Verdict:
    """What :func:`check` found: true when every recorded variable is inside its tolerance band.

    Attributes
    ----------
    ok : bool
    scenario : str
    reference : pathlib.Path
        The reference CSV compared with.
    compared : list of str
        The variables compared (``"time"`` first).
    mismatches : list of str
        One line per variable outside its band (first time outside, largest deviation).
    run : RunData
        The checked run over the check window.
    """

    ok: bool
    scenario: str
    reference: Path
    compared: list
    mismatches: list = field(default_factory=list)
    run: RunData = None

    def __bool__(self):
        return self.ok

    def report(self):
        """One line per failing variable, or ``"ok"``."""
        return "\n".join(self.mismatches) if self.mismatches else "ok"


def check(scenario, reference=None, *, rtol=None, atol=None, settings=None, fmu_dir=None, native=False):
    """Run a scenario's checked run and compare it with a reference CSV (``servo-cosim check``).

    The run, window and tolerances are the scenario's ``[check]`` table's
    (docs/scenarios.md): ``|run - reference| <= atol + rtol |reference|`` for
    every recorded variable.

    Parameters
    ----------
    scenario : str or pathlib.Path
        A bundled name or a scenario file.
    reference : str or pathlib.Path, optional
        The reference CSV; default ``[check] reference``, else
        ``<name>_ref.csv`` beside the scenario file.
    rtol, atol : float, optional
        Override every variable's tolerance.
    settings : dict, optional
        ``{"component.variable": value}``, as for :func:`run`.
    fmu_dir : str or pathlib.Path, optional
        As for :func:`run`.
    native : bool
        As for :func:`run`.

    Returns
    -------
    Verdict

    Raises
    ------
    ScenarioError
        The scenario or a setting, a negative tolerance, no reference file.
    """
    loaded = load(scenario)
    for name, value in (("rtol", rtol), ("atol", atol)):
        if value is not None and not value >= 0.0:
            raise ScenarioError(None, name, f"expected a tolerance >= 0; got {value!r}")
    path = Path(reference) if reference is not None else checking.reference_path(loaded)
    if not path.is_file():
        fix = (f"give the path of an existing reference CSV" if reference is not None else
               f"write one with `servo-cosim check {scenario} --update`")
        raise ScenarioError(loaded.path, "reference", f"no reference file {path}; {fix}")
    trajectory = checking.simulate(loaded.path, settings=_settings_texts(settings), fmu_dir=fmu_dir, native=native)
    comparison = checking.compare(trajectory, path, rtol=rtol, atol=atol)
    system = load_system(trajectory.scenario, fmu_dir=fmu_dir, build=False)
    columns = trajectory.columns
    run_data = RunData(name=trajectory.run, status=trajectory.status, message=trajectory.message, metrics={},
                       time=trajectory.time, trajectories={c: trajectory[c] for c in columns if c != "time"},
                       units={c: recorded_units(system).get(c, "") for c in columns},
                       steps_done=len(trajectory.data), n_steps=trajectory.scenario.experiment.n_steps)
    return Verdict(ok=comparison.ok, scenario=loaded.name, reference=path, compared=comparison.compared,
                   mismatches=[m.line() for m in comparison.mismatches], run=run_data)


@dataclass
class StudyResult:
    """What :func:`sweep` found: one row per case and run, and the study's summary.

    Attributes
    ----------
    rows : list of dict
        The rows of ``cases.csv``: ``case`` (1, 2, ...), the case's labels
        (one per axis, ``sample``), ``run``, ``mode``, ``rms_error``,
        ``max_error``, ``reversal_peak_error`` [rad],
        ``improvement_over_baseline``, ``torque_roughness`` [N.m], ``status``,
        ``wall_time`` [s], ``message``, ``key``.
    summary : dict
        The content of ``study.json``.
    out : pathlib.Path or None
        The folder written (None: a temporary one, removed).
    """

    rows: list
    summary: dict
    out: Path = None

    @property
    def complete(self):
        """Every case and run ran and is ok."""
        return self.summary["complete"]


def sweep(study, *, out=None, jobs=1, dask=None, fmu_dir=None, plots=False):
    """Run every case of a study (``servo-cosim sweep``).

    Parameters
    ----------
    study : str or pathlib.Path
        A bundled study name (``"robustness"``) or a study file.
    out : str or pathlib.Path, optional
        Write ``cases.csv``, ``study.json``, ``cases/`` (and the figures)
        there; the cases already there are not run again. Default: a
        temporary folder, removed after.
    jobs : int
        Worker processes (1: the cases run in this process).
    dask : str, optional
        A Dask scheduler's address (``tcp://host:8786``) or ``local:N``.
    fmu_dir : str or pathlib.Path, optional
        As for :func:`run`.
    plots : bool
        With ``out``: draw the study's figures.

    Returns
    -------
    StudyResult

    Raises
    ------
    ScenarioError
        The study, its scenario, a case value the FMU refuses, a ``dask``
        value that is no address.
    """
    if dask is not None:
        sweeping.check_dask_address(dask)
    loaded = load_study(study)
    if out is not None:
        check_output_folder(out, option="out")
    prepared = sweeping.prepare(loaded, fmu_dir=fmu_dir)
    with tempfile.TemporaryDirectory(prefix="servo-cosim-sweep-") as scratch:
        folder = Path(out) if out is not None else Path(scratch)
        summary, rows = sweeping.run_study(prepared, folder, jobs=jobs, dask=dask, plots=plots and out is not None)
    return StudyResult(rows=rows, summary=summary, out=Path(out) if out is not None else None)


def build(fmu_dir, names=None, params=None, native=False, platforms=None):
    """Build the servo-cosim FMUs into ``fmu_dir`` (``servo-cosim build``); return their paths.

    Parameters
    ----------
    fmu_dir : str or pathlib.Path
        The folder, created when missing; pass it as ``fmu_dir`` to
        :func:`run` to run with these FMUs.
    names : list of str, optional
        Model identifiers (``"FrictionJoint"``, ``"FuzzyFrictionController"``,
        ``"ReferenceTrajectory"``); default all.
    params : str or pathlib.Path, optional
        A parameter file (from ``identify`` or ``design``) baked into the
        controller FMU as its start values.
    native : bool
        Build the native FMUs (C, no Python) into ``native/`` in ``fmu_dir``
        (``servo-cosim build --native``), where ``run(..., native=True)`` finds them.
    platforms : list of str, optional
        With ``native``: the FMI platforms (default ``["linux64", "win64"]``).

    Returns
    -------
    list of pathlib.Path

    Raises
    ------
    ScenarioError
        An unknown FMU name, a parameter file that is unreadable or refused.
    NativeToolchainError
        With ``native``: a compiler is missing (the message names the package) or failed.
    """
    if native:
        return build_native_into(Path(fmu_dir) / NATIVE_FOLDER, names, params, platforms)
    return build_into(fmu_dir, names, params)
