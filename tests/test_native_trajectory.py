"""The C core of ReferenceTrajectory computes what controller.ReferenceTrajectory computes, bit for bit.

Every profile over random parameters, start times and steps (segments crossed and run
past their end): after the reset and after every step the outputs and the saved states
(time and its summation carry included) are the same doubles; refused steps and resets
carry Python's messages and leave both cores alike; a saved state continues identically
in either core; invalid parameters and states are refused with Python's messages.
"""
import math
import random as _random

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from native_compare import bits, flatten, set_parameters, unflatten
from native_core import NativeCore
from servo_cosim.controller import ReferenceTrajectory, TrajectoryParameters
from servo_cosim.controller.trajectory import _STATE, PROFILES

MODEL = "ReferenceTrajectory"
SOURCES = ["ReferenceTrajectory/trajectory.c", "common/pyfloat.c", "common/pynumbers.c", "common/parameter_checks.c"]
OUTPUTS = ("q_ref", "qd_ref", "qdd_ref", "tau_ref")
SETTINGS = settings(max_examples=12, deadline=None, database=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])
SEEDS = st.integers(0, 2 ** 32 - 1).map(_random.Random)  # the steps of a run come from its seed
FAR_STEPS = (0.0, -1e-3, 2.0, math.nan, math.inf, 5e-324)
ERRORS = (ValueError, FloatingPointError, OverflowError, ZeroDivisionError)


def native(parameters, start_time=0.0):
    core = NativeCore(MODEL, SOURCES)
    set_parameters(core, MODEL, parameters)
    core.set_start_time(start_time)
    return core


def real(low, high):
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


@st.composite
def trajectory_parameters(draw, profile):
    duration = draw(real(1e-3, 0.5))
    return TrajectoryParameters(
        profile=profile, amplitude=draw(real(-3.0, 3.0)), frequency=draw(real(1e-3, 50.0)),
        envelope_ratio=draw(real(0.1, 20.0)), offset=draw(real(-1.0, 1.0)),
        n_segments=draw(st.integers(1, 16)),
        segment_velocity=draw(st.lists(real(-0.5, 0.5), min_size=16, max_size=16)),
        segment_duration=duration, transition_time=draw(st.one_of(st.just(0.0), st.just(duration),
                                                                  real(0.0, duration))),
        torque_amplitude=draw(real(-0.1, 0.1)), torque_period=draw(real(1e-3, 2.0)),
        step_height=draw(real(-0.1, 0.1)), step_time=draw(real(-0.5, 1.0)))


def outcome(core, call, *args):
    """``core.call(*args)``: None, or the message of its refusal."""
    try:
        getattr(core, call)(*args)
    except ERRORS as error:
        return str(error)
    return None


def assert_same(c, py):
    assert bits(c[name] for name in OUTPUTS) == bits(getattr(py, name) for name in OUTPUTS)
    assert bits(c.get_state()) == bits(flatten(py.get_state()))


def steps(random, n):
    """``n`` steps [s]: mostly 1 ms, some random, now and then one out of range."""
    result = []
    for _ in range(n):
        h = 1e-3 if random.random() < 0.6 else random.uniform(1e-6, 0.02)
        if random.random() < 0.02:
            h = random.choice(FAR_STEPS)
        result.append(h)
    return result


def run(cores, hs):
    """Step every core by each h; all go on or all refuse alike; the first two compared after each."""
    for h in hs:
        outcomes = [outcome(core, "step", h) for core in cores]
        assert outcomes == outcomes[:1] * len(outcomes)
        assert_same(cores[1], cores[0])


@pytest.mark.parametrize("profile", sorted(PROFILES))
@SETTINGS
@given(data=st.data(), start_time=st.one_of(st.just(0.0), real(-2.0, 2.0)), random=SEEDS)
def test_profiles_are_bit_identical(profile, data, start_time, random):
    parameters = data.draw(trajectory_parameters(profile))
    py, c = ReferenceTrajectory(parameters), native(parameters, start_time)
    assert outcome(c, "reset") == outcome(py, "reset", start_time) is None
    assert_same(c, py)
    run([py, c], steps(random, 1500))


@pytest.mark.parametrize("profile", sorted(PROFILES))
@SETTINGS
@given(data=st.data(), random=SEEDS, cut=st.integers(1, 399))
def test_a_saved_state_continues_identically(profile, data, random, cut):
    parameters = data.draw(trajectory_parameters(profile))
    py, c = ReferenceTrajectory(parameters), native(parameters)
    py.reset()
    c.reset()
    hs = steps(random, 400)
    run([py, c], hs[:cut])
    saved = c.get_state()
    c2, py2, c3 = native(parameters), ReferenceTrajectory(parameters), native(parameters)
    c2.set_state(saved)
    py2.set_state(unflatten(saved, _STATE))
    c3.set_state(flatten(py.get_state()))
    assert bits(c2.get_state()) == bits(saved) == bits(flatten(py2.get_state())) == bits(c3.get_state())
    run([py2, c2, c3], hs[cut:])
    assert bits(c3.get_state()) == bits(c2.get_state())


# Parameters far out of scale: the outputs overflow, a sine of an infinite argument, the
# segment index of an infinite quotient; both cores refuse alike, at the reset or a step.
EXTREMES = [
    {"profile": 1, "amplitude": 1e308, "frequency": 40.0},
    {"profile": 1, "frequency": 1e308},
    {"profile": 2, "frequency": 1e308},
    {"profile": 2, "amplitude": -1e308, "frequency": 1e300},
    {"profile": 3, "segment_duration": 5e-324, "transition_time": 0.0},
    {"profile": 3, "segment_velocity": [1e308] * 16, "segment_duration": 1.0, "transition_time": 0.25},
    {"profile": 4, "torque_period": 5e-324},
    {"profile": 4, "torque_amplitude": 1e308, "offset": 1e308},
    {"profile": 5, "step_height": 1e308, "offset": 1e308, "step_time": 0.003},
]


@pytest.mark.parametrize("changes", EXTREMES)
@pytest.mark.parametrize("start_time", [0.0, 0.5, -0.25])
def test_far_out_of_scale_parameters_are_refused_alike(changes, start_time):
    parameters = TrajectoryParameters(**changes)
    py, c = ReferenceTrajectory(parameters), native(parameters, start_time)
    assert outcome(c, "reset") == outcome(py, "reset", start_time)
    assert_same(c, py)
    run([py, c], [1e-3] * 5 + [0.7] * 3)


def test_a_start_time_not_finite_is_refused_alike():
    for start_time in (math.inf, -math.inf, math.nan):
        py, c = ReferenceTrajectory(), native(TrajectoryParameters(), start_time)
        message = outcome(py, "reset", start_time)
        assert message and outcome(c, "reset") == message
        assert_same(c, py)


INVALID = [("profile", 0), ("profile", 6), ("frequency", 0.0), ("frequency", -1.0), ("frequency", math.inf),
           ("envelope_ratio", 0.0), ("amplitude", math.nan), ("offset", -math.inf), ("n_segments", 0),
           ("n_segments", 17), ("segment_duration", 0.0), ("transition_time", -0.1), ("transition_time", 4.5),
           ("torque_period", -2.0), ("step_time", math.nan), ("torque_amplitude", math.inf),
           ("step_height", math.nan), ("segment_duration", math.nan)]


@pytest.mark.parametrize("name,value", INVALID)
def test_invalid_parameters_are_refused_with_pythons_message(name, value):
    parameters = TrajectoryParameters(**{name: value})
    py, c = ReferenceTrajectory(parameters), native(parameters)
    message = outcome(py, "reset")
    assert message and outcome(c, "reset") == message
    assert outcome(c, "step", 1e-3) == outcome(py, "step", 1e-3) == message  # the first step configures
    assert outcome(c, "set_state", c.get_state()) == outcome(py, "set_state", py.get_state()) == message


@pytest.mark.parametrize("index", range(16))
def test_a_segment_velocity_not_finite_is_named_by_its_index(index):
    velocity = [0.01] * 16
    velocity[index] = math.nan
    parameters = TrajectoryParameters(segment_velocity=velocity)
    message = outcome(ReferenceTrajectory(parameters), "reset")
    assert f"segment_velocity[{index + 1}] = nan" in message
    assert outcome(native(parameters), "reset") == message


def test_invalid_states_are_refused_with_pythons_message():
    py, c = ReferenceTrajectory(), native(TrajectoryParameters())
    py.reset()
    c.reset()
    good = list(c.get_state())
    for state in ([], [1.0] + good[1:], [2.5] + good[1:], [math.nan] + good[1:], good[:1], good[:4], good[:6]):
        message = outcome(py, "set_state", unflatten(state, _STATE))
        assert message and outcome(c, "set_state", state) == message, state
        assert_same(c, py)
    longer = outcome(c, "set_state", good + [0.0])
    assert longer == "a ReferenceTrajectory state has 8 values, not 7: it is not a state of this layout version"


def test_without_a_start_time_the_reset_starts_at_zero():
    parameters = TrajectoryParameters(profile=2)
    c, py = NativeCore(MODEL, SOURCES), ReferenceTrajectory(parameters)
    set_parameters(c, MODEL, parameters)
    c.reset()
    py.reset()
    assert_same(c, py)
    assert c.get_state()[1] == 0.0
