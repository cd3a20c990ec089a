"""One case of a study, run where it is sent: in this process, a worker process or a Dask worker.

:func:`run_case` is the whole task. It receives the case's scenario bound and
checked by the parent (``--set`` values included: it is bound once) and the FMUs as
bytes, so a worker needs nothing but ``pip install servo-cosim``: no shared
file system, no build. Each worker process writes an FMU it has not seen
before into a temporary folder of its own, extracts it once and keeps it for
the next cases (keyed by the content hash of the bytes).

A case runs every chosen run of the base scenario in turn and returns plain
numbers: the tracking metrics of :func:`servo_cosim.scenarios.output.metrics.run_metrics`
and the torque roughness (:func:`torque_roughness`), with each run's status
and wall time. The same case gives the same numbers, bit for bit, wherever it
runs: the computation is the same function of the same inputs.
"""
import atexit
from dataclasses import replace
import hashlib
import os
from pathlib import Path
import shutil
import socket
import tempfile
import time

import numpy as np
from fmpy import extract

from servo_cosim.scenarios.engine.fmus import read_fmu
from servo_cosim.scenarios.engine.master import Master
from servo_cosim.scenarios.output.metrics import run_metrics, run_mode
from servo_cosim.scenarios.output.results import atomic_write

__all__ = ["run_case", "torque_roughness", "ROUGHNESS_WINDOW", "fmu_digest"]

#: Window of the moving average in the torque roughness [s].
ROUGHNESS_WINDOW = 0.02

# Per worker process: FMU digest -> (path of the .fmu, extraction folder, model description).
_FMU_CACHE = {}
_CACHE_ROOT = []


def fmu_digest(data):
    """SHA-256 of an FMU's bytes (hex)."""
    return hashlib.sha256(data).hexdigest()


def _cache_root():
    if not _CACHE_ROOT:
        root = tempfile.mkdtemp(prefix="servo-cosim-case-")
        _CACHE_ROOT.append(root)
        atexit.register(shutil.rmtree, root, True)
    return Path(_CACHE_ROOT[0])


def _fmu(digest, blobs):
    """The cached (path, folder, description) of the FMU with ``digest``, made from ``blobs`` once."""
    if digest not in _FMU_CACHE:
        path = _cache_root() / f"{digest[:16]}.fmu"
        with atomic_write(path, binary=True) as handle:
            handle.write(blobs[digest])
        folder = extract(str(path), unzipdir=str(_cache_root() / digest[:16]))
        _FMU_CACHE[digest] = (path, folder, read_fmu(path))
    return _FMU_CACHE[digest]


def torque_roughness(tau, step, window=ROUGHNESS_WINDOW):
    """RMS of the torque minus its centred moving average over ``window`` [s].

    Parameters
    ----------
    tau : numpy.ndarray
        The torque at every communication point [N.m].
    step : float
        The communication step [s].

    Returns
    -------
    float or None
        [N.m], over the samples with a whole window around them; None
        when the run is shorter than the window. Chatter (a
        torque that switches from step to step) shows here, where the RMS
        tracking error may hide it.
    """
    n = max(1, int(round(window / step)))
    if tau.size < n:
        return None
    average = np.convolve(tau, np.full(n, 1.0 / n), mode="valid")
    first = (n - 1) // 2  # centred: a smooth torque leaves only its curvature, no lag
    deviation = tau[first:first + average.size] - average
    return float(np.sqrt(np.mean(deviation * deviation)))


def run_case(task, blobs):
    """Run one case; returns a dict of plain values (picklable, JSON-ready).

    Parameters
    ----------
    task : dict
        ``system`` (the case's scenario bound by the parent, a
        :class:`servo_cosim.scenarios.language.bind.System`: its ``settings`` are the case's
        values, its ``record`` the torque at every step), ``fmus`` (component -> FMU digest), ``runs`` (names),
        ``torque`` (the recorded column), ``key`` (the case's hash).
    blobs : dict
        FMU digest -> the FMU's bytes.

    Returns
    -------
    dict
        ``key``, ``host``, ``pid`` and ``runs``: one dict per run with
        ``run``, ``mode``, ``rms_error``, ``max_error``,
        ``reversal_peak_error`` [rad], ``torque_roughness`` [N.m],
        ``status`` ("ok", "failed", "interrupted"), ``message``, ``wall_time`` [s].
    """
    fmus = {name: _fmu(digest, blobs) for name, digest in task["fmus"].items()}
    bound = task["system"]  # bound by the parent: here it only needs this process's copies of the FMUs
    system = replace(bound, components={name: replace(component, fmu_path=fmus[name][0])
                                        for name, component in bound.components.items()})
    scenario = system.scenario
    dirs = {f[0]: f[1] for f in fmus.values()}
    runs = []
    for run in task["runs"]:
        started = time.perf_counter()
        master = Master(system, run, dirs, forward=None, forward_level=5)
        result = master.run(should_stop=task.get("should_stop"))
        entry = {"run": run, "mode": run_mode(system, run), "rms_error": None, "max_error": None,
                 "reversal_peak_error": None, "torque_roughness": None}
        if result.status != "failed" and result.steps_done > 0:
            entry.update(run_metrics(result.signals, scenario.metrics))
            if task["torque"] in result.columns:
                tau = result.data[:result.steps_done + 1, result.columns.index(task["torque"])]
                entry["torque_roughness"] = torque_roughness(tau, system.experiment.step)
        entry.update({"status": result.status, "message": result.message,
                      "wall_time": round(time.perf_counter() - started, 3)})
        runs.append(entry)
        if result.status == "interrupted":
            break
    return {"key": task["key"], "host": socket.gethostname(), "pid": os.getpid(), "runs": runs}
