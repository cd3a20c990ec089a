"""``servo-cosim list``: the bundled scenarios, one line each."""
from servo_cosim.scenarios import bundled_scenarios
from servo_cosim.scenarios.cli.exit_codes import EXIT_OK
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.language.scenario import load

__all__ = ["PARSER", "add_arguments", "run"]

PARSER = {"help": "list the bundled scenarios"}


def add_arguments(parser):
    """``list`` has no options of its own."""


def run(args):
    for name in bundled_scenarios():
        try:
            scenario = load(name)
            line = f"{scenario.description}  [{len(scenario.runs)} run{'s' * (len(scenario.runs) > 1)}, " \
                   f"{scenario.experiment.stop - scenario.experiment.start:g} s]"
        except ScenarioError as error:
            line = f"(broken: {error})"
        print(f"{name:18s} {line}")
    return EXIT_OK
