"""Regenerate the committed reference results ``scenarios/<name>_ref.csv``.

Usage (from the project root, after a change that is meant to alter results)::

    python -m scenarios.workflows.reference            # every bundled scenario
    python -m scenarios.workflows.reference paper step

Each reference is the principal run of a bundled scenario over a short window
(:data:`WINDOWS`: stop time and decimation), stepped by the master with the
FMUs in ``dist/`` (built first when stale). ``tests/test_scenario_reference.py``
runs the same window and compares.
"""
import argparse

from scenarios import BUNDLED_DIR, bundled_scenarios
from scenarios.engine.fmus import load_system
from scenarios.engine.master import simulate
from scenarios.output.results import write_csv
from scenarios.spec.scenario import load

__all__ = ["WINDOWS", "reference_path", "reference_result", "main"]

#: Scenario -> (stop time [s], decimation) of its reference window.
WINDOWS = {
    "paper": (2.0, 20),             # start-up from z0 and the first break-away
    "reversal": (2.6, 10),          # through the reversal at t = 2.25 s
    "step": (1.0, 10),              # the step at t = 0.2 s and the stall
    "load_disturbance": (2.5, 10),  # the load's first peak (t = 1 s) and zero crossing (t = 2 s)
}


def reference_path(name):
    """``scenarios/<name>_ref.csv``."""
    return BUNDLED_DIR / f"{name}_ref.csv"


def reference_result(name):
    """Run the reference window of a bundled scenario.

    Returns
    -------
    scenarios.engine.master.RunResult
        Of the principal run, recorded with the window's decimation.
    """
    stop, decimation = WINDOWS[name]
    scenario = load(name, stop=stop)
    scenario.decimation = decimation
    result = simulate(load_system(scenario), scenario.principal_run)
    if result.status != "ok":
        raise RuntimeError(f"{name}: {result.message}")
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"default: {', '.join(WINDOWS)}")
    names = parser.parse_args(argv).names or list(WINDOWS)
    unknown = [n for n in names if n not in WINDOWS]
    if unknown:
        parser.error(f"no reference window for {', '.join(unknown)}; known: {', '.join(WINDOWS)}")
    missing = sorted(set(bundled_scenarios()) - set(WINDOWS))
    if missing:
        parser.error(f"bundled scenarios without a reference window: {', '.join(missing)}; add them to WINDOWS")
    for name in names:
        result = reference_result(name)
        write_csv(reference_path(name), result.columns, result.data)
        print(f"wrote {reference_path(name)} ({len(result.data)} rows, run {result.name}, "
              f"0 .. {WINDOWS[name][0]} s every {WINDOWS[name][1]} steps)")


if __name__ == "__main__":
    main()
