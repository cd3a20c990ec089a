"""Co-simulation master, scenario files and the ``servo-cosim`` command line.

A *scenario* (a TOML file, :mod:`scenarios.spec.scenario`) names the FMUs of a
co-simulation, wires their outputs to inputs, fixes the experiment (start,
stop, communication step, ordering), the recorded variables, the metrics and
a list of *runs* that vary parameters. The *master* (:mod:`scenarios.engine.master`)
steps one run on fmpy's ``FMU2Slave``; :mod:`scenarios.workflows.run` runs every run
of a scenario (in parallel processes when it can), writes one CSV per run and
``summary.json``; :mod:`scenarios.output.metrics` and :mod:`scenarios.output.plots`
summarize; :mod:`scenarios.cli.main` is the command line.

The sub-packages import one way, ``spec`` <- ``engine`` <- ``output`` <-
``workflows`` <- ``cli`` (docs/architecture.md#layers). The bundled
scenarios are the ``*.toml`` files of ``scenarios/bundled/``.
"""
from pathlib import Path

#: Folder of the bundled scenario files (``paper.toml`` ...) and their reference results.
BUNDLED_DIR = Path(__file__).resolve().parent / "bundled"


def bundled_scenarios():
    """Names of the bundled scenarios, sorted (``["load_disturbance", "paper", ...]``)."""
    return sorted(path.stem for path in BUNDLED_DIR.glob("*.toml"))
