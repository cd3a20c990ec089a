"""Sampled through the FMUs, the controller's remaining error vanishes with the step.

With a plant whose friction is the controller's own local TS model (plant law 4,
same rules, sigma0, d0 and J) and the true initial state, the continuous-time
error dynamics of docs/method.md#stability are exactly zero; what remains comes from
sampling and the zero-order hold, and must shrink at least linearly with the
communication step.
"""
import numpy as np
import pytest

from servo_cosim.plant import LOCAL_TS, JointParameters
from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.engine.master import simulate
from servo_cosim.scenarios.language.scenario import load


def matched_model_error(step, stop=2.0):
    """Tracking error q_ref - q [rad] of the paper's fuzzy-observer run, plant = controller model."""
    plant = JointParameters()
    n = plant.ts_n_rules
    scenario = load("paper", stop=stop, step=step)
    scenario.decimation = 1
    scenario.components["plant"].parameters.update({"friction_model": LOCAL_TS, "z0": 0.0})
    controller = scenario.components["controller"].parameters
    controller.update({"sigma0": plant.sigma0, "d0": plant.sigma2, "J": plant.J, "z_hat0": 0.0, "n_rules": n})
    for i in range(n):
        controller[f"rule_velocity[{i + 1}]"] = plant.ts_rule_velocity[i]
        controller[f"rule_alpha[{i + 1}]"] = plant.ts_rule_alpha[i]
    result = simulate(load_system(scenario), "fuzzy_observer")
    assert result.status == "ok", result.message
    columns = result.columns
    return result.data[:, columns.index("reference.q_ref")] - result.data[:, columns.index("plant.q")]


@pytest.mark.slow
def test_remaining_error_shrinks_at_least_linearly_with_the_step():
    coarse = matched_model_error(1e-3)
    fine = matched_model_error(1e-4)
    rms_coarse, rms_fine = np.sqrt(np.mean(coarse ** 2)), np.sqrt(np.mean(fine ** 2))
    assert rms_coarse > 1e-7  # sampling does leave an error to shrink
    assert rms_coarse / rms_fine >= 10.0, (rms_coarse, rms_fine)
    assert np.abs(coarse).max() / np.abs(fine).max() >= 10.0
