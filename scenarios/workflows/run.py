"""Run the runs of a bound scenario, in parallel processes when there are several; then write the results.

Running and writing are apart: :func:`run_runs` runs the runs and returns
their results in memory (:class:`ScenarioRuns`: per run its status, metrics
and recorded rows); :mod:`servo_cosim.scenarios.workflows.run_files` writes them (CSVs,
``summary.json``, figures). :func:`run_scenario` does one after the other,
as ``servo-cosim run`` does. So that a long run does not hold its rows in
memory, it passes :func:`run_runs` a *sink* (:class:`servo_cosim.scenarios.output.results.CsvSink`),
which streams each run's CSV while it runs; without a sink the rows stay in
the results.

Parallel runs use worker processes (:func:`servo_cosim.scenarios.workflows.processes.run_in_processes`):
each worker loads its own FMU instances from the folders the parent
extracted once. Workers ignore Ctrl-C; the parent catches it, sets a shared
stop flag that every master polls, and the interrupted runs return what they
have, which is written and marked ``"complete": false``.

Ctrl-C, or SIGTERM (:mod:`servo_cosim.scenarios.workflows.processes`), while runs
execute only ever sets that flag (the master polls it every
500 steps and frees its instances): a KeyboardInterrupt raised inside a
Python FMU's code would come back as fmi2Fatal and fail the run instead. The
third Ctrl-C gives up waiting and raises KeyboardInterrupt (for an FMU that
never returns). ``summary.json`` is written before the runs, marking every
run ``"running"`` and the scenario incomplete, and replaced at the end, so a
process that dies never leaves the summary of an earlier run of the same
folder in place. After Ctrl-C no figures are drawn.
"""
from dataclasses import dataclass, field
import multiprocessing
import os
from pathlib import Path
import sys
import threading
import time

from servo_cosim.controller.parameters import ignored_in_mode
from servo_cosim.scenarios.engine.fmus import Unpacked
from servo_cosim.scenarios.engine.master import Master, RunResult
from servo_cosim.scenarios.output.metrics import DivergenceWatch, improvement, run_metrics
from servo_cosim.scenarios.output.progress import Progress
from servo_cosim.scenarios.output.results import CsvSink, claim_output_folder, write_summary
from servo_cosim.scenarios.language.errors import ScenarioError, closest
from servo_cosim.scenarios.language.scenario import VariableRef
from servo_cosim.scenarios.workflows import run_files
from servo_cosim.scenarios.workflows.processes import (NOT_STARTED, ProcessDied, ctrl_c_sets, finishing,
                                                       run_in_processes, stop_requested)

__all__ = ["ScenarioRuns", "Outcome", "available_cpus", "select_runs", "chosen_runs", "run_runs", "run_scenario",
           "execute_run", "scenario_warnings", "check_memory"]

def available_cpus():
    """CPUs this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@dataclass
class ScenarioRuns:
    """The runs of a scenario, run: what :func:`run_runs` returns, in memory.

    Attributes
    ----------
    system : servo_cosim.scenarios.language.bind.System
    names : list of str
        The runs, in the order they were given.
    results : dict
        Run name -> :class:`servo_cosim.scenarios.engine.master.RunResult`; its ``data``
        (the recorded rows) is None when a sink took them.
    metrics : dict
        Run name -> ``{"rms_error", "max_error", "reversal_peak_error"}``
        [rad] and ``"improvement_over_baseline"`` (RMS(baseline) / RMS); None
        each for a run that failed or never stepped, or a scenario without ``[metrics]``.
    jobs : int
        Worker processes used (1: the runs ran in this process).
    wall_time : float
        [s] from the extraction of the FMUs to the end of the last run.
    """

    system: object
    names: list
    results: dict
    metrics: dict
    jobs: int
    wall_time: float

    @property
    def interrupted(self):
        """Some run was interrupted (Ctrl-C)."""
        return any(r.status == "interrupted" for r in self.results.values())

    @property
    def failed(self):
        """Some run failed or diverged."""
        return any(r.status in ("failed", "diverged") for r in self.results.values())


@dataclass
class Outcome:
    """What :func:`run_scenario` did: the runs and the files written.

    Attributes
    ----------
    summary : dict
        The content of ``summary.json``.
    runs : ScenarioRuns
    out_dir : pathlib.Path
    figures : list of pathlib.Path
    """

    summary: dict
    runs: ScenarioRuns
    out_dir: Path
    figures: list = field(default_factory=list)

    @property
    def results(self):
        """Run name -> :class:`servo_cosim.scenarios.engine.master.RunResult`."""
        return self.runs.results

    @property
    def jobs(self):
        return self.runs.jobs

    @property
    def interrupted(self):
        return self.runs.interrupted

    @property
    def failed(self):
        return self.runs.failed


def _stderr_line(line, status=None):
    print(line, file=sys.stderr, flush=True)


def _warnings_line(line, status):
    """Print an FMU's warnings live; its errors come with the run's failure message, which quotes them."""
    if status < 3:  # below fmi2Error
        _stderr_line(line)


def execute_run(system, run, unzip_dirs, forward_level=1, progress=None, should_stop=None, sink=None):
    """Run one run; with a sink, its rows go there as it runs and not into the result.

    Parameters
    ----------
    system : servo_cosim.scenarios.language.bind.System
    run : str
    unzip_dirs : dict
        From :class:`servo_cosim.scenarios.engine.fmus.Unpacked`.
    forward_level : int
        Lowest fmi2Status of the FMU log messages printed on stderr; at 1
        and above the Error and Fatal ones are left to the failure message.
    progress, should_stop : callable, optional
        See :meth:`servo_cosim.scenarios.engine.master.Master.run`.
    sink : servo_cosim.scenarios.output.results.CsvSink, optional
        Takes the recorded rows while the run runs (a run that failed before
        its first step leaves nothing there).

    Returns
    -------
    servo_cosim.scenarios.engine.master.RunResult
        With ``data`` None when a sink took the rows.
    """
    forward = _stderr_line if forward_level < 1 else _warnings_line
    master = Master(system, run, unzip_dirs, forward=forward, forward_level=forward_level)
    spec = system.scenario.metrics
    watch = DivergenceWatch(spec) if spec is not None else None  # a diverged loop stops at the bound
    if sink is None:
        return master.run(progress=progress, should_stop=should_stop, watch=watch)
    with sink.open(run) as rows:
        result = master.run(progress=progress, should_stop=should_stop, rows=rows.write, watch=watch)
        if result.phase == "setup":  # it never stepped: no rows to keep
            rows.discard()
    return result


# -- worker processes -----------------------------------------------------------------------------
_worker_progress = None
_worker_stop = None


def _init_worker(progress, stop):
    global _worker_progress, _worker_stop
    _worker_progress, _worker_stop = progress, stop


def _worker_should_stop():
    """Ctrl-C or SIGTERM reached the parent (the shared flag), or this worker got SIGTERM or lost its parent."""
    return _worker_stop.is_set() or stop_requested()


def _worker_task(task):
    system, run, index, unzip_dirs, forward_level, sink = task
    if _worker_should_stop():  # queued before Ctrl-C, picked up after it
        return _not_run(system, run, "not started: interrupted")

    def progress(fraction):
        _worker_progress[index] = fraction
    with finishing():  # its CSV is published when it stops, even if the parent died
        return execute_run(system, run, unzip_dirs, forward_level, progress, _worker_should_stop, sink)


def _not_run(system, run, why, status="interrupted"):
    """The result of a run that never started (no rows: ``data`` None)."""
    return RunResult(name=run, status=status, message=why, columns=["time"], data=None,
                     signals={}, steps_done=0, n_steps=system.experiment.n_steps, wall_time=0.0)


def _run_serial(system, runs, dirs, forward_level, sink, progress):
    stop = threading.Event()
    fractions = [0.0] * len(runs)
    results = {}
    with ctrl_c_sets(stop.set) as presses:
        for index, run in enumerate(runs):
            if stop.is_set():
                results[run] = _not_run(system, run, "not started: interrupted")
                continue

            def report(fraction, index=index):
                fractions[index] = fraction
                progress(sum(fractions))
            result = execute_run(system, run, dirs, forward_level, report, stop.is_set, sink)
            if presses[0] >= 3 and result.status == "failed":
                # the abort's KeyboardInterrupt landed in a Python FMU, which turned it into fmi2Fatal
                result.status, result.message = "interrupted", f"aborted with Ctrl-C: {result.message}"
            results[run] = result
    return results


def _run_parallel(system, runs, dirs, forward_level, sink, progress, jobs):
    context = multiprocessing.get_context("spawn")  # that of run_in_processes: the workers inherit these
    shared = context.Array("d", len(runs), lock=False)
    stop = context.Event()
    tasks = [(system, run, index, dirs, forward_level, sink) for index, run in enumerate(runs)]
    with ctrl_c_sets(stop.set):
        returned = run_in_processes(_worker_task, tasks, jobs, initializer=_init_worker, initargs=(shared, stop),
                                    poll=lambda: progress(sum(shared[:])), stop=stop.is_set)
    results = {}
    for run, result in zip(runs, returned):
        if result is NOT_STARTED:
            result = _not_run(system, run, "not started: interrupted")
        elif isinstance(result, ProcessDied):
            result = _not_run(system, run, f"run '{run}': its process died during the run (an FMU crashed "
                                           f"the process; exit without an FMI status); see the FMU log above",
                              status="failed")
        results[run] = result
    return results


def select_runs(scenario, names, key="--runs"):
    """Check the names of the runs asked for: each a run of the scenario, none twice.

    Parameters
    ----------
    scenario : servo_cosim.scenarios.language.scenario.Scenario
    names : list of str
    key : str
        Where the names were given, for the message (``"--runs"``, ``"runs"``).

    Returns
    -------
    list of str
        ``names``, in their order.

    Raises
    ------
    servo_cosim.scenarios.language.errors.ScenarioError
        No name, an unknown run (the closest named), a run named twice.
    """
    known = [run.name for run in scenario.runs]
    if not names:
        raise ScenarioError(scenario.path, key, f"no run name given; runs: {', '.join(known)}")
    known_set, given = set(known), set()  # sets: linear in the number of runs
    for name in names:
        if name not in known_set:
            raise ScenarioError(scenario.path, key, f"no run named '{name}'{closest(str(name), known)}; "
                                                    f"runs: {', '.join(known)}")
        if name in given:
            raise ScenarioError(scenario.path, key, f"'{name}' is listed twice; give each run once")
        given.add(name)
    return list(names)


def chosen_runs(system, runs=None, jobs=None):
    """The runs to run (default all, in file order) and the worker processes for them.

    Returns
    -------
    tuple
        ``(names, jobs)``: ``jobs`` defaults to ``min(number of runs, available CPUs)``.
    """
    names = list(runs) if runs else [run.name for run in system.scenario.runs]
    return names, max(1, min(len(names), jobs or available_cpus()))


def run_runs(system, runs=None, jobs=None, forward_level=1, sink=None, progress=None):
    """Run the runs of a bound scenario and return their results in memory; write nothing.

    Parameters
    ----------
    system : servo_cosim.scenarios.language.bind.System
    runs : list of str, optional
        Names of the runs to execute; default all, in file order.
    jobs : int, optional
        Worker processes; default ``min(number of runs, available CPUs)``.
        With 1 (or a single run) the runs execute in this process.
    forward_level : int
        Lowest fmi2Status of FMU log messages printed on stderr (1 warnings).
    sink : servo_cosim.scenarios.output.results.CsvSink, optional
        Where the recorded rows go as the runs run (then not in memory);
        default they stay in the results.
    progress : callable, optional
        Called with the runs done so far (a float: the fractions of the runs summed).

    Returns
    -------
    ScenarioRuns
        A run that diverged (:class:`~servo_cosim.scenarios.output.metrics.DivergenceWatch`) stopped
        there, with the status ``"diverged"``.
    """
    names, jobs = chosen_runs(system, runs, jobs)
    progress = progress or (lambda done: None)
    started = time.perf_counter()
    with Unpacked(system) as unpacked:
        if jobs > 1:
            results = _run_parallel(system, names, unpacked.dirs, forward_level, sink, progress, jobs)
        else:
            results = _run_serial(system, names, unpacked.dirs, forward_level, sink, progress)
    wall_time = time.perf_counter() - started
    return ScenarioRuns(system, names, results, _metrics(system, names, results), jobs, wall_time)


def _metrics(system, names, results):
    """Run name -> its tracking metrics (:func:`run_metrics`) and ratio to the baseline (None each: none)."""
    spec = system.scenario.metrics
    metrics = {}
    for name in names:
        result = results[name]
        if spec is not None and result.status != "failed" and result.steps_done > 0:
            metrics[name] = dict(run_metrics(result.signals, spec))
        else:
            metrics[name] = {"rms_error": None, "max_error": None, "reversal_peak_error": None}
        metrics[name]["improvement_over_baseline"] = None
    baseline = spec.baseline if spec is not None else None
    if baseline in metrics and _whole(results.get(baseline)):
        for name in names:
            if _whole(results[name]):  # errors over different windows are no ratio
                metrics[name]["improvement_over_baseline"] = improvement(metrics[baseline]["rms_error"],
                                                                         metrics[name]["rms_error"])
    return metrics


def _whole(result):
    """The run ran every step and ended ok: its metrics cover the whole experiment."""
    return result is not None and result.status == "ok" and result.steps_done == result.n_steps


def _record_abort(system, names, jobs, out_dir, origin, warnings, error):
    """The runs ended by an exception: no temporary file left, and a summary that says so (if it can be written)."""
    if isinstance(error, KeyboardInterrupt):
        why, status = "stopped before the end of the runs (interrupted); no results kept", "interrupted"
    elif isinstance(error, OSError):
        why, status = f"writing the results failed: {error}", "failed"
    else:
        why, status = f"stopped before the end of the runs: {type(error).__name__}: {error}", "failed"
    run_files.remove_partial_files(out_dir, names)  # of a worker killed while it streamed
    results = {name: _not_run(system, name, why, status=status) for name in names}
    runs = ScenarioRuns(system, names, results, _metrics(system, names, results), jobs, 0.0)
    run_files.record_failure(runs, out_dir, origin, warnings, None if status == "interrupted" else why)


def _pending_runs(system, names, jobs):
    """:class:`ScenarioRuns` with every run ``"running"``: the summary written before the runs."""
    results = {name: _not_run(system, name, "not finished (if this stays, servo-cosim was stopped before "
                                            "the end of the runs)", status="running") for name in names}
    return ScenarioRuns(system, names, results, _metrics(system, names, results), jobs, 0.0)


def run_scenario(system, out_dir, jobs=None, runs=None, plots=True, forward_level=1, echo=None,
                 progress_stream=None, started=None, keep_rows=False, show_progress=True, mat=False):
    """Run the runs of a bound scenario (:func:`run_runs`), then write CSVs, ``summary.json`` and figures.

    Parameters
    ----------
    system : servo_cosim.scenarios.language.bind.System
    out_dir : str or pathlib.Path
        Created when missing.
    jobs, runs, forward_level
        See :func:`run_runs`.
    plots : bool
        Write the figures of :mod:`servo_cosim.scenarios.output.plots` (not after Ctrl-C).
    echo : callable, optional
        Receives progress messages (one line each).
    progress_stream : file, optional
        Where the progress goes (default stdout): a bar on a terminal, plain lines elsewhere.
    show_progress : bool
        Show the progress (False: nothing).
    started : float, optional
        ``time.perf_counter()`` when the command started (before building
        the FMUs): the progress's clock counts from there.
    keep_rows : bool
        Keep the recorded rows in memory (``Outcome.results[run].data``) and
        write the CSVs after the runs, instead of streaming them.
    mat : bool
        Also write each run's ``<run>.mat``, the MAT v4 result Dymola and
        OpenModelica plot (:func:`~servo_cosim.scenarios.workflows.run_files.write_run_mat`).

    Returns
    -------
    Outcome

    Raises
    ------
    servo_cosim.scenarios.language.errors.ScenarioError
        The recorded values of the runs would not fit in memory, or another
        command holds ``out_dir``, or it cannot be written
        (:func:`~servo_cosim.scenarios.output.results.claim_output_folder`; both
        checked before anything is written).
    OSError
        Writing the results failed (``summary.json`` then says so in its
        ``"error"`` if it can still be written; no temporary file is left).
    """
    echo = echo or (lambda line: None)
    names, jobs = chosen_runs(system, runs, jobs)
    check_memory(system, names, jobs, keep_rows=keep_rows)
    with claim_output_folder(out_dir):  # one command at a time writes there
        return _run_and_write(system, Path(out_dir), names, jobs, plots, forward_level, echo, progress_stream,
                              started, keep_rows, show_progress, mat)


def _run_and_write(system, out_dir, names, jobs, plots, forward_level, echo, progress_stream, started, keep_rows,
                   show_progress, mat):
    """:func:`run_scenario` in the folder it holds."""
    scenario, experiment = system.scenario, system.experiment
    run_files.clear_folder(out_dir, names, echo)
    warnings = scenario_warnings(system, names)
    for line in warnings:
        _stderr_line(f"servo-cosim: warning: {line}")
    origin = run_files.provenance(system)
    try:
        write_summary(out_dir / "summary.json", run_files.summary(_pending_runs(system, names, jobs), out_dir, origin))
    except OSError:
        (out_dir / "summary.json").unlink(missing_ok=True)  # an earlier run's summary would pass for this one's
        raise
    progress = Progress(scenario.name, len(names), "run", stream=progress_stream, started=started, leave=False,
                        delay=1.0, shown=show_progress, fractional=True)
    where = f"in {jobs} parallel processes" if jobs > 1 else "in this process"
    echo(f"{scenario.name}: {len(names)} run{'s' if len(names) > 1 else ''} {where}, "
         f"{experiment.n_steps} steps of {experiment.step:g} s each")
    try:
        done = run_runs(system, names, jobs, forward_level, sink=None if keep_rows else CsvSink(out_dir),
                        progress=progress.update)
        progress.update(sum(1.0 if r.complete else r.steps_done / max(r.n_steps, 1) for r in done.results.values()))
    except (KeyboardInterrupt, Exception) as error:  # the abort of Ctrl-C, SIGTERM before the runs, a failure
        _record_abort(system, names, jobs, out_dir, origin, warnings, error)
        raise
    finally:
        progress.close()
    try:
        summary, figures = run_files.write_results(done, out_dir, origin, warnings, plots=plots, mat=mat)
    except OSError as error:  # a full disk, a folder made read-only meanwhile
        run_files.record_failure(done, out_dir, origin, warnings, f"writing the results failed: {error}")
        raise
    return Outcome(summary=summary, runs=done, out_dir=out_dir, figures=figures)


def check_memory(system, runs, jobs, keep_rows=False):
    """Refuse a run whose recorded values cannot fit in memory (rather than die of it midway).

    A master keeps its recorded rows and the full-rate metric signals in
    memory for the whole run; the parent keeps every run's signals for the
    summary and the figures, and with ``keep_rows`` their recorded rows
    too. Allow at most half the machine's memory.
    """
    try:
        physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):  # not a POSIX system: no check
        return
    scenario, experiment = system.scenario, system.experiment
    n, d = experiment.n_steps, scenario.decimation
    signals = 4 if scenario.metrics is not None else 1  # time, reference, position, reference velocity
    recorded = len(scenario.record) or sum(v.causality == "output" for c in system.components.values()
                                           for v in c.variables.values())
    per_run = 8 * ((n + 1) * signals + 2 * (n // d + 1) * (recorded + 1))  # float64; rows twice (record, CSV)
    need = jobs * per_run + 8 * (n + 1) * signals * len(runs)
    if keep_rows:
        need += 8 * (n // d + 1) * (recorded + 1) * len(runs)
    if need > physical / 2:
        raise ScenarioError(scenario.path, "experiment",
                            f"{n} steps of {experiment.step:g} s need about {need / 1e9:.3g} GB of memory for "
                            f"the recorded values; this computer has {physical / 1e9:.3g} GB; shorten the run "
                            f"(stop, --stop-time), lengthen the step or raise record.decimation")


def scenario_warnings(system, names):
    """Settings that look fine but do nothing, or a step the gains were not designed for; one line each.

    * a friction parameter of the controller that the run's ``mode`` ignores,
      set in the scenario's ``parameters`` or a run's (a parameter file sets
      every mode's and is not warned about);
    * a communication step other than the ``sample_period`` its parameter
      file's ``[design]`` table records.
    """
    scenario, lines = system.scenario, []
    step = system.experiment.step
    for name, component in scenario.components.items():
        period = component.sample_period
        if period is not None and abs(step - period) > 1e-9 * period:
            lines.append(f"{scenario.path}: components.{name}.parameters_file: the gains were designed for a "
                         f"sample period of {period:g} s ([design] sample_period); this experiment steps "
                         f"{step:g} s: run `servo-cosim design --sample-period {step:g}` or step {period:g} s")
    for name, bound in system.components.items():
        if "mode" not in bound.variables or bound.model_identifier != "FuzzyFrictionController":
            continue
        for run in names:
            mode = system.value(run, VariableRef(name, "mode"))
            explicit = [k for k in scenario.components[name].parameters if k not in scenario.components[name].origins]
            explicit += list(scenario.run(run).parameters.get(name, {}))
            for parameter in dict.fromkeys(explicit):
                why = ignored_in_mode(mode, parameter)
                if why is not None:
                    lines.append(f"{scenario.path}: run '{run}': {name}.{parameter} makes no difference: {why}")
    return lines
