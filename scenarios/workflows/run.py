"""Run every run of a scenario, in parallel processes when there are several, and write the results.

Output folder: one ``<run>.csv`` per run (plus ``<run>.log`` when its FMUs
logged anything), ``summary.json`` and the figures of :mod:`scenarios.output.plots`.

Parallel runs use a ``ProcessPoolExecutor`` with the *spawn* start method:
each worker process loads its own FMU instances from the folders the parent
extracted once. Workers ignore Ctrl-C; the parent catches it, sets a shared
stop flag that every master polls, and the interrupted runs return what they
have, which is written and marked ``"complete": false``.

Ctrl-C while runs execute only ever sets that flag (the master polls it every
500 steps and frees its instances): a KeyboardInterrupt raised inside a
Python FMU's code would come back as fmi2Fatal and fail the run instead. The
third Ctrl-C gives up waiting and raises KeyboardInterrupt (for an FMU that
never returns). A run's CSV is streamed as it runs (:class:`scenarios.output.results.CsvWriter`);
``summary.json`` is written before the runs, marking every run ``"running"``
and the scenario incomplete, and replaced at the end, so a process that dies
never leaves the summary of an earlier run of the same folder in place.
"""
from concurrent.futures import wait, FIRST_COMPLETED
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
import hashlib
import importlib.metadata
import json
import multiprocessing
import os
from pathlib import Path
import signal
import sys
import threading
import time

import numpy as np

from controller.parameters import ignored_in_mode
from scenarios.engine.fmus import Unpacked
from scenarios.engine.master import Master, RunResult
from scenarios.output.metrics import divergence, improvement, run_metrics
from scenarios.output.plots import write_figures
from scenarios.output.progress import ProgressBar
from scenarios.output.results import CsvWriter, atomic_write, write_summary
from scenarios.spec.errors import ScenarioError
from scenarios.spec.scenario import VariableRef
from scenarios.workflows.processes import ctrl_c_held, ctrl_c_sets, worker_pool

__all__ = ["Outcome", "available_cpus", "run_scenario", "execute_run", "run_mode", "remove_earlier_results", "scenario_warnings", "check_memory",
           "provenance", "recorded_units"]


def available_cpus():
    """CPUs this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@dataclass
class Outcome:
    """What :func:`run_scenario` did.

    Attributes
    ----------
    summary : dict
        The content of ``summary.json``.
    results : dict
        Run name -> :class:`scenarios.engine.master.RunResult` (``data`` dropped once written).
    out_dir : pathlib.Path
    jobs : int
        Worker processes used (1: the runs ran in this process).
    interrupted, failed : bool
        Some run was interrupted / failed.
    figures : list of pathlib.Path
    """

    summary: dict
    results: dict
    out_dir: Path
    jobs: int
    interrupted: bool
    failed: bool
    figures: list = field(default_factory=list)


def _stderr_line(line, status=None):
    print(line, file=sys.stderr, flush=True)


def _warnings_line(line, status):
    """Print an FMU's warnings live; its errors come with the run's failure message, which quotes them."""
    if status < 3:  # below fmi2Error
        _stderr_line(line)


def execute_run(system, run, unzip_dirs, out_dir, forward_level=1, progress=None, should_stop=None):
    """Run one run, stream its CSV, write its log; return the result without the recorded rows.

    A run that failed before its first step gets no CSV.

    Parameters
    ----------
    system : scenarios.spec.bind.System
    run : str
    unzip_dirs : dict
        From :class:`scenarios.engine.fmus.Unpacked`.
    out_dir : pathlib.Path
    forward_level : int
        Lowest fmi2Status of the FMU log messages printed on stderr; at 1
        and above the Error and Fatal ones are left to the failure message.
    progress, should_stop : callable, optional
        See :meth:`scenarios.engine.master.Master.run`.

    Returns
    -------
    scenarios.engine.master.RunResult
        With ``data`` set to None (it is in ``<out_dir>/<run>.csv``).
    """
    forward = _stderr_line if forward_level < 1 else _warnings_line
    master = Master(system, run, unzip_dirs, forward=forward, forward_level=forward_level)
    out_dir = Path(out_dir)
    with CsvWriter(out_dir / f"{run}.csv") as csv:
        result = master.run(progress=progress, should_stop=should_stop, rows=csv.write)
        if result.phase == "setup":  # it never stepped: no rows to keep
            csv.discard()
    if result.log:
        with atomic_write(out_dir / f"{run}.log") as handle:
            handle.write("\n".join(result.log) + "\n")
    result.data = None
    return result


# -- worker processes -----------------------------------------------------------------------------
_worker_progress = None
_worker_stop = None


def _init_worker(progress, stop):
    global _worker_progress, _worker_stop
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C through `stop`
    _worker_progress, _worker_stop = progress, stop


def _worker_task(system, run, index, unzip_dirs, out_dir, forward_level):
    if _worker_stop.is_set():  # queued before Ctrl-C, picked up after it
        return _not_run(system, run, "not started: interrupted")

    def progress(fraction):
        _worker_progress[index] = fraction
    return execute_run(system, run, unzip_dirs, out_dir, forward_level, progress, _worker_stop.is_set)


def _not_run(system, run, why, status="interrupted"):
    empty = np.zeros((0, 1))
    return RunResult(name=run, status=status, message=why, columns=["time"], data=empty,
                     signals={}, steps_done=0, n_steps=system.experiment.n_steps, wall_time=0.0)


def _run_serial(system, runs, dirs, out_dir, forward_level, bar):
    stop = threading.Event()
    fractions = [0.0] * len(runs)
    results = {}
    with ctrl_c_sets(stop.set) as presses:
        for index, run in enumerate(runs):
            if stop.is_set():
                results[run] = _not_run(system, run, "not started: interrupted")
                continue

            def progress(fraction, index=index):
                fractions[index] = fraction
                bar.update(fractions)
            result = execute_run(system, run, dirs, out_dir, forward_level, progress, stop.is_set)
            if presses[0] >= 3 and result.status == "failed":
                # the abort's KeyboardInterrupt landed in a Python FMU, which turned it into fmi2Fatal
                result.status, result.message = "interrupted", f"aborted with Ctrl-C: {result.message}"
            results[run] = result
    return results




def _run_parallel(system, runs, dirs, out_dir, forward_level, bar, jobs):
    context = multiprocessing.get_context("spawn")  # no fork of a process that holds FMU libraries
    shared = context.Array("d", len(runs), lock=False)
    stop = context.Event()
    results, broken = {}, []
    with ctrl_c_sets(stop.set):
        with worker_pool(context, jobs, _init_worker, (shared, stop)) as pool:
            with ctrl_c_held():  # submit starts the worker processes
                futures = {pool.submit(_worker_task, system, run, index, dirs, out_dir, forward_level): run
                           for index, run in enumerate(runs)}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
                bar.update(shared[:])
                if stop.is_set():
                    for future in pending:
                        future.cancel()  # those not started yet
            for future, run in futures.items():
                if future.cancelled():
                    results[run] = _not_run(system, run, "not started: interrupted")
                    continue
                try:
                    results[run] = future.result()
                except BrokenProcessPool:
                    broken.append(run)
        # A worker that dies (an FMU crashed the process) takes the pool and every run still in
        # it down. Retry those one by one in a fresh process each: the others complete, the
        # culprit fails on its own.
        for run in broken:
            results[run] = _run_isolated(system, run, runs.index(run), dirs, out_dir, forward_level,
                                         context, shared, stop)
    return results


def _run_isolated(system, run, index, dirs, out_dir, forward_level, context, shared, stop):
    """One run in a process of its own; a crash of that process fails this run only."""
    if stop.is_set():
        return _not_run(system, run, "not started: interrupted")
    with worker_pool(context, 1, _init_worker, (shared, stop)) as pool:
        try:
            with ctrl_c_held():
                future = pool.submit(_worker_task, system, run, index, dirs, out_dir, forward_level)
            return future.result()
        except BrokenProcessPool:
            result = _not_run(system, run, f"run '{run}': its process died during the run (an FMU crashed "
                                           f"the process; exit without an FMI status); see the FMU log above")
            result.status = "failed"
            return result


def check_memory(system, runs, jobs):
    """Refuse a run whose recorded values cannot fit in memory (rather than die of it midway).

    A master keeps its recorded rows and the full-rate metric signals in
    memory for the whole run; the parent keeps every run's signals for the
    summary and the figures. Allow at most half the machine's memory.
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
    if need > physical / 2:
        raise ScenarioError(scenario.path, "experiment",
                            f"{n} steps of {experiment.step:g} s need about {need / 1e9:.3g} GB of memory for "
                            f"the recorded values; this computer has {physical / 1e9:.3g} GB; shorten the run "
                            f"(stop, --stop-time), lengthen the step or raise record.decimation")


def remove_earlier_results(out_dir):
    """Remove what an earlier ``servo-cosim run`` wrote into ``out_dir``, as its ``summary.json`` lists it.

    The runs' CSVs and logs, their figures and ``comparison.png``: beside a
    new ``summary.json`` they would pass for results of the new run. Files the
    earlier summary does not name are left alone (a summary that cannot be
    read names none).

    Returns
    -------
    list of str
        The names of the files removed.
    """
    try:
        earlier = json.loads((Path(out_dir) / "summary.json").read_text(encoding="utf-8"))
        names = [entry["name"] for entry in earlier["runs"]]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    removed = []
    files = [f"{name}{suffix}" for name in names for suffix in (".csv", ".log", ".png")] + ["comparison.png"]
    for filename in files:
        if "/" in filename or filename.startswith("."):  # a summary.json names files of this folder only
            continue
        path = Path(out_dir) / filename
        if path.is_file():
            path.unlink()
            removed.append(filename)
    return removed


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


def run_mode(system, run):
    """The value of the scenario's ``metrics.mode`` parameter in ``run`` (None when not declared)."""
    metrics = system.scenario.metrics
    if metrics is None or metrics.mode is None:
        return None
    return system.value(run, metrics.mode)


def run_scenario(system, out_dir, jobs=None, runs=None, plots=True, forward_level=1, echo=None,
                 progress_stream=None):
    """Run the runs of a bound scenario and write CSVs, ``summary.json`` and figures.

    Parameters
    ----------
    system : scenarios.spec.bind.System
    out_dir : str or pathlib.Path
        Created when missing.
    jobs : int, optional
        Worker processes; default ``min(number of runs, available CPUs)``.
        With 1 (or a single run) the runs execute in this process.
    runs : list of str, optional
        Names of the runs to execute; default all, in file order.
    plots : bool
        Write the figures of :mod:`scenarios.output.plots`.
    forward_level : int
        Lowest fmi2Status of FMU log messages printed on stderr (1 warnings).
    echo : callable, optional
        Receives progress messages (one line each).
    progress_stream : file, optional
        Where the progress bar goes (default stderr, drawn only on a terminal).

    Returns
    -------
    Outcome

    Raises
    ------
    scenarios.spec.errors.ScenarioError
        The recorded values of the runs would not fit in memory (checked
        before anything is written).
    """
    echo = echo or (lambda line: None)
    scenario = system.scenario
    names = list(runs) if runs else [run.name for run in scenario.runs]
    jobs = max(1, min(len(names), jobs or available_cpus()))
    check_memory(system, names, jobs)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    removed = remove_earlier_results(out_dir)
    if removed:
        echo(f"removed the results of an earlier run in {out_dir}/: {', '.join(removed)}")
    for name in names:  # files of an earlier run of the same name would pass for this one's
        for suffix in (".csv", ".log", ".png"):
            (out_dir / f"{name}{suffix}").unlink(missing_ok=True)
            for leftover in out_dir.glob(f".{name}{suffix}.*.tmp"):  # of a process that was killed
                leftover.unlink(missing_ok=True)
    running = {name: _not_run(system, name, "not finished (if this stays, servo-cosim was stopped before "
                                            "the end of the runs)", status="running") for name in names}
    warnings = scenario_warnings(system, names)
    for line in warnings:
        _stderr_line(f"servo-cosim: warning: {line}")
    origin = provenance(system)
    write_summary(out_dir / "summary.json", _summary(system, names, running, out_dir, 0.0, origin))
    bar = ProgressBar(scenario.name, len(names), stream=progress_stream)
    experiment = system.experiment
    started = time.perf_counter()
    if jobs > 1:
        echo(f"{scenario.name}: {len(names)} runs in {jobs} parallel processes, "
             f"{experiment.n_steps} steps of {experiment.step:g} s each")
    else:
        echo(f"{scenario.name}: {len(names)} run{'s' if len(names) > 1 else ''} in this process, "
             f"{experiment.n_steps} steps of {experiment.step:g} s each")
    with Unpacked(system) as unpacked:
        if jobs > 1:
            results = _run_parallel(system, names, unpacked.dirs, out_dir, forward_level, bar, jobs)
        else:
            results = _run_serial(system, names, unpacked.dirs, out_dir, forward_level, bar)
    bar.update([1.0 if results[n].complete else results[n].steps_done / max(results[n].n_steps, 1)
                for n in names], force=True)
    bar.clear()

    if scenario.metrics is not None:
        for result in results.values():
            reason = divergence(result.signals, scenario.metrics) if result.status == "ok" else None
            if reason is not None:
                result.status, result.message = "diverged", f"run '{result.name}' diverged: {reason}"
    summary = _summary(system, names, results, out_dir, time.perf_counter() - started, origin)
    summary["warnings"] = warnings
    write_summary(out_dir / "summary.json", summary)
    outcome = Outcome(summary=summary, results=results, out_dir=out_dir, jobs=jobs,
                      interrupted=any(r.status == "interrupted" for r in results.values()),
                      failed=any(r.status in ("failed", "diverged") for r in results.values()))
    if plots and scenario.metrics is not None:
        outcome.figures = write_figures(system, summary, results, out_dir)
    return outcome


def _sha256(path):
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def provenance(system):
    """Where a result comes from: the scenario's text and hash, each FMU's SHA-256 and GUID, the version, the clock.

    Returns
    -------
    dict
        The ``"provenance"`` entry of ``summary.json`` (docs/cli.md#run).
    """
    scenario = system.scenario
    try:
        version = importlib.metadata.version("servo-cosim")
    except importlib.metadata.PackageNotFoundError:  # run from a source tree that is not installed
        version = None
    return {
        "servo_cosim_version": version,
        "python": sys.version.split()[0],
        "clock": system.experiment.clock,
        "scenario_sha256": hashlib.sha256(scenario.text.encode("utf-8")).hexdigest(),
        "scenario_text": scenario.text,
        "fmus": {name: {"file": str(component.fmu_path), "sha256": _sha256(component.fmu_path),
                        "guid": component.guid, "model_identifier": component.model_identifier}
                 for name, component in system.components.items()},
    }


def recorded_units(system):
    """``"component.variable"`` -> unit (``""`` when none is declared) of every recorded variable, and time."""
    refs = system.scenario.record or [VariableRef(name, v.name) for name, c in system.components.items()
                                      for v in c.variables.values() if v.causality == "output"]
    return {"time": "s", **{str(ref): system.variable(ref).unit or "" for ref in refs}}


def _summary(system, names, results, out_dir, wall_time, origin=None):
    scenario, experiment = system.scenario, system.experiment
    entries = []
    for name in names:
        result = results[name]
        entry = {"name": name, "mode": run_mode(system, name)}
        if scenario.metrics is not None and result.status != "failed" and result.steps_done > 0:
            entry.update(run_metrics(result.signals, scenario.metrics))
        else:
            entry.update({"rms_error": None, "max_error": None, "reversal_peak_error": None})
        entry["improvement_over_baseline"] = None
        entry.update({"status": result.status, "complete": result.complete or result.status == "diverged",
                      "steps_done": result.steps_done, "n_steps": result.n_steps,
                      "wall_time": round(result.wall_time, 3), "cpu_time": round(result.cpu_time, 3),
                      "message": result.message,
                      "failure": result.failure.summary() if result.failure is not None else None,
                      "csv": f"{name}.csv" if (out_dir / f"{name}.csv").exists() else None,
                      "description": scenario.run(name).description,
                      "parameters": {component: {variable.name: value for variable, value in settings}
                                     for component, settings in system.values[name].items()}})
        entries.append(entry)
    baseline = scenario.metrics.baseline if scenario.metrics is not None else None
    base = next((e for e in entries if e["name"] == baseline), None)
    for entry in entries:
        if base is not None:
            entry["improvement_over_baseline"] = improvement(base["rms_error"], entry["rms_error"])
    return {
        "scenario": scenario.name,
        "file": str(scenario.path),
        "experiment": {"start": experiment.start, "stop": experiment.stop, "step": experiment.step,
                       "ordering": experiment.ordering, "decimation": scenario.decimation},
        "metrics": None if scenario.metrics is None else {
            "error": f"{scenario.metrics.reference} - {scenario.metrics.position}",
            "transient": scenario.metrics.transient,
            "reversal_velocity": scenario.metrics.reversal_velocity,
            "reversal_signal": str(scenario.metrics.reference_velocity),
            "baseline": baseline},
        "settings": {f"{c}.{v}": value for c, values in scenario.settings.items() for v, value in values.items()},
        "complete": all(e["complete"] for e in entries),
        "wall_time": round(wall_time, 3),
        "units": recorded_units(system),
        "provenance": origin if origin is not None else provenance(system),
        "runs": entries,
    }
