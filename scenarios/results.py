"""Result files: one CSV per run (header row, ``time`` first) and ``summary.json``."""
import json
import math
import os
from pathlib import Path

import numpy as np

__all__ = ["write_csv", "read_csv", "write_summary"]


def write_csv(path, columns, data):
    """Write recorded rows with a header row.

    Parameters
    ----------
    path : str or pathlib.Path
    columns : list of str
        ``"time"`` then ``component.variable`` names.
    data : numpy.ndarray
        Shape ``(rows, len(columns))``; NaN is written as ``nan``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # 12 significant digits: 1e-12 rad on a 1 rad position, far below any tolerance used
    np.savetxt(path, data, delimiter=",", header=",".join(columns), comments="", fmt="%.12g")


def read_csv(path):
    """Read a CSV written by :func:`write_csv`.

    Returns
    -------
    tuple
        ``(columns, data)``: list of str and a 2-D numpy array.
    """
    path = Path(path)
    with path.open() as handle:
        columns = handle.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return columns, data


def _finite_or_none(value):
    """JSON has no NaN or Infinity: write those as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite_or_none(v) for v in value]
    return value


def write_summary(path, summary):
    """Write ``summary.json`` atomically (a partial file never replaces a good one)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = path.with_suffix(".json.tmp")
    staging.write_text(json.dumps(_finite_or_none(summary), indent=2) + "\n")
    os.replace(staging, path)
