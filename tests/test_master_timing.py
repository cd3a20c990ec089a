"""Timing of the master on the toy loop: Gauss-Seidel, Jacobi, delays, recording, decimation.

The toy loop (tests/conftest.py) is simple enough to step by hand, so the
expected values below are computed with the same float operations as the
FMUs and compared exactly.
"""
import math

import numpy as np
import pytest

from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.engine.master import communication_grid, simulate
from servo_cosim.scenarios.language.scenario import Experiment, load

H, GAIN, Y0, OMEGA = 0.01, 5.0, 0.25, 3.0


def expected(n, jacobi=False, delay=0, times=None):
    """Expected recorded table: time, clock.r, plant.y, controller.u, controller.e, controller.r,
    controller.y, plant.u (the record order of the toy scenario).

    ``times``: the communication points the master uses (default ``k H``); step k is
    ``times[k+1] - times[k]``."""
    r, y, u_out, e_out = 0.0, Y0, 0.0, 0.0
    line = [0.0] * delay
    table = np.full((n + 1, 8), np.nan)
    for k in range(n + 1):
        t = 0.0 + k * H if times is None else times[k]
        table[k, :5] = (t, r, y, u_out, e_out)   # outputs at t_k
        if k == n:
            break
        r_in, y_in, u_previous = r, y, u_out
        e_out = r_in - y_in                      # the controller samples r(t_k) and y(t_k)
        u_out = GAIN * e_out                     # and holds u over [t_k, t_k+1]
        line.append(u_previous if jacobi else u_out)
        u_in = line.pop(0)
        table[k, 5:] = (r_in, y_in, u_in)        # inputs received for the step from t_k
        h = H if times is None else times[k + 1] - times[k]
        y = y + h * u_in
        r = math.sin(OMEGA * (t + h))
    return table


def run(toy_scenario, **options):
    scenario = load(toy_scenario(**{k: v for k, v in options.items() if k in ("ordering", "delay", "stop")}))
    if "decimation" in options:
        scenario.decimation = options["decimation"]
    result = simulate(load_system(scenario), "fast", clock=options.get("clock", "seconds"))
    assert result.status == "ok", result.message
    return result


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_toy_loop_matches_the_hand_stepped_loop(toy_scenario, ordering):
    result = run(toy_scenario, ordering=ordering)
    assert result.columns == ["time", "clock.r", "plant.y", "controller.u", "controller.e",
                              "controller.r", "controller.y", "plant.u"]
    want = expected(100, jacobi=ordering == "jacobi")
    np.testing.assert_array_equal(result.data, want)


def test_gauss_seidel_applies_the_new_torque_in_the_same_step(toy_scenario):
    data = run(toy_scenario).data
    # plant.u received for [t_k, t_k+1] is the controller output that belongs to t_k+1 (held from t_k)
    np.testing.assert_array_equal(data[:-1, 7], data[1:, 3])


def test_jacobi_applies_the_torque_one_step_late(toy_scenario):
    data = run(toy_scenario, ordering="jacobi").data
    np.testing.assert_array_equal(data[:-1, 7], data[:-1, 3])
    assert data[0, 7] == 0.0  # before the first controller step the torque is 0


@pytest.mark.parametrize("delay", [1, 3])
def test_gauss_seidel_with_a_delay_matches_the_hand_loop(toy_scenario, delay):
    np.testing.assert_array_equal(run(toy_scenario, delay=delay).data, expected(100, delay=delay))


def test_gauss_seidel_with_one_step_delay_is_jacobi_bit_for_bit(toy_scenario):
    gauss_seidel = run(toy_scenario, delay=1)
    jacobi = run(toy_scenario, ordering="jacobi")
    np.testing.assert_array_equal(gauss_seidel.data, jacobi.data)
    for name in gauss_seidel.signals:
        np.testing.assert_array_equal(gauss_seidel.signals[name], jacobi.signals[name])
    # and without the delay the two differ
    assert not np.array_equal(run(toy_scenario).data, jacobi.data)


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_controller_samples_reference_and_position_at_the_same_instant(toy_scenario, ordering):
    data = run(toy_scenario, ordering=ordering).data
    # inputs received at t_k == outputs at t_k, for both sources
    np.testing.assert_array_equal(data[:-1, 5], data[:-1, 1])
    np.testing.assert_array_equal(data[:-1, 6], data[:-1, 2])
    # the controller's own error output (at t_k+1) is r(t_k) - y(t_k)
    np.testing.assert_array_equal(data[1:, 4], data[:-1, 1] - data[:-1, 2])


def test_decimation_keeps_every_nth_row_and_full_rate_signals(toy_scenario):
    full = run(toy_scenario)
    decimated = run(toy_scenario, decimation=7)
    # rows k = 0, 7, ..., 98; row 98 is not the last step, so its inputs are recorded too
    np.testing.assert_array_equal(decimated.data, full.data[::7])
    assert len(decimated.signals["position"]) == 101
    np.testing.assert_array_equal(decimated.signals["position"], full.data[:, 2])
    np.testing.assert_array_equal(decimated.signals["time"], full.data[:, 0])


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_nanosecond_clock_steps_between_libcosims_time_points(toy_scenario, ordering):
    # libcosim: t_k = (k * 10 000 000 ns) / 1e9, and doStep gets t_k+1 - t_k
    times = [k * 10_000_000 / 1e9 for k in range(101)]
    steps = np.diff(times)
    assert np.count_nonzero(steps != H) > 50  # they differ from H in the last bit at most steps
    result = run(toy_scenario, ordering=ordering, clock="nanoseconds")
    np.testing.assert_array_equal(result.data, expected(100, jacobi=ordering == "jacobi", times=times))
    np.testing.assert_array_equal(result.signals["time"], times)
    # the FMUs do see the difference
    assert not np.array_equal(result.data[:, 2], run(toy_scenario, ordering=ordering).data[:, 2])


def test_nanosecond_clock_refuses_times_it_cannot_hold():
    with pytest.raises(ValueError, match="not a whole number of nanoseconds"):
        communication_grid(Experiment(0.0, 1.0, 1.0 / 3.0), "nanoseconds")
    with pytest.raises(ValueError, match="not a whole number of nanoseconds"):
        communication_grid(Experiment(1e-10, 1.0 + 1e-10, 0.001), "nanoseconds")
    with pytest.raises(ValueError, match="unknown clock 'wall'"):
        communication_grid(Experiment(0.0, 1.0, 0.001), "wall")
    times, steps = communication_grid(Experiment(0.0, 1.0, 0.001), "nanoseconds")
    assert times[-1] == 1.0 and len(steps) == 1000 and times[337] == 0.337


def test_the_scenario_files_clock_is_the_masters_default(toy_scenario):
    path = toy_scenario()
    path.write_text(path.read_text().replace("step = 0.01", 'step = 0.01\nclock = "nanoseconds"'))
    from_file = simulate(load_system(load(path)), "fast")
    assert from_file.status == "ok"
    np.testing.assert_array_equal(from_file.data, run(toy_scenario, clock="nanoseconds").data)
    # the command line's override (load(clock=...)) wins over the file
    overridden = simulate(load_system(load(path, clock="seconds")), "fast")
    np.testing.assert_array_equal(overridden.data, run(toy_scenario).data)
