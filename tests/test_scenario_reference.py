"""Each bundled scenario reproduces its committed reference result scenarios/<name>_ref.csv.

Regenerate them (on purpose, after a change meant to alter results) with
``python -m scenarios.workflows.reference``.
"""
import numpy as np
import pytest

from scenarios import bundled_scenarios
from scenarios.workflows.reference import WINDOWS, reference_path, reference_result
from scenarios.output.results import read_csv


def test_every_bundled_scenario_has_a_reference_window():
    assert sorted(WINDOWS) == bundled_scenarios()


@pytest.mark.parametrize("name", sorted(WINDOWS))
def test_principal_run_matches_the_committed_reference(name):
    columns, reference = read_csv(reference_path(name))
    result = reference_result(name)
    assert result.columns == columns
    assert result.data.shape == reference.shape
    np.testing.assert_allclose(result.data[:, 0], reference[:, 0], rtol=0, atol=1e-12)  # time [s]
    # 1e-9 absolute (rad, rad/s, N.m); the CSV itself keeps 12 significant digits
    np.testing.assert_allclose(result.data, reference, rtol=1e-9, atol=1e-9)
