"""Each bundled scenario reproduces its committed reference result scenarios/bundled/<name>_ref.csv.

The comparison is ``servo-cosim check``'s (:func:`servo_cosim.scenarios.workflows.check.compare`) with the
tolerances of each scenario's ``[check]`` table. Regenerate the references (on purpose, after a
change meant to alter results) with ``python -m servo_cosim.scenarios.workflows.reference``.
"""
import pytest

from servo_cosim.scenarios import bundled_scenarios
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.scenarios.workflows.check import compare, reference_path
from servo_cosim.scenarios.workflows.reference import reference_result


@pytest.mark.parametrize("name", bundled_scenarios())
def test_every_bundled_scenario_has_a_check_window_and_a_reference(name):
    scenario = load(name)
    assert scenario.check.stop is not None and scenario.check.decimation is not None
    assert reference_path(scenario).is_file()


@pytest.mark.parametrize("name", bundled_scenarios())
def test_principal_run_matches_the_committed_reference(name):
    trajectory = reference_result(name)
    comparison = compare(trajectory)
    assert comparison.compared == trajectory.columns
    assert comparison.ok, comparison.report()
