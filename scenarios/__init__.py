"""Co-simulation master, scenario files and the ``servo-cosim`` command line.

A *scenario* (a TOML file, :mod:`servo_cosim.scenarios.language.scenario`) names the FMUs of a
co-simulation, wires their outputs to inputs, fixes the experiment (start,
stop, communication step, ordering), the recorded variables, the metrics and
a list of *runs* that vary parameters. The *master* (:mod:`servo_cosim.scenarios.engine.master`)
steps one run on fmpy's ``FMU2Slave``; :mod:`servo_cosim.scenarios.workflows.run` runs every run
of a scenario (in parallel processes when it can), writes one CSV per run and
``summary.json``; :mod:`servo_cosim.scenarios.output.metrics` and :mod:`servo_cosim.scenarios.output.plots`
summarize; :mod:`servo_cosim.scenarios.cli.main` is the command line.

The sub-packages import one way, ``language`` <- ``engine`` <- ``output`` <-
``workflows`` <- ``cli`` (docs/architecture.md#layers). The bundled
scenarios are the ``*.toml`` files of ``scenarios/bundled/``.
"""
from pathlib import Path

#: Folder of the bundled scenario files (``paper.toml`` ...) and their reference results.
BUNDLED_DIR = Path(__file__).resolve().parent / "bundled"


def bundled_scenarios():
    """Names of the bundled scenarios, sorted (``["load_disturbance", "paper", ...]``)."""
    return sorted(path.stem for path in BUNDLED_DIR.glob("*.toml"))
