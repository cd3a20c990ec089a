"""A failing FMU stops its run with a clear message and every allowed instance is freed."""
import numpy as np
import pytest

from servo_cosim.scenarios.engine.fmus import Unpacked, load_system
from servo_cosim.scenarios.engine.master import Master, simulate
from servo_cosim.scenarios.workflows.run import run_scenario
from servo_cosim.scenarios.language.scenario import load


def failing_system(toy_scenario, mode, time=0.3):
    extra = f"parameters = {{ plant.fail_mode = {mode}, plant.fail_time = {time} }}"
    return load_system(load(toy_scenario(extra=extra)))


def test_fatal_names_the_fmu_the_time_and_its_log(toy_scenario):
    result = simulate(failing_system(toy_scenario, 1), "fast")
    assert result.status == "failed"
    assert "FMU 'plant' (ToyPlant, ToyPlant.fmu) returned fmi2Fatal from fmi2DoStep at t = 0.3 s" in result.message
    assert "toy plant gives up at t = 0.300" in result.message  # the FMU's own log
    assert result.steps_done == 30
    # FMI 2.0 forbids any call to an FMU after fmi2Fatal; the others are freed
    assert result.freed == {"controller": True, "plant": False, "clock": True}
    # partial rows: outputs up to t = 0.3, the last row's inputs unknown
    assert len(result.data) == 31 and result.data[-1, 0] == pytest.approx(0.3)
    assert np.isfinite(result.data[:, :5]).all()


def test_discard_stops_the_run_and_frees_every_instance(toy_scenario):
    result = simulate(failing_system(toy_scenario, 2, time=0.0), "fast")
    assert result.status == "failed"
    assert "FMU 'plant' (ToyPlant, ToyPlant.fmu) returned fmi2Discard from fmi2DoStep at t = 0 s" in result.message
    assert result.steps_done == 0 and len(result.data) == 1
    assert result.freed == {"controller": True, "plant": True, "clock": True}


class ErrorAtStep(Master):
    """A master whose controller's fmi2GetReal returns fmi2Error at step 12 (pythonfmu cannot)."""

    def _plan(self, instances):
        plan = super()._plan(instances)
        calls = {"n": 0}
        real_get = plan[0].get_real

        def get_real(*args):
            calls["n"] += 1
            return 3 if calls["n"] == 13 else real_get(*args)  # call 1 is the initial read
        plan[0] = plan[0]._replace(get_real=get_real)
        return plan


def test_error_status_is_reported_and_instances_freed(toy_scenario):
    system = load_system(load(toy_scenario()))
    with Unpacked(system) as unpacked:
        result = ErrorAtStep(system, "fast", unpacked.dirs).run()
    assert result.status == "failed"
    assert "FMU 'controller' (ToyController, ToyController.fmu) returned fmi2Error from fmi2GetReal " \
           "at t = 0.12 s; it logged nothing" in result.message
    assert result.steps_done == 11
    assert result.freed == {"controller": True, "plant": True, "clock": True}
    # the same facts as fields, which the runner and the command line read
    failure = result.failure
    assert (failure.component, failure.model_identifier, failure.fmu_file, failure.function, failure.status,
            failure.phase) == ("controller", "ToyController", "ToyController.fmu", "fmi2GetReal", "Error", "step")
    assert failure.time == pytest.approx(0.12) and result.phase == "step"
    assert result.message == f"run 'fast': {failure.describe()}"


def test_a_failing_run_does_not_stop_the_others(toy_scenario, tmp_path):
    system = load_system(load(toy_scenario(extra="parameters = { plant.fail_mode = 1, plant.fail_time = 0.5 }")))
    outcome = run_scenario(system, tmp_path / "out", jobs=1, plots=False)
    slow, fast = outcome.summary["runs"]
    assert outcome.failed and not outcome.interrupted
    assert slow["status"] == "ok" and slow["complete"] and slow["rms_error"] > 0
    assert fast["status"] == "failed" and "fmi2Fatal" in fast["message"] and fast["rms_error"] is None
    assert fast["steps_done"] == 50
    assert fast["failure"] == {"component": "plant", "model_identifier": "ToyPlant", "function": "fmi2DoStep",
                               "status": "Fatal", "time": pytest.approx(0.5), "phase": "step"}
    assert slow["failure"] is None
    # the failed run's partial CSV and the FMU log are written
    assert (tmp_path / "out" / "fast.csv").read_text().count("\n") == 52  # header + 51 rows
    assert "toy plant gives up" in (tmp_path / "out" / "fast.log").read_text()


def test_parallel_runs_report_a_failure_and_go_on(toy_scenario, tmp_path):
    system = load_system(load(toy_scenario(extra="parameters = { plant.fail_mode = 1, plant.fail_time = -1.0 }")))
    outcome = run_scenario(system, tmp_path, jobs=2, plots=False)
    assert [e["status"] for e in outcome.summary["runs"]] == ["ok", "failed"]


def test_a_crashing_fmu_fails_its_own_run_only(toy_scenario, tmp_path):
    # fail_mode 3 makes the toy plant read address 0: its worker process dies with SIGSEGV
    system = load_system(load(toy_scenario(extra="parameters = { plant.fail_mode = 3, plant.fail_time = 0.5 }")))
    outcome = run_scenario(system, tmp_path, jobs=2, plots=False)
    slow, fast = outcome.summary["runs"]
    assert slow["status"] == "ok" and slow["complete"] and slow["rms_error"] > 0
    assert fast["status"] == "failed" and "its process died during the run" in fast["message"]
    assert outcome.failed


def test_the_fmu_log_reaches_the_master_after_another_fmpy_user_took_the_logger(toy_scenario, toy_fmus):
    # fmpy's native message formatter holds one Python logger per process: fmpy's own
    # simulate_fmu with a logger of its caller takes it over.
    import fmpy

    assert simulate(failing_system(toy_scenario, 0), "fast").status == "ok"  # the master's logger is set up
    fmpy.simulate_fmu(str(toy_fmus["ToyClock"]), stop_time=0.02, output_interval=0.01, logger=lambda *args: None)
    result = simulate(failing_system(toy_scenario, 1), "fast")
    assert "toy plant gives up at t = 0.300" in result.message
