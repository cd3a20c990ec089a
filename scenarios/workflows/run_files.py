"""The files of a scenario's runs: ``<run>.csv`` (and ``<run>.log``), ``summary.json``, the figures.

Writing only; the runs are :mod:`servo_cosim.scenarios.workflows.run`. Before the runs
:func:`clear_folder` removes what an earlier run left in the folder; after
them :func:`write_results` writes every file from the runs' results (the CSVs
of runs whose rows stayed in memory: a streamed run's CSV is written already,
by :class:`servo_cosim.scenarios.output.results.CsvSink`).
"""
import hashlib
import importlib.metadata
import json
from pathlib import Path
import sys

from servo_cosim.scenarios.output.metrics import run_mode
from servo_cosim.scenarios.output.plots import write_figures
from servo_cosim.scenarios.output.results import atomic_write, write_csv, write_summary
from servo_cosim.scenarios.language.scenario import VariableRef

__all__ = ["clear_folder", "remove_partial_files", "remove_earlier_results", "write_results", "summary",
           "record_failure", "provenance", "recorded_units"]


def clear_folder(out_dir, names, echo):
    """Create ``out_dir``; remove an earlier run's files there, and every file of a run named in ``names``.

    Parameters
    ----------
    out_dir : pathlib.Path
    names : list of str
        The runs about to run.
    echo : callable
        Told which files of an earlier run were removed (one line).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    removed = remove_earlier_results(out_dir)
    if removed:
        echo(f"removed the results of an earlier run in {out_dir}/: {', '.join(removed)}")
    for name in names:  # files of an earlier run of the same name would pass for this one's
        for suffix in (".csv", ".log", ".png"):
            (out_dir / f"{name}{suffix}").unlink(missing_ok=True)
    remove_partial_files(out_dir, names)


def remove_partial_files(out_dir, names):
    """Remove the temporary files of the runs ``names`` in ``out_dir`` (a process killed while writing leaves them)."""
    for name in names:
        for suffix in (".csv", ".log", ".png"):
            for leftover in Path(out_dir).glob(f".{name}{suffix}.*.tmp"):
                leftover.unlink(missing_ok=True)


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


def summary(runs, out_dir, origin=None, warnings=None, error=None):
    """The content of ``summary.json`` (docs/cli.md#run) for runs that ran (or are still running).

    Parameters
    ----------
    runs : servo_cosim.scenarios.workflows.run.ScenarioRuns
    out_dir : pathlib.Path
        Where the runs' CSVs are (a run whose CSV is there names it).
    origin : dict, optional
        :func:`provenance` (computed when not given).
    warnings : list of str, optional
        The scenario's warnings, written last (left out when None).
    error : str, optional
        What stopped the command (e.g. a write that failed): the summary's
        ``"error"``, and the results are then incomplete.

    Returns
    -------
    dict
    """
    system, names, results = runs.system, runs.names, runs.results
    scenario, experiment = system.scenario, system.experiment
    entries = []
    for name in names:
        result = results[name]
        entry = {"name": name, "mode": run_mode(system, name), **runs.metrics[name]}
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
    content = {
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
        "complete": error is None and all(e["complete"] for e in entries),
        "wall_time": round(runs.wall_time, 3),
        "units": recorded_units(system),
        "provenance": origin if origin is not None else provenance(system),
        "runs": entries,
    }
    if warnings is not None:
        content["warnings"] = warnings
    if error is not None:
        content["error"] = error
    return content


def record_failure(runs, out_dir, origin, warnings, error):
    """Replace ``summary.json`` with one whose ``"error"`` says what stopped the command, if it can be written.

    Called as that error is raised: a summary that cannot be written either
    (the disk still full) is left as it was, ``"running"``.
    """
    try:
        write_summary(Path(out_dir) / "summary.json", summary(runs, Path(out_dir), origin, warnings, error))
    except OSError:
        pass


def write_results(runs, out_dir, origin=None, warnings=None, plots=True):
    """Write the runs' logs, the CSVs not streamed already, ``summary.json`` and (unless interrupted) the figures.

    Parameters
    ----------
    runs : servo_cosim.scenarios.workflows.run.ScenarioRuns
    out_dir : pathlib.Path
    origin, warnings
        See :func:`summary`.
    plots : bool
        Draw the figures of :mod:`servo_cosim.scenarios.output.plots` (for a scenario
        with ``[metrics]``); never after Ctrl-C, which asks for the end.

    Returns
    -------
    tuple
        ``(summary, figures)``: the content of ``summary.json`` and the paths of the figures.
    """
    for name in runs.names:
        result = runs.results[name]
        if result.data is not None and result.phase != "setup":  # a run that never stepped has no CSV
            write_csv(out_dir / f"{name}.csv", result.columns, result.data)
        if result.log:
            with atomic_write(out_dir / f"{name}.log") as handle:
                handle.write("\n".join(result.log) + "\n")
    content = summary(runs, out_dir, origin, warnings)
    write_summary(out_dir / "summary.json", content)
    figures = []
    if plots and runs.system.scenario.metrics is not None and not runs.interrupted:
        figures = write_figures(runs.system, content, runs.results, out_dir)
    return content, figures
