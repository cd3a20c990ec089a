"""Co-simulation master, scenario files and the ``servo-cosim`` command line.

A *scenario* (a TOML file, :mod:`scenarios.scenario`) names the FMUs of a
co-simulation, wires their outputs to inputs, fixes the experiment (start,
stop, communication step, ordering), the recorded variables, the metrics and
a list of *runs* that vary parameters. The *master* (:mod:`scenarios.master`)
steps one run on fmpy's ``FMU2Slave``; :mod:`scenarios.runner` runs every run
of a scenario (in parallel processes when it can), writes one CSV per run and
``summary.json``; :mod:`scenarios.metrics` and :mod:`scenarios.plots`
summarize; :mod:`scenarios.cli` is the command line.

The bundled scenarios are the ``*.toml`` files beside this module.
"""
from pathlib import Path

#: Folder of the bundled scenario files (``paper.toml`` ...) and their reference results.
BUNDLED_DIR = Path(__file__).resolve().parent


def bundled_scenarios():
    """Names of the bundled scenarios, sorted (``["load_disturbance", "paper", ...]``)."""
    return sorted(path.stem for path in BUNDLED_DIR.glob("*.toml"))
