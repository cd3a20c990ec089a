"""``servo-cosim sweep``: run every case of a study and write ``cases.csv``, ``study.json`` and figures.

Where the cases run (:func:`sweep`, ``executor``):

* ``jobs = 1``: in this process, one after the other;
* ``jobs = N``: ``N`` worker processes (spawn) of this computer, each given
  the FMUs' bytes once;
* ``dask = "host:port"``: the workers of an existing Dask distributed
  cluster; ``dask = "local:N"`` starts a ``LocalCluster`` of ``N``
  single-threaded worker processes. The FMUs' bytes are scattered to every
  worker once; a case is one task (:func:`servo_cosim.scenarios.workflows.cases.run_case`).

No case is lost. A worker process that dies takes its case with it: the case
is run again (Dask retries it on another worker; the local pool retries it in
a fresh process of its own), and when it fails again it is written to
``cases.csv`` with the status ``lost`` and why, never left out. Every finished
case is written at once to ``cases/<key>.json``, where ``key`` is the SHA-256
of its inputs (the resolved scenario: experiment, connections, metrics, every
value set in every run, and the FMUs' bytes); a case whose file is there is
not run again, so a study interrupted with Ctrl-C (or killed) resumes with the
missing cases only. ``cases.csv`` and ``study.json`` are rewritten whole at the
end, also after Ctrl-C (with the missing cases marked ``not run``).
"""
import copy
from dataclasses import asdict, replace
import csv
import hashlib
import io
import json
import logging
from pathlib import Path
import threading
import time

from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.output.metrics import improvement
from servo_cosim.scenarios.output.progress import Progress
from servo_cosim.scenarios.output.results import atomic_write
from servo_cosim.scenarios.language.bind import bind
from servo_cosim.scenarios.language.errors import ScenarioError, closest
from servo_cosim.scenarios.language.periods import period_warning
from servo_cosim.scenarios.language.scenario import VariableRef, load
from servo_cosim.scenarios.language.study import EXPERIMENT_VARIABLES, case_values
from servo_cosim.scenarios.workflows import cases as case_module
from servo_cosim.scenarios.workflows.processes import ProcessDied, ctrl_c_held, ctrl_c_sets, run_in_processes
from servo_cosim.scenarios.workflows.run import check_memory

__all__ = ["prepare", "sweep", "run_study", "Prepared", "check_dask_address", "CASE_FORMAT", "METRIC_COLUMNS"]

CASE_FORMAT = "servo-cosim case 1"  # part of every case key: a new format reruns every case
METRIC_COLUMNS = ("rms_error", "max_error", "reversal_peak_error", "improvement_over_baseline", "torque_roughness")


class Prepared:
    """A study's cases, bound and hashed, with the FMUs' bytes: ready to run anywhere."""

    def __init__(self, study, scenario, runs, tasks, labels, blobs, warnings):
        self.study, self.scenario, self.runs = study, scenario, runs
        self.tasks, self.labels, self.blobs, self.warnings = tasks, labels, blobs, warnings


def prepare(study, fmu_dir=None, echo=None, native=False):
    """Load the base scenario, bind every case (checking every value) and hash it.

    ``native``: every servo-cosim FMU in its native build (``<fmu_dir>/native``).

    Raises
    ------
    ScenarioError
        The base scenario, an unknown run, a case value the FMU refuses
        (named with its case and variable).
    """
    scenario = load(study.scenario, stop=study.stop, step=study.step, native=native)
    names = [run.name for run in scenario.runs]
    runs = list(study.runs) if study.runs else names
    for name in runs:
        if name not in names:
            raise ScenarioError(study.path, "runs", f"the scenario {scenario.name} has no run '{name}'"
                                                    f"{closest(name, names)}; runs: {', '.join(names)}")
    if scenario.metrics is None:
        raise ScenarioError(study.path, "scenario", f"{scenario.name} has no [metrics]; a study compares metrics")
    baseline = scenario.metrics.baseline
    if baseline and baseline not in runs:
        runs.insert(0, baseline)  # every ratio is against the case's own baseline
    torque = VariableRef(*study.torque.split(".", 1))
    if torque.component not in scenario.components:
        raise ScenarioError(study.path, "torque", f"no component '{torque.component}'"
                                                  f"{closest(torque.component, scenario.components)}")
    scenario.record, scenario.decimation = [torque], 1  # the torque at every step, nothing else
    variants = {(study.stop, study.step): scenario}  # the base scenario by (stop, step) of its experiment

    def variant(stop, step):
        if (stop, step) not in variants:
            loaded = load(study.scenario, stop=stop, step=step, native=native)  # checks it as a file would
            loaded.record, loaded.decimation = [torque], 1
            variants[(stop, step)] = loaded
        return variants[(stop, step)]
    system = load_system(scenario, fmu_dir=fmu_dir, echo=echo)
    blobs, digests = {}, {}
    for name, component in system.components.items():
        data = Path(component.fmu_path).read_bytes()
        digests[name] = case_module.fmu_digest(data)
        blobs[digests[name]] = data
    descriptions = {name: case_module._fmu(digests[name], blobs)[2] for name in system.components}
    paths = {name: component.fmu_path for name, component in system.components.items()}

    def base_value(text):
        if text in EXPERIMENT_VARIABLES:
            return getattr(scenario.experiment, text.split(".", 1)[1])
        ref = VariableRef(*text.split(".", 1))
        if ref.component not in system.components:
            raise ScenarioError(study.path, text, f"no component '{ref.component}'"
                                                  f"{closest(ref.component, system.components)}")
        if ref.variable not in system.components[ref.component].variables:
            bind(_with_settings(scenario, {text: 0.0}), paths, descriptions)  # names the closest variable
        value = system.value(runs[0], ref)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ScenarioError(study.path, text, f"a relative value needs a numeric base value; "
                                                  f"{text} has {value!r}")
        return value

    tasks, labels = [], []
    for index, (case_labels, settings, run_settings) in enumerate(case_values(study, base_value)):
        for run in run_settings:
            if run not in runs:
                raise ScenarioError(study.path, f"case {index + 1} ({_describe(case_labels)})",
                                    f"values for the run '{run}', which the study does not run"
                                    f"{closest(run, runs)}; its runs: {', '.join(runs)}")
        experiment = {name.split(".", 1)[1]: settings.pop(name) for name in EXPERIMENT_VARIABLES if name in settings}
        try:
            base = variant(experiment.get("stop", study.stop), experiment.get("step", study.step))
            case_scenario = _with_run_settings(_with_settings(base, settings), run_settings)
            case_system = bind(case_scenario, paths, descriptions)
            check_memory(case_system, runs, 1)  # a worker runs one case at a time
        except ScenarioError as error:
            raise ScenarioError(study.path, f"case {index + 1} ({_describe(case_labels)})", error.message) from None
        key = _case_key(case_system, runs, digests, study.torque)
        tasks.append({"scenario": case_scenario, "system": case_system, "fmus": digests, "runs": runs,
                      "torque": study.torque, "key": key, "index": index, "settings": dict(settings),
                      "run_settings": run_settings})
        labels.append(case_labels)
    warned = {}  # warning -> the case numbers it concerns
    for task in tasks:
        for warning in dict.fromkeys(period_warning(task["system"], run) for run in runs):
            if warning:
                warned.setdefault(warning, []).append(task["index"] + 1)
    warnings = [f"{'every case' if len(cases) == len(tasks) else 'cases ' + ', '.join(map(str, cases))}: {warning}"
                for warning, cases in warned.items()]
    return Prepared(study, scenario, runs, tasks, labels, blobs, warnings)


def _with_settings(scenario, settings):
    case = copy.copy(scenario)
    case.settings = copy.deepcopy(scenario.settings)
    for text, value in settings.items():
        component, variable = text.split(".", 1)
        case.settings.setdefault(component, {})[variable] = value
    return case


def _with_run_settings(scenario, run_settings):
    """The case with the values of single runs, which win over the case's values for their run.

    A variable that both the case and a run set moves from the case's settings (which win
    over every run's parameters) into the parameters of every run: the case's value for the
    others, the run's own for that run.
    """
    if not run_settings:
        return scenario
    case = copy.copy(scenario)
    case.__dict__.pop("_run_index", None)  # the copied index would name the old runs
    case.settings = copy.deepcopy(scenario.settings)
    moved = {}
    for text in {text for values in run_settings.values() for text in values}:
        component, variable = text.split(".", 1)
        if variable in case.settings.get(component, {}):
            moved[text] = case.settings[component].pop(variable)
            if not case.settings[component]:
                del case.settings[component]
    case.runs = []
    for run in scenario.runs:
        parameters = copy.deepcopy(run.parameters)
        for text, value in {**moved, **run_settings.get(run.name, {})}.items():
            component, variable = text.split(".", 1)
            parameters.setdefault(component, {})[variable] = value
        case.runs.append(replace(run, parameters=parameters))
    return case


def _describe(labels):
    return ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in labels.items())


def _case_key(system, runs, digests, torque):
    scenario = system.scenario
    document = {
        "format": CASE_FORMAT,
        "experiment": asdict(scenario.experiment),
        "connections": [[str(c.source), str(c.target), c.delay] for c in scenario.connections],
        "metrics": {k: str(v) if isinstance(v, VariableRef) else v for k, v in asdict(scenario.metrics).items()},
        "torque": torque,
        "fmus": digests,
        "runs": {run: {name: [[variable.name, value] for variable, value in system.values[run][name]]
                       for name in system.components} for run in runs},
    }
    return hashlib.sha256(json.dumps(document, sort_keys=True, default=str).encode()).hexdigest()


# -- executors --------------------------------------------------------------------------------------

_worker_blobs = None


def _init_worker(blobs):
    global _worker_blobs
    _worker_blobs = blobs


def _pool_task(task):
    return case_module.run_case(task, _worker_blobs)


def _lost(task, why):
    return {"key": task["key"], "host": None, "pid": None, "lost": why,
            "runs": [{"run": run, "status": "lost", "message": why} for run in task["runs"]]}


def _serial(prepared, todo, done):
    stop = threading.Event()
    with ctrl_c_sets(stop.set):
        for task in todo:
            if stop.is_set():
                raise KeyboardInterrupt
            result = case_module.run_case({**task, "should_stop": stop.is_set}, prepared.blobs)
            if any(run["status"] == "interrupted" for run in result["runs"]):
                raise KeyboardInterrupt
            done(task, result)


def _processes(prepared, todo, done, jobs):
    """The cases in worker processes; Ctrl-C (a KeyboardInterrupt here) stops them at once, the finished ones kept."""
    def finished(index, result):
        if isinstance(result, ProcessDied):
            result = _lost(todo[index], "its worker process died twice (an FMU crashed the process)")
        done(todo[index], result)
    run_in_processes(_pool_task, todo, jobs, initializer=_init_worker, initargs=(prepared.blobs,), done=finished,
                     interval=0.2)


#: The protocols of a Dask scheduler's address (``inproc`` is for one process: none a sweep can reach).
DASK_PROTOCOLS = ("tcp", "tls", "ws", "wss", "ucx")


def check_dask_address(address):
    """Refuse, before any work, a ``--dask`` value that is no address: ``local:N`` or ``[protocol://]host:port``.

    Raises
    ------
    servo_cosim.scenarios.language.errors.ScenarioError
        With the expected forms. (An address of the right form that no
        scheduler answers fails later, when the sweep connects to it.)
    """
    if address.startswith("local:"):
        count = address.split(":", 1)[1]
        if not count.isdigit() or int(count) < 1:
            raise ScenarioError(None, "--dask", f"expected local:N with N >= 1 worker processes; got {address!r}")
        return
    from distributed.comm import parse_address
    from distributed.comm.addressing import parse_host_port
    fix = "give a scheduler's address, e.g. tcp://host:8786, or local:N to start N worker processes here"
    try:
        protocol, location = parse_address(address)
        host, port = parse_host_port(location)
    except (ValueError, TypeError) as error:
        raise ScenarioError(None, "--dask", f"{address!r} is no Dask address ({error}); {fix}") from None
    if protocol not in DASK_PROTOCOLS:
        raise ScenarioError(None, "--dask", f"{address!r}: unknown protocol {protocol!r} (expected "
                                            f"{', '.join(DASK_PROTOCOLS)}); {fix}")
    if not host or not 0 < port < 65536:
        raise ScenarioError(None, "--dask", f"{address!r} needs a host and a port 1..65535; {fix}")


def _dask(prepared, todo, done, address, retries=2):
    from distributed import Client, LocalCluster, as_completed
    from distributed.client import FutureCancelledError
    cluster = None
    with ctrl_c_held():
        if address.startswith("local:"):
            cluster = LocalCluster(n_workers=int(address.split(":", 1)[1]), threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.ERROR)
            client = Client(cluster)
        else:
            try:
                client = Client(address, timeout="20s")
            except (OSError, ValueError) as error:  # unreachable (a TimeoutError is an OSError), a bad address
                raise ScenarioError(None, "--dask", f"cannot reach a Dask scheduler at {address!r} ({error}); give "
                                                    f"its address, e.g. tcp://host:8786, or local:N") from None
    try:
        blobs = client.scatter(prepared.blobs, broadcast=True)
        futures = {client.submit(case_module.run_case, task, blobs, key=f"case-{task['key'][:16]}-{task['index']}",
                                 retries=retries, pure=False): task for task in todo}
        for future in as_completed(futures):
            task = futures[future]
            try:
                done(task, future.result())
            except FutureCancelledError:
                done(task, _lost(task, "its task was cancelled by the cluster"))
            except Exception as error:  # KilledWorker: the worker died every time it ran the case
                done(task, _lost(task, f"{type(error).__name__}: {error}"))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# -- the study --------------------------------------------------------------------------------------

def sweep(prepared, out_dir, jobs=1, dask=None, plots=True, echo=None, stream=None):
    """Run the cases of a prepared study not yet in ``out_dir``; write ``cases.csv``, ``study.json``, figures.

    Returns
    -------
    dict
        The content of ``study.json`` (``interrupted`` true after Ctrl-C).
    """
    return run_study(prepared, out_dir, jobs, dask, plots, echo, stream)[0]


def run_study(prepared, out_dir, jobs=1, dask=None, plots=True, echo=None, stream=None):
    """:func:`sweep`, returning also the rows of ``cases.csv`` (as values: numbers, labels, statuses).

    Returns
    -------
    tuple
        ``(summary, rows)``: the content of ``study.json`` and a list of dicts, one per case and run.
    """
    echo = echo or (lambda line: None)
    if dask:
        check_dask_address(dask)
    out_dir = Path(out_dir)
    (out_dir / "cases").mkdir(parents=True, exist_ok=True)
    results = {}
    for task in prepared.tasks:
        path = out_dir / "cases" / f"{task['key']}.json"
        if path.is_file():
            try:
                results[task["key"]] = json.loads(path.read_text())
            except ValueError:
                path.unlink()
    todo = [task for task in prepared.tasks if task["key"] not in results]
    where = (f"on the Dask cluster {dask}" if dask else f"in {jobs} worker processes" if jobs > 1
             else "in this process")
    echo(f"{prepared.study.name}: {len(prepared.tasks)} cases x {len(prepared.runs)} runs; "
         f"{len(prepared.tasks) - len(todo)} already in {out_dir}/cases, {len(todo)} to run {where}")
    progress = Progress("sweep", len(prepared.tasks), "case", stream=stream,
                        initial=len(prepared.tasks) - len(todo))
    started = time.perf_counter()

    def done(task, result):
        results[task["key"]] = result
        if "lost" not in result and all(run["status"] == "ok" or run["status"] == "failed" for run in result["runs"]):
            with atomic_write(out_dir / "cases" / f"{task['key']}.json") as handle:
                handle.write(json.dumps(result) + "\n")
        progress.update(progress.done + 1)

    interrupted = False
    try:
        if not todo:
            pass
        elif dask:
            _dask(prepared, todo, done, dask)
        elif jobs > 1:
            _processes(prepared, todo, done, min(jobs, len(todo)))
        else:
            _serial(prepared, todo, done)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        progress.close()
    wall = time.perf_counter() - started
    rows = _rows(prepared, results)
    summary = _write_outputs(prepared, rows, out_dir, wall, interrupted, dask or f"jobs={jobs}")
    if plots and not interrupted:
        from servo_cosim.scenarios.output.study_figures import write_study_figures
        summary["figures"] = [p.name for p in write_study_figures(prepared, rows, out_dir)]
        with atomic_write(out_dir / "study.json") as handle:
            handle.write(json.dumps(summary, indent=2, default=str) + "\n")
    return summary, rows


def _rows(prepared, results):
    """The rows of ``cases.csv``: one per case and run, in case order."""
    rows = []
    baseline = prepared.scenario.metrics.baseline
    for task, labels in zip(prepared.tasks, prepared.labels):
        result = results.get(task["key"])
        entries = {run["run"]: run for run in result["runs"]} if result else {}
        base = entries.get(baseline, {}).get("rms_error")
        for run in task["runs"]:
            entry = entries.get(run, {"status": "not run", "message": "interrupted before it ran"})
            row = {"case": task["index"] + 1, **labels, "run": run, "mode": entry.get("mode")}
            for column in METRIC_COLUMNS:
                row[column] = entry.get(column)
            row["improvement_over_baseline"] = improvement(base, entry.get("rms_error")) if baseline else None
            row.update({"status": entry["status"], "wall_time": entry.get("wall_time"),
                        "message": entry.get("message", ""), "key": task["key"][:16]})
            rows.append(row)
    return rows


def _write_outputs(prepared, rows, out_dir, wall, interrupted, where):
    columns = list(dict.fromkeys(key for row in rows for key in row))
    text = io.StringIO()
    writer = csv.DictWriter(text, columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if v is None else repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    with atomic_write(out_dir / "cases.csv") as handle:
        handle.write(text.getvalue())
    statuses = {}
    for row in rows:
        statuses[row["status"]] = statuses.get(row["status"], 0) + 1
    study = prepared.study
    summary = {
        "study": study.name, "file": str(study.path), "description": study.description,
        "scenario": prepared.scenario.name, "scenario_file": str(prepared.scenario.path),
        "experiment": asdict(prepared.scenario.experiment), "runs": prepared.runs,
        "baseline": prepared.scenario.metrics.baseline,
        "axes": [asdict(axis) for axis in study.axes],
        "samples": {"count": study.sample_count, "seed": study.seed,
                    "variables": [asdict(s) for s in study.samples]},
        "cases": [{"case": t["index"] + 1, "key": t["key"], "labels": labels,
                   "settings": t["settings"], "run_settings": t["run_settings"]}
                  for t, labels in zip(prepared.tasks, prepared.labels)],
        "statuses": statuses, "where": where, "wall_time": round(wall, 3),
        "complete": not interrupted and set(statuses) <= {"ok"},
        "interrupted": interrupted, "warnings": prepared.warnings,
    }
    with atomic_write(out_dir / "study.json") as handle:
        handle.write(json.dumps(summary, indent=2, default=str) + "\n")
    return summary
