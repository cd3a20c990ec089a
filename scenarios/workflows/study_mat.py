"""``cases.mat``: the metrics of a study's ``cases.csv`` as a MAT v4 result Dymola and OMEdit open (``sweep --mat``).

A study keeps no trajectories, so every value is a constant (``data_1`` of
:mod:`servo_cosim.scenarios.output.mat_results`) over the base experiment's
time span: ``case<N>.<run>.<metric>`` in its unit (:data:`METRIC_UNITS`) and
``case<N>.<label>`` for each numeric label of the case (an axis value, a
sample number). It is made from ``cases.csv`` as written, so both hold the
same doubles; a metric a run did not give (failed, not run) is left out.
"""
import csv
import math

import numpy as np

from servo_cosim.scenarios.output.mat_results import write_mat
from servo_cosim.scenarios.workflows.sweep import METRIC_COLUMNS

__all__ = ["METRIC_UNITS", "write_cases_mat"]

#: The unit of each metric column of ``cases.csv`` (``"1"``: a ratio).
METRIC_UNITS = {"rms_error": "rad", "max_error": "rad", "reversal_peak_error": "rad",
                "improvement_over_baseline": "1", "torque_roughness": "N.m"}


def _number(text):
    """The float a ``cases.csv`` field holds, or None (empty, or a label that is no number)."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def write_cases_mat(cases_csv, path, prepared):
    """Write ``cases.mat`` (module doc) from a study's ``cases.csv``.

    Parameters
    ----------
    cases_csv : pathlib.Path
    path : pathlib.Path
    prepared : servo_cosim.scenarios.workflows.sweep.Prepared
        The study (its axes, whether it samples, the base experiment).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    labels = [axis.name for axis in prepared.study.axes] + (["sample"] if prepared.study.sample_count else [])
    constants, units, descriptions = {}, {"time": "s"}, {"time": "Simulation time"}
    with open(cases_csv, newline="", encoding="utf-8") as stream:
        for row in csv.DictReader(stream):
            case = row["case"]
            for label in labels:
                value = _number(row.get(label))
                if value is not None:
                    constants[f"case{case}.{label}"] = value
                    descriptions[f"case{case}.{label}"] = f"case {case}: {label}"
            for column in METRIC_COLUMNS:
                value = _number(row.get(column))
                if value is not None:
                    name = f"case{case}.{row['run']}.{column}"
                    constants[name], units[name] = value, METRIC_UNITS[column]
                    descriptions[name] = f"case {case}, run {row['run']}: {column}"
    experiment = prepared.scenario.experiment
    write_mat(path, ["time"], np.array([[experiment.start], [experiment.stop]]), units, descriptions, constants)
    return path
