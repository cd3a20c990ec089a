"""Regenerate the committed reference results ``scenarios/bundled/<name>_ref.csv``.

Usage (from the project root, after a change that is meant to alter results)::

    python -m servo_cosim.scenarios.workflows.reference            # every bundled scenario
    python -m servo_cosim.scenarios.workflows.reference paper step

the same as ``servo-cosim check NAME --update`` for each: the checked run of
the scenario's ``[check]`` table over its window (``stop``, ``decimation``),
stepped by the master with the FMUs in ``dist/`` (built first when stale),
written by :func:`servo_cosim.scenarios.workflows.check.write_reference`.
"""
import argparse

from servo_cosim.scenarios import bundled_scenarios
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.scenarios.workflows.check import reference_path as check_reference_path
from servo_cosim.scenarios.workflows.check import simulate, write_reference

__all__ = ["reference_path", "reference_result", "main"]


def reference_path(name):
    """The reference CSV of a bundled scenario (``bundled/<name>_ref.csv``)."""
    return check_reference_path(load(name))


def reference_result(name):
    """The checked run of a bundled scenario over its window (:class:`servo_cosim.scenarios.workflows.check.Trajectory`)."""
    trajectory = simulate(name)
    if trajectory.status != "ok":
        raise RuntimeError(f"{name}: {trajectory.message}")
    return trajectory


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    names_all = bundled_scenarios()
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"default: {', '.join(names_all)}")
    names = parser.parse_args(argv).names or names_all
    unknown = [n for n in names if n not in names_all]
    if unknown:
        parser.error(f"not bundled: {', '.join(unknown)}; bundled: {', '.join(names_all)}")
    for name in names:
        trajectory = reference_result(name)
        path = write_reference(trajectory)
        print(f"wrote {path} ({len(trajectory.data)} rows, run {trajectory.run}, 0 .. "
              f"{trajectory.scenario.experiment.stop:g} s every {trajectory.scenario.decimation} steps)")


if __name__ == "__main__":
    main()
