"""``servo-cosim sweep``: run every case of a study and write ``cases.csv``, ``study.json`` and figures.

Where the cases run (:func:`sweep`, ``executor``):

* ``jobs = 1``: in this process, one after the other;
* ``jobs = N``: ``N`` worker processes (spawn) of this computer, each given
  the FMUs' bytes once;
* ``dask = "host:port"``: the workers of an existing Dask distributed
  cluster; ``dask = "local:N"`` starts a ``LocalCluster`` of ``N``
  single-threaded worker processes. The FMUs' bytes are scattered to every
  worker once; a case is one task (:func:`servo_cosim.scenarios.workflows.cases.run_case`).

A study is a stream: its cases are made, bound and hashed one at a time as
the workers need them (a few per worker in flight), and each result goes to
its case file and to ``cases.csv`` as it comes, so a study of a million cases
holds a few at a time and shows progress from its first case. Before anything
runs, every value of every axis is bound once (:func:`prepare`).

No case is lost. A worker process that dies takes its case with it: the case
is run again (Dask retries it on another worker; the local pool retries it in
a fresh process of its own), and when it fails again it is written to
``cases.csv`` with the status ``lost`` and why, never left out. A Dask
cluster that loses every worker is waited for (:data:`WORKER_WAIT`), its
cases sent again. Every finished case is written at once to
``cases/<key>.json``, where ``key`` is the SHA-256 of its inputs (the resolved
scenario: experiment, connections, metrics, every value set in every run, and
the FMUs' bytes); a case whose file holds a finished result of that case is
not run again, so a study interrupted with Ctrl-C (or killed) resumes with the
missing cases only. ``cases.csv`` and ``study.json`` are made whole at the
end, also after Ctrl-C (with the missing cases marked ``not run``); a write
that fails stops the sweep with one line (:class:`SweepWriteFailed`).
"""
import copy
from dataclasses import asdict, replace
import csv
import errno
import hashlib
import itertools
import json
import os
import tempfile
import logging
from pathlib import Path
import threading
import time

from servo_cosim.fmu_src import PLAIN_FILE_MODE
from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.output.metrics import improvement
from servo_cosim.scenarios.output.progress import Progress
from servo_cosim.scenarios.output.results import atomic_write, claim_output_folder
from servo_cosim.scenarios.language.bind import bind
from servo_cosim.scenarios.language.errors import ScenarioError, closest
from servo_cosim.scenarios.language.periods import period_warning
from servo_cosim.scenarios.language.scenario import VariableRef, load
from servo_cosim.scenarios.language.study import EXPERIMENT_VARIABLES, case_count, case_values
from servo_cosim.scenarios.workflows import cases as case_module
from servo_cosim.scenarios.workflows.processes import ProcessDied, ctrl_c_held, ctrl_c_sets, run_in_processes
from servo_cosim.scenarios.workflows.run import check_memory

__all__ = ["prepare", "sweep", "run_study", "read_rows", "Prepared", "check_dask_address", "check_workers",
           "SweepWriteFailed", "ClusterLost", "CASE_FORMAT", "METRIC_COLUMNS", "MAX_WORKERS", "WORKER_WAIT"]

CASE_FORMAT = "servo-cosim case 1"  # part of every case key: a new format reruns every case
METRIC_COLUMNS = ("rms_error", "max_error", "reversal_peak_error", "improvement_over_baseline", "torque_roughness")


class Prepared:
    """A study ready to run anywhere: its base scenario, the FMUs' bytes, and its cases made one at a time.

    Attributes
    ----------
    count : int
        The number of cases.
    warnings : list of str
        The warnings found up front (on the cases that hold each axis value once).
    """

    def __init__(self, study, scenario, runs, count, blobs, warnings, make_task):
        self.study, self.scenario, self.runs, self.count = study, scenario, runs, count
        self.blobs, self.warnings, self._make_task = blobs, warnings, make_task

    def values(self, start=0):
        """The cases' values from case ``start`` on: ``(index, labels, settings, run_settings)`` each (a generator)."""
        cases = case_values(self.study, self._make_task.base_value)
        for index, (labels, settings, run_settings) in enumerate(itertools.islice(cases, start, None), start):
            yield index, labels, settings, run_settings

    def task(self, index, labels, settings, run_settings):
        """Case ``index`` bound, checked and hashed: the task a worker runs.

        Raises
        ------
        ScenarioError
            A value the FMU refuses, named with its case and variable.
        """
        return self._make_task(index, labels, settings, run_settings)

    def cases(self):
        """Every case's task, in case order, each bound when it is asked for (a generator)."""
        return (self.task(*values) for values in self.values())


def prepare(study, fmu_dir=None, echo=None, native=False):
    """Load the base scenario and the FMUs; check the study's values; make its cases on demand.

    The cases are made, bound and hashed one at a time as they run
    (:meth:`Prepared.cases`): a study of a million cases holds a few at a
    time. Before that, every value of every axis is checked once, bound in
    the case that has it and the first value of every other axis: a value
    the FMU refuses fails here, before anything runs (a random draw the FMU
    refuses fails its own case when it comes).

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
    system = load_system(scenario, fmu_dir=fmu_dir, echo=echo)
    blobs, digests = {}, {}
    for name, component in system.components.items():
        data = Path(component.fmu_path).read_bytes()
        digests[name] = case_module.fmu_digest(data)
        blobs[digests[name]] = data
    descriptions = {name: case_module._fmu(digests[name], blobs)[2] for name in system.components}
    paths = {name: component.fmu_path for name, component in system.components.items()}
    make_task = _CaseMaker(study, scenario, system, runs, digests, paths, descriptions, native)
    warned = {}  # warning -> the axis values it concerns
    probes = list(_probe_points(study))
    for point in probes:
        labels, settings, run_settings = _point_values(study, point, make_task.base_value)
        task = make_task(_point_index(study, point), labels, settings, run_settings)
        for warning in dict.fromkeys(period_warning(task["system"], run) for run in runs):
            if warning:
                warned.setdefault(warning, []).append(_describe(labels))
    warnings = [f"{'every case' if len(where) == len(probes) else 'cases with ' + '; '.join(where)}: {warning}"
                for warning, where in warned.items()]
    return Prepared(study, scenario, runs, case_count(study), blobs, warnings, make_task)


class _CaseMaker:
    """Binds and hashes one case of a study (callable: ``(index, labels, settings, run_settings)`` -> task)."""

    def __init__(self, study, scenario, system, runs, digests, paths, descriptions, native=False):
        self.study, self.scenario, self.system, self.runs = study, scenario, system, runs
        self.native = native  # every servo-cosim FMU in its native build
        self.digests, self.paths, self.descriptions = digests, paths, descriptions
        self.variants = {(study.stop, study.step): scenario}  # the base scenario by (stop, step) of its experiment

    def variant(self, stop, step):
        """The base scenario with the experiment's stop and step [s], loaded (and checked) once."""
        if (stop, step) not in self.variants:
            loaded = load(self.study.scenario, stop=stop, step=step, native=self.native)  # checked as a file would be
            loaded.record, loaded.decimation = self.scenario.record, 1
            self.variants[(stop, step)] = loaded
        return self.variants[(stop, step)]

    def base_value(self, text):
        """The base scenario's value of ``component.variable`` (or ``experiment.stop``/``step``), for relative values."""
        study, scenario, system = self.study, self.scenario, self.system
        if text in EXPERIMENT_VARIABLES:
            return getattr(scenario.experiment, text.split(".", 1)[1])
        ref = VariableRef(*text.split(".", 1))
        if ref.component not in system.components:
            raise ScenarioError(study.path, text, f"no component '{ref.component}'"
                                                  f"{closest(ref.component, system.components)}")
        if ref.variable not in system.components[ref.component].variables:
            bind(_with_settings(scenario, {text: 0.0}), self.paths, self.descriptions)  # names the closest variable
        value = system.value(self.runs[0], ref)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ScenarioError(study.path, text, f"a relative value needs a numeric base value; "
                                                  f"{text} has {value!r}")
        return value

    def __call__(self, index, case_labels, settings, run_settings):
        study, runs = self.study, self.runs
        settings = dict(settings)
        where = f"case {index + 1} ({_describe(case_labels)})"
        for run in run_settings:
            if run not in runs:
                raise ScenarioError(study.path, where, f"values for the run '{run}', which the study does not run"
                                                       f"{closest(run, runs)}; its runs: {', '.join(runs)}")
        experiment = {name.split(".", 1)[1]: settings.pop(name) for name in EXPERIMENT_VARIABLES if name in settings}
        try:
            base = self.variant(experiment.get("stop", study.stop), experiment.get("step", study.step))
            case_scenario = _with_run_settings(_with_settings(base, settings), run_settings)
            case_system = bind(case_scenario, self.paths, self.descriptions)
            check_memory(case_system, runs, 1)  # a worker runs one case at a time
        except ScenarioError as error:
            raise ScenarioError(study.path, where, error.message) from None
        key = _case_key(case_system, runs, self.digests, study.torque)
        return {"scenario": case_scenario, "system": case_system, "fmus": self.digests, "runs": runs,
                "torque": study.torque, "key": key, "index": index, "labels": case_labels,
                "settings": dict(settings), "run_settings": run_settings}


def _probe_points(study):
    """The grid points that hold every value of every axis once: the first point, then one axis moved at a time."""
    yield tuple(0 for _ in study.axes)
    for number, axis in enumerate(study.axes):
        for position in range(1, len(axis.values)):
            yield tuple(position if other == number else 0 for other in range(len(study.axes)))


def _point_index(study, point):
    """The index of the first case (the first draw) of a grid point (positions of its axes' values)."""
    index = 0
    for axis, position in zip(study.axes, point):
        index = index * len(axis.values) + position
    return index * max(1, study.sample_count)


def _point_values(study, point, base_value):
    """``(labels, settings, run_settings)`` of the grid point ``point``, without draws: what it checks up front."""
    probe = replace(study, axes=[replace(axis, values=[axis.values[position]])
                                 for axis, position in zip(study.axes, point)], samples=[], sample_count=0)
    return next(iter(case_values(probe, base_value)))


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
#
# Each executor takes the cases still to run as an iterator (made as they are needed) and calls
# ``done(task, result)`` as each ends; ``stop`` (a threading.Event) set by Ctrl-C or a failed write
# makes it start no more cases.

#: Cases in flight per worker: enough to keep each busy while results come back, few enough to hold.
IN_FLIGHT_PER_WORKER = 4
#: The most worker processes (``--jobs``) or ``local:N`` Dask workers of one sweep.
MAX_WORKERS = 256
#: [s] a sweep waits for a Dask cluster that lost every worker to have one again.
WORKER_WAIT = 60.0
#: How often a case may go back to the queue because the cluster lost its workers (then it is lost).
CLUSTER_LOSSES = 3

_worker_blobs = None


def _init_worker(blobs):
    global _worker_blobs
    _worker_blobs = blobs


def _pool_task(task):
    return case_module.run_case(task, _worker_blobs)


def _lost(task, why):
    return {"key": task["key"], "host": None, "pid": None, "lost": why,
            "runs": [{"run": run, "status": "lost", "message": why} for run in task["runs"]]}


def _serial(prepared, todo, done, stop):
    with ctrl_c_sets(stop.set):
        for task in todo:
            if stop.is_set():
                break
            result = case_module.run_case({**task, "should_stop": stop.is_set}, prepared.blobs)
            if any(run["status"] == "interrupted" for run in result["runs"]):
                break
            done(task, result)


def _processes(prepared, todo, done, stop, jobs):
    """The cases in worker processes; Ctrl-C (a KeyboardInterrupt here) stops them at once, the finished ones kept."""
    running = {}  # index in the stream -> task, for the tasks handed to the pool

    def tasks():
        for index, task in enumerate(todo):
            running[index] = task
            yield task

    def finished(index, result):
        task = running.pop(index)
        if isinstance(result, ProcessDied):
            result = _lost(task, "its worker process died twice (an FMU crashed the process)")
        done(task, result)
    with ctrl_c_sets(stop.set):
        run_in_processes(_pool_task, tasks(), jobs, initializer=_init_worker, initargs=(prepared.blobs,),
                         done=finished, stop=stop.is_set, interval=0.2, window=IN_FLIGHT_PER_WORKER * jobs)


class ClusterLost(Exception):
    """The Dask cluster has had no worker for :data:`WORKER_WAIT` seconds: the sweep stops, its cases kept."""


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
        if not count.isdigit() or not 1 <= int(count) <= MAX_WORKERS:
            raise ScenarioError(None, "--dask", f"expected local:N with N from 1 to {MAX_WORKERS} worker processes; "
                                                f"got {address!r}")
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


def _dask(prepared, todo, done, stop, address, retries=2):
    """The cases on a Dask cluster, at most a few per worker in flight.

    A case whose worker died is retried by Dask (``retries``); a worker that
    dies every time it runs the case makes it ``lost``. A cluster that loses
    every worker loses the FMUs' bytes scattered to them and cancels the cases
    in flight: those go back to the queue, the sweep waits up to
    :data:`WORKER_WAIT` seconds for a worker, scatters the bytes again and goes
    on; with no worker by then it raises :class:`ClusterLost` (the cases not
    run stay for a resume).
    """
    from distributed import Client, LocalCluster, as_completed
    from distributed import KilledWorker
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
        blobs = [None]
        requeued, losses = [], {}  # cases cancelled by a cluster that lost its workers; times per case

        def workers():
            return max(1, len(client.scheduler_info()["workers"]))

        def scatter():
            _wait_for_workers(client, address)
            # new keys each time: a key the cluster lost stays cancelled for this client
            blobs[0] = client.scatter(prepared.blobs, broadcast=True, hash=False)

        def submit(task):  # a key of its own each time: a key the cluster cancelled stays cancelled here
            key = f"case-{task['key'][:16]}-{task['index']}-{losses.get(task['key'], 0)}"
            return client.submit(case_module.run_case, task, blobs[0], key=key, retries=retries, pure=False)
        scatter()
        stream = iter(todo)
        futures, completed = {}, as_completed()

        def fill():
            limit = IN_FLIGHT_PER_WORKER * workers()
            while len(futures) < limit and not stop.is_set():
                task = requeued.pop(0) if requeued else next(stream, None)
                if task is None:
                    return
                future = submit(task)
                futures[future] = task
                completed.add(future)
        fill()
        for future in completed:
            task = futures.pop(future)
            try:
                done(task, future.result())
            except KilledWorker as error:  # the worker died every time it ran the case: the case's own doing
                done(task, _lost(task, f"{type(error).__name__}: {error}"))
            except (FutureCancelledError, Exception) as error:  # the cluster lost it (its workers, the FMUs' bytes)
                losses[task["key"]] = losses.get(task["key"], 0) + 1
                if losses[task["key"]] > CLUSTER_LOSSES:
                    done(task, _lost(task, f"the cluster lost it {CLUSTER_LOSSES + 1} times, the last: "
                                           f"{type(error).__name__}: {error}"))
                else:
                    requeued.append(task)
            if requeued and futures:
                continue  # the other cases in flight go the same way: send again once they are back
            if requeued:
                scatter()  # the workers that had the FMUs' bytes are gone
            fill()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _wait_for_workers(client, address):
    """Wait up to :data:`WORKER_WAIT` seconds for the cluster to have a worker; else :class:`ClusterLost`."""
    try:
        client.wait_for_workers(1, timeout=WORKER_WAIT)
    except TimeoutError:
        raise ClusterLost(f"the Dask cluster {address} has no worker (none came within {WORKER_WAIT:g} s); the cases "
                          f"not run are kept for a resume: run the same command again once it has workers") from None


# -- the study --------------------------------------------------------------------------------------

#: The statuses of a finished case's runs: a case file holds these only.
FINISHED = ("ok", "failed")
#: [s] between two progress lines at least (in a log), however slowly the cases go.
PROGRESS_EVERY = 10.0


class SweepWriteFailed(OSError):
    """A file of the sweep could not be written (a full disk, a folder gone or not writable): one line."""

    def __str__(self):
        return self.strerror


def sweep(prepared, out_dir, jobs=1, dask=None, plots=True, echo=None, stream=None):
    """Run the cases of a prepared study not yet in ``out_dir``; write ``cases.csv``, ``study.json``, figures.

    Returns
    -------
    dict
        The content of ``study.json`` (``interrupted`` true after Ctrl-C).

    Raises
    ------
    SweepWriteFailed
        A write failed: the sweep stopped, its finished cases kept in
        ``cases/``; ``study.json`` says so when it could be written.
    ClusterLost
        The Dask cluster had no worker for :data:`WORKER_WAIT` seconds (``study.json`` says so).
    """
    return run_study(prepared, out_dir, jobs, dask, plots, echo, stream, rows=plots)[0]


def check_workers(jobs, dask, option="--jobs"):
    """Refuse more than :data:`MAX_WORKERS` worker processes (``jobs``, ``local:N``) and a bad ``dask`` address."""
    if dask:
        check_dask_address(dask)
    elif not 1 <= jobs <= MAX_WORKERS:
        raise ScenarioError(None, option, f"{jobs} worker processes; give 1 to {MAX_WORKERS}")


def run_study(prepared, out_dir, jobs=1, dask=None, plots=True, echo=None, stream=None, rows=True):
    """:func:`sweep`, returning also the rows of ``cases.csv`` (as values: numbers, labels, statuses).

    The cases are made as they run and each result goes to its case file and
    to ``cases.csv`` as it comes (in case order), so memory holds the cases in
    flight, not the study. A case file already in ``cases/`` is kept when it
    is a finished result of its case (its key, its runs, their statuses and
    metrics); any other (empty, ``null``, cut short, of another case) is run
    again and counted in ``study.json`` (``"case_files"``).

    Parameters
    ----------
    rows : bool
        Read the rows back from ``cases.csv`` at the end (False: ``rows`` is None).

    Returns
    -------
    tuple
        ``(summary, rows)``: the content of ``study.json`` and a list of dicts, one per case and run.
    """
    echo = echo or (lambda line: None)
    check_workers(jobs, dask)
    with claim_output_folder(out_dir):  # one command at a time writes there
        return _run_study_held(prepared, Path(out_dir), jobs, dask, plots, echo, stream, rows)


def _remove_leftovers(out_dir):
    """Remove the temporary files (``.<file>.*.tmp``) a killed sweep left in ``out_dir`` and its ``cases/``.

    Safe only while the folder is held: no other command can be writing them.
    """
    for folder in (out_dir, out_dir / "cases"):
        for leftover in folder.glob(".*.tmp"):
            leftover.unlink(missing_ok=True)


def _run_study_held(prepared, out_dir, jobs, dask, plots, echo, stream, rows):
    """:func:`run_study` in the folder it holds."""
    _remove_leftovers(out_dir)
    cases_dir = out_dir / "cases"
    try:
        cases_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise SweepWriteFailed(error.errno, _write_error(cases_dir, error)) from None
    where = (f"on the Dask cluster {dask}" if dask else f"in {jobs} worker processes" if jobs > 1
             else "in this process")
    echo(f"{prepared.study.name}: {prepared.count} cases x {len(prepared.runs)} runs {where}; the finished cases "
         f"in {cases_dir} are kept")
    progress = Progress("sweep", prepared.count, "case", stream=stream, every=PROGRESS_EVERY)
    outputs = _Outputs(prepared, out_dir)
    stop, failure = threading.Event(), []  # failure: the one line of the first write that failed
    counts = {"kept": 0, "invalid": 0, "run": 0}
    started = time.perf_counter()

    def fail(path, error):
        if not failure:
            failure.append(_write_error(path, error))
        stop.set()

    def record(task, result):
        if not failure:
            try:
                outputs.add(task, result)
            except OSError as error:
                fail(out_dir / "cases.csv", error)

    def done(task, result):
        counts["run"] += 1
        if "lost" not in result and all(run["status"] in FINISHED for run in result["runs"]) and not failure:
            path = cases_dir / f"{task['key']}.json"
            try:
                with atomic_write(path) as handle:
                    handle.write(json.dumps(result) + "\n")
            except OSError as error:
                fail(path, error)
        record(task, result)
        progress.update(progress.done + 1)

    def todo():
        """The cases to run, made one at a time; those with a finished result in ``cases/`` are recorded."""
        for index, labels, settings, run_settings in prepared.values():
            if stop.is_set():
                return
            try:
                task = prepared.task(index, labels, settings, run_settings)
            except ScenarioError as error:  # a random draw the FMU refuses: that case fails, the others run
                record(_unbound(prepared, index, labels, settings, run_settings), _refused(prepared, error))
                progress.update(progress.done + 1)
                continue
            found, stored, valid = _stored(cases_dir / f"{task['key']}.json", task)
            counts["invalid"] += found and not valid
            if valid:
                counts["kept"] += 1
                record(task, stored)
                progress.skip()
                continue
            yield task

    interrupted, lost_cluster = False, None
    try:
        if dask:
            _dask(prepared, todo(), done, stop, dask)
        elif jobs > 1:
            _processes(prepared, todo(), done, stop, jobs)
        else:
            _serial(prepared, todo(), done, stop)
    except KeyboardInterrupt:
        interrupted = True
    except ClusterLost as error:
        lost_cluster = str(error)
    except OSError as error:  # a case's own files (its FMUs written in a worker's temporary folder)
        fail(error.filename or out_dir, error)
    except BaseException:  # a bug: no temporary file stays behind
        outputs.discard()
        raise
    finally:
        progress.close()
    interrupted = interrupted or (stop.is_set() and not failure)
    wall = time.perf_counter() - started
    error = failure[0] if failure else lost_cluster
    summary = _summary(prepared, outputs, counts, wall, interrupted, error, dask or f"jobs={jobs}")
    if failure:
        outputs.discard()
        _write_summary_alone(out_dir, summary)
        raise SweepWriteFailed(errno.EIO, failure[0])
    try:
        outputs.close(summary)
        if plots and not interrupted and error is None:
            from servo_cosim.scenarios.output.study_figures import write_study_figures
            summary["figures"] = [p.name for p in write_study_figures(prepared, read_rows(out_dir, prepared), out_dir)]
            outputs.write_study(summary)
    except OSError as write_error:
        summary["error"] = _write_error(getattr(write_error, "filename", None) or out_dir, write_error)
        outputs.discard()  # their room first: study.json may fit then
        _write_summary_alone(out_dir, summary)
        raise SweepWriteFailed(write_error.errno, summary["error"]) from None
    finally:
        outputs.discard()
    if lost_cluster:
        raise ClusterLost(lost_cluster)
    return summary, (read_rows(out_dir, prepared) if rows else None)


def _write_error(path, error):
    """One line: which file could not be written, why, and what to do."""
    why = error.strerror or str(error)
    return (f"cannot write {path}: {why}; the sweep stopped and its finished cases are kept in their case files: "
            f"make room (or give --out a folder you can write) and run the same command again")


def _write_summary_alone(out_dir, summary):
    """``study.json`` without its list of cases, saying what went wrong; nothing when even that cannot be written."""
    try:
        with atomic_write(out_dir / "study.json") as handle:
            handle.write(json.dumps({**summary, "cases": None}, indent=2, default=str) + "\n")
    except OSError:
        pass  # the disk is full or the folder gone: the error line says what happened


def _stored(path, task):
    """``(found, result, valid)``: is there a case file for ``task``, its content, and is it a finished result of it.

    A finished result has the case's key and one entry per run of the case, in order, each
    ``ok`` or ``failed`` with numbers (or nothing) as metrics.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return False, None, False
    except (OSError, UnicodeDecodeError):  # unreadable: run again (its new result replaces it)
        return True, None, False
    try:
        result = json.loads(text)
    except ValueError:
        return True, None, False
    return True, result, _is_result(result, task)


def _is_result(result, task):
    if not isinstance(result, dict) or result.get("key") != task["key"] or "lost" in result:
        return False
    runs = result.get("runs")
    if not isinstance(runs, list) or [entry.get("run") if isinstance(entry, dict) else None
                                      for entry in runs] != list(task["runs"]):
        return False
    for entry in runs:
        if entry.get("status") not in FINISHED or not isinstance(entry.get("message", ""), str):
            return False
        for name in (*METRIC_COLUMNS, "wall_time"):
            value = entry.get(name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
                return False
        if isinstance(entry.get("mode"), bool) or not isinstance(entry.get("mode"), (int, str, type(None))):
            return False
    return True


def _unbound(prepared, index, labels, settings, run_settings):
    """The task of a case that was not bound (its values refused, or not reached): what its rows need."""
    return {"key": "", "index": index, "labels": labels, "runs": prepared.runs, "settings": dict(settings),
            "run_settings": run_settings}


def _refused(prepared, error):
    message = f"its values are refused: {error.message}"
    return {"key": "", "runs": [{"run": run, "status": "failed", "message": message} for run in prepared.runs]}


class _Outputs:
    """``cases.csv`` and the cases of ``study.json``, written as the results come, in case order.

    Both go to temporary files in the output folder: :meth:`close` makes them
    ``cases.csv`` and ``study.json``, :meth:`discard` removes them (a failed
    write leaves no partial file behind). A result that comes before those of
    earlier cases waits in memory until they come.
    """

    def __init__(self, prepared, out_dir):
        self.prepared, self.out_dir = prepared, Path(out_dir)
        self.waiting = {}  # index -> (task, result), come before an earlier case's
        self.next = 0  # the first case not written yet
        self.statuses = {}
        self.csv = self.writer = self.cases = None
        self.warnings = {}  # warning -> cases

    def _open(self):
        self.csv = tempfile.NamedTemporaryFile("w", dir=self.out_dir, prefix=".cases.csv.", suffix=".tmp",
                                               delete=False, encoding="utf-8", newline="")
        self.cases = tempfile.NamedTemporaryFile("w", dir=self.out_dir, prefix=".study.json.", suffix=".tmp",
                                                 delete=False, encoding="utf-8", newline="\n")
        os.chmod(self.csv.name, PLAIN_FILE_MODE)  # it becomes cases.csv (a temporary file is private)

    def add(self, task, result):
        """Write the rows of this case (and of the later ones that waited for it) once every earlier one is in."""
        if self.csv is None:
            self._open()
        self.waiting[task["index"]] = (task, result)
        while self.next in self.waiting:
            self._write(*self.waiting.pop(self.next))
            self.next += 1

    def _write(self, task, result):
        rows = _case_rows(self.prepared, task, result)
        if self.writer is None:
            self.writer = csv.DictWriter(self.csv, list(rows[0]), lineterminator="\n")
            self.writer.writeheader()
        for row in rows:
            self.statuses[row["status"]] = self.statuses.get(row["status"], 0) + 1
            self.writer.writerow({k: ("" if v is None else repr(v) if isinstance(v, float) else v)
                                  for k, v in row.items()})
        entry = {"case": task["index"] + 1, "key": task["key"] or None, "labels": task["labels"],
                 "settings": task["settings"], "run_settings": task["run_settings"]}
        # one line per case (the C encoder: a million cases take seconds, not minutes)
        self.cases.write((",\n    " if task["index"] else "    ") + json.dumps(entry, default=str))
        if "system" in task:
            for run in self.prepared.runs:
                warning = period_warning(task["system"], run)
                if warning:
                    self.warnings.setdefault(warning, []).append(task["index"] + 1)

    def finish(self):
        """Write the rows of the cases still missing: those that came, and the others as ``not run``."""
        if self.csv is None:
            self._open()
        for index, labels, settings, run_settings in self.prepared.values(self.next):
            task, result = self.waiting.pop(index, (None, None))
            self._write(task or _unbound(self.prepared, index, labels, settings, run_settings), result)
        self.next = self.prepared.count

    def close(self, summary):
        """Make ``cases.csv`` of the rows and write ``study.json`` (:meth:`write_study`)."""
        self.finish()
        for handle, name in ((self.csv, "cases.csv"), (self.cases, "study.json")):
            try:
                handle.close()  # writes the buffered rest: a full disk may refuse it only now
            except OSError as error:
                raise OSError(error.errno, error.strerror, str(self.out_dir / name)) from None
        summary["statuses"] = dict(self.statuses)
        summary["warnings"] = self.warning_lines()
        summary["complete"] = summary["complete"] and set(self.statuses) <= {"ok"}
        os.replace(self.csv.name, self.out_dir / "cases.csv")
        self.write_study(summary)

    def write_study(self, summary):
        """``study.json``: ``summary`` with every case's entry (streamed from the temporary file)."""
        text = json.dumps({**summary, "cases": "\0"}, indent=2, default=str)
        head, _, tail = text.partition('"cases": "\\u0000"')  # a quote inside a value is escaped: one match
        head += '"cases": '
        with atomic_write(self.out_dir / "study.json") as handle, \
                open(self.cases.name, encoding="utf-8") as cases:
            handle.write(head + ("[\n" if self.prepared.count else "["))
            while block := cases.read(1 << 20):
                handle.write(block)
            handle.write(("\n  ]" if self.prepared.count else "]") + tail + "\n")

    def warning_lines(self):
        lines = []
        for warning, cases in self.warnings.items():
            where = ("every case" if len(cases) == self.prepared.count else
                     "cases " + ", ".join(map(str, cases[:20])) + (f" and {len(cases) - 20} more" if len(cases) > 20
                                                                   else ""))
            lines.append(f"{where}: {warning}")
        return lines

    def discard(self):
        """Remove the temporary files (nothing of them is published), also when their last block cannot be written."""
        for handle in (self.csv, self.cases):
            if handle is not None:
                try:
                    handle.close()
                except OSError:  # a full disk refuses the buffered rest: the file goes anyway
                    pass
                Path(handle.name).unlink(missing_ok=True)


def _case_rows(prepared, task, result):
    """The rows of one case in ``cases.csv``: one per run (``result`` None: not run)."""
    rows = []
    baseline = prepared.scenario.metrics.baseline
    entries = {run["run"]: run for run in result["runs"]} if result else {}
    base = entries.get(baseline, {}).get("rms_error")
    for run in task["runs"]:
        entry = entries.get(run, {"status": "not run", "message": "interrupted before it ran"})
        row = {"case": task["index"] + 1, **task["labels"], "run": run, "mode": entry.get("mode")}
        for column in METRIC_COLUMNS:
            row[column] = entry.get(column)
        row["improvement_over_baseline"] = improvement(base, entry.get("rms_error")) if baseline else None
        row.update({"status": entry["status"], "wall_time": entry.get("wall_time"),
                    "message": entry.get("message", ""), "key": task["key"][:16]})
        rows.append(row)
    return rows


def read_rows(out_dir, prepared):
    """The rows of ``out_dir/cases.csv`` as values: numbers as numbers, labels as the study wrote them."""
    labels = {axis.name: {_csv_text(value): value for value in axis.values} for axis in prepared.study.axes}
    numbers = {*METRIC_COLUMNS, "wall_time", *(entry.variable for entry in prepared.study.samples)}
    rows = []
    with open(Path(out_dir) / "cases.csv", newline="", encoding="utf-8") as stream:
        for text in csv.DictReader(stream):
            row = {}
            for name, value in text.items():
                if name in ("case", "sample"):
                    row[name] = int(value)
                elif name in labels:
                    row[name] = labels[name][value]
                elif name in numbers or name == "mode":
                    row[name] = None if value == "" else value if name == "mode" else float(value)
                else:
                    row[name] = value
            rows.append(row)
    return rows


def _csv_text(value):
    return repr(value) if isinstance(value, float) else str(value)


def _summary(prepared, outputs, counts, wall, interrupted, error, where):
    study = prepared.study
    return {
        "study": study.name, "file": str(study.path), "description": study.description,
        "scenario": prepared.scenario.name, "scenario_file": str(prepared.scenario.path),
        "experiment": asdict(prepared.scenario.experiment), "runs": prepared.runs,
        "baseline": prepared.scenario.metrics.baseline,
        "axes": [asdict(axis) for axis in study.axes],
        "samples": {"count": study.sample_count, "seed": study.seed,
                    "variables": [asdict(s) for s in study.samples]},
        "cases": None,
        "statuses": dict(outputs.statuses), "where": where, "wall_time": round(wall, 3),
        "complete": not interrupted and error is None,
        "interrupted": interrupted, "warnings": outputs.warning_lines(),
        "case_files": {"kept": counts["kept"], "invalid_run_again": counts["invalid"], "run": counts["run"]},
        "error": error,
    }
