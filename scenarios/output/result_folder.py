"""A result folder written by ``servo-cosim run``, read back: its ``summary.json`` and its runs' CSVs.

What ``servo-cosim plot`` and ``servo-cosim compare`` read. A folder that is
no result folder (missing, no ``summary.json``, a summary that cannot be
read) is a user error: :class:`~servo_cosim.scenarios.language.errors.ScenarioError`
naming the folder and what to give instead.
"""
from dataclasses import dataclass
import json
from pathlib import Path

from servo_cosim.scenarios.language.errors import ScenarioError, closest
from servo_cosim.scenarios.output.results import read_csv

__all__ = ["ResultFolder", "open_result_folder"]


@dataclass
class ResultFolder:
    """A result folder: its path and the content of its ``summary.json``.

    Attributes
    ----------
    path : pathlib.Path
    summary : dict
    """

    path: Path
    summary: dict

    @property
    def scenario(self):
        """The scenario's name."""
        return self.summary.get("scenario")

    @property
    def units(self):
        """``"component.variable"`` (and ``"time"``) -> unit, ``""`` for none."""
        return self.summary.get("units") or {}

    @property
    def runs(self):
        """The names of the runs that have a CSV, in the summary's order."""
        return [entry["name"] for entry in self.summary.get("runs", []) if entry.get("csv")]

    def entry(self, run):
        """The ``summary.json`` entry of ``run``."""
        return next(entry for entry in self.summary["runs"] if entry["name"] == run)

    def read(self, run):
        """``(columns, data)`` of the run's CSV (:func:`~servo_cosim.scenarios.output.results.read_csv`)."""
        return read_csv(self.path / self.entry(run)["csv"])

    def check_runs(self, names, option="--runs"):
        """``names`` (None: every run with a CSV), each checked to be a run of this folder with a CSV."""
        if names is None:
            return self.runs
        for name in names:
            if name not in self.runs:
                raise ScenarioError(self.path, option, f"no run '{name}' with a CSV here{closest(name, self.runs)}; "
                                                       f"runs: {', '.join(self.runs) or 'none'}")
        return list(names)


def open_result_folder(path, option="RESULTS"):
    """Read a result folder's ``summary.json``.

    Parameters
    ----------
    path : str or pathlib.Path
    option : str
        The argument that gave it, for the message.

    Returns
    -------
    ResultFolder

    Raises
    ------
    servo_cosim.scenarios.language.errors.ScenarioError
        Not a folder, no ``summary.json`` there, or one that is not a run's summary.
    """
    path = Path(path)
    hint = "give a folder that `servo-cosim run` wrote (it holds summary.json and the runs' CSVs)"
    if not path.is_dir():
        raise ScenarioError(None, option, f"{path} is {'a file' if path.exists() else 'missing'}, not a result "
                                          f"folder; {hint}")
    file = path / "summary.json"
    try:
        summary = json.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(None, option, f"{path} has no summary.json; {hint}") from None
    except (OSError, ValueError) as error:
        raise ScenarioError(file, None, f"cannot read it ({error}); {hint}") from None
    if not isinstance(summary, dict) or not isinstance(summary.get("runs"), list):
        raise ScenarioError(file, "runs", f"no list of runs: not the summary of a run; {hint}")
    return ResultFolder(path, summary)
