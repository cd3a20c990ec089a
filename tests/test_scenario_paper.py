"""The bundled scenarios on the real FMUs (dist/, built when stale): ranking, timing, failures."""
import numpy as np
import pytest

from servo_cosim.scenarios import bundled_scenarios
from servo_cosim.scenarios.engine.fmus import Unpacked, load_system
from servo_cosim.scenarios.engine.master import simulate
from servo_cosim.scenarios.output.metrics import run_metrics
from servo_cosim.scenarios.language.scenario import VariableRef, load


@pytest.fixture(scope="module")
def paper_system():
    """The paper scenario bound to the servo-cosim FMUs, over the first 10 s."""
    return load_system(load("paper", stop=10.0))


def test_every_bundled_scenario_binds_to_the_fmus():
    for name in bundled_scenarios():
        system = load_system(load(name))
        assert system.scenario.metrics is not None
        if "controller" in system.scenario.components:  # a closed loop shows the paper's observer first
            assert system.scenario.principal_run == "fuzzy_observer", name


def test_paper_runs_rank_fuzzy_observer_then_fuzzy_model_then_pd(paper_system):
    rms = {}
    with Unpacked(paper_system) as unpacked:
        for run in ("pd_only", "fuzzy_model", "fuzzy_observer"):
            result = simulate(paper_system, run, unpacked.dirs)
            assert result.status == "ok", result.message
            rms[run] = run_metrics(result.signals, paper_system.scenario.metrics)["rms_error"]
    assert rms["fuzzy_observer"] < rms["fuzzy_model"] < rms["pd_only"], rms


def short_paper(ordering, delay=0, stop=2.0, record=None):
    """The paper's fuzzy-observer run over ``stop`` s with every step recorded."""
    scenario = load("paper", stop=stop, ordering=ordering)
    scenario.decimation = 1
    torque = next(c for c in scenario.connections if str(c.target) == "plant.tau")
    torque.delay = delay
    if record:
        scenario.record = [VariableRef(*name.split(".")) for name in record]
    return simulate(load_system(scenario), "fuzzy_observer")


def test_jacobi_is_gauss_seidel_with_one_step_of_torque_delay():
    jacobi = short_paper("jacobi")
    delayed = short_paper("gauss-seidel", delay=1)
    direct = short_paper("gauss-seidel")
    assert jacobi.status == delayed.status == direct.status == "ok"
    np.testing.assert_array_equal(delayed.data, jacobi.data)
    for name in jacobi.signals:
        np.testing.assert_array_equal(delayed.signals[name], jacobi.signals[name])
    # ... and the delay is the whole difference: without it the torque is applied one step earlier
    tau = jacobi.columns.index("controller.tau")
    assert not np.array_equal(direct.data[:, tau], jacobi.data[:, tau])


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_controller_samples_q_ref_and_q_at_the_same_instant(ordering):
    names = ["reference.q_ref", "plant.q_measured", "controller.q_ref", "controller.q", "controller.tracking_error"]
    result = short_paper(ordering, stop=1.0, record=names)
    assert result.status == "ok", result.message
    q_ref, q, q_ref_in, q_in, error = (result.data[:, 1 + i] for i in range(5))
    # the inputs received for the step from t_k are the outputs at t_k
    np.testing.assert_array_equal(q_ref_in[:-1], q_ref[:-1])
    np.testing.assert_array_equal(q_in[:-1], q[:-1])
    # and the controller's own tracking_error output (at t_k+1) is q_ref(t_k) - q(t_k)
    np.testing.assert_array_equal(error[1:], q_ref[:-1] - q[:-1])
    assert np.abs(error).max() > 1e-4  # the comparison is not between zeros


def test_an_invalid_parameter_fails_in_initialization_with_the_fmus_name(tmp_path):
    scenario = load("paper", stop=0.01)
    # inside every declared range, refused by the FMU: the rule velocities must increase (-1.0 before it)
    scenario.run("pd_only").parameters["controller"] = {"rule_velocity[2]": -5.0}
    result = simulate(load_system(scenario), "pd_only")
    assert result.status == "failed" and result.steps_done == 0
    assert result.message.startswith("run 'pd_only': FMU 'controller' (FuzzyFrictionController, "
                                     "FuzzyFrictionController.fmu) returned fmi2")
    assert "from fmi2ExitInitializationMode at t = 0 s" in result.message
    assert result.freed["plant"] and result.freed["reference"]
