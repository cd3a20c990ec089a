"""The C core of FuzzyFrictionController computes what controller.FuzzyFrictionController computes, bit for bit.

Random parameters (every mode, velocity source, observer discretization, with and without
the disturbance observer and the saturation), random inputs and steps: after every step
the outputs and the saved states of the two cores are the same doubles; a refused step
carries the same message and leaves both as they were; a state saved by one continues
identically in the other; invalid parameters and states are refused with Python's
messages.
"""
import math
import random as _random

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from native_compare import bits, flatten, set_parameters, unflatten
from native_core import NativeCore
from servo_cosim.controller import ControllerParameters, FuzzyFrictionController
from servo_cosim.controller.modes import MODES

MODEL = "FuzzyFrictionController"
SOURCES = ["FuzzyFrictionController/controller.c", "FuzzyFrictionController/modes.c",
           "FuzzyFrictionController/parameters.c", "FuzzyFrictionController/disturbance.c",
           "common/pyfloat.c", "common/pynumbers.c", "common/parameter_checks.c"]
OUTPUTS = ("tau", "z_hat", "friction_estimate", "tracking_error")
INPUTS = ("q_ref", "qd_ref", "qdd_ref", "q", "qd")
SETTINGS = settings(max_examples=8, deadline=None, database=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def native(parameters):
    core = NativeCore(MODEL, SOURCES)
    set_parameters(core, MODEL, parameters)
    return core


def python(parameters):
    return FuzzyFrictionController(parameters)


def layout(parameters):
    return FuzzyFrictionController._state_layout(MODES[int(parameters.mode)])


def real(low, high):
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


@st.composite
def rule_base(draw):
    n = draw(st.integers(2, 15))
    velocity = sorted(set(draw(st.lists(real(-2.0, 2.0), min_size=n, max_size=n))))
    while len(velocity) < n:
        velocity.append(velocity[-1] + 0.5)
    alpha = draw(st.lists(st.one_of(st.just(0.0), real(-7e4, 0.0)), min_size=n, max_size=n))
    gain = draw(st.lists(st.one_of(st.just(0.0), real(0.0, 30.0)), min_size=n, max_size=n))
    pad = [draw(real(-1e3, 1e3)) for _ in range(15 - n)]  # ignored entries: any finite value
    return n, velocity + pad, alpha + pad, gain + pad


@st.composite
def controller_parameters(draw, mode=None, velocity_source=None):
    """Parameters in a physical range; ``mode`` and ``velocity_source`` drawn unless given."""
    n, velocity, alpha, gain = draw(rule_base())
    mode = draw(st.sampled_from(sorted(MODES))) if mode is None else mode
    velocity_source = draw(st.integers(1, 3)) if velocity_source is None else velocity_source
    eso = 1 if velocity_source == 3 else draw(st.integers(0, 1))
    Fc_pos, Fc_neg = draw(real(1e-4, 0.1)), draw(real(1e-4, 0.1))
    return ControllerParameters(
        mode=mode,
        J=draw(real(1e-4, 0.1)), K=draw(real(1e-3, 10.0)), lambda_=draw(real(1.0, 200.0)),
        sigma0=draw(real(10.0, 1e4)), d0=draw(real(0.0, 0.5)),
        n_rules=n, rule_velocity=velocity, rule_alpha=alpha, rule_gain=gain,
        sigma1=draw(real(0.0, 2.0)), sigma2=draw(real(0.0, 0.5)),
        Fc_pos=Fc_pos, Fs_pos=Fc_pos + draw(real(0.0, 0.1)),
        Fc_neg=Fc_neg, Fs_neg=Fc_neg + draw(real(0.0, 0.1)),
        vs=draw(real(1e-3, 0.5)), stribeck_exponent=draw(real(0.3, 3.0)),
        lugre_gain=draw(real(-0.01, 0.05)),
        tau_max=draw(st.one_of(st.just(0.0), real(1e-3, 1.0))),
        velocity_source=velocity_source,
        velocity_filter_cutoff=draw(real(1.0, 1e3)), z_hat0=draw(real(-1e-4, 1e-4)),
        observer_discretization=draw(st.integers(1, 2)), disturbance_observer=eso,
        disturbance_bandwidth=draw(real(1.0, 2e3)))


SEEDS = st.integers(0, 2 ** 32 - 1).map(_random.Random)  # the samples of a run come from its seed
FAR_INPUTS = (1e300, -1e300, 1e307, -1e307, 1e160, math.inf, -math.inf, math.nan)
FAR_STEPS = (0.0, -1e-3, 2.0, math.nan, math.inf, 1e-170, 1e-300)


def samples(random, n):
    """``n`` samples (inputs, h) of a joint lagging a sine reference, with now and then a far-out-of-scale
    input or step that both cores must refuse (or survive) alike."""
    amplitude, omega, lag = random.uniform(0.0, 2.0), random.uniform(0.1, 20.0), random.uniform(-1e-3, 1e-3)
    t, result = 0.0, []
    for _ in range(n):
        h = 1e-3 if random.random() < 0.7 else random.uniform(1e-5, 5e-3)
        s, c = math.sin(omega * t), math.cos(omega * t)
        noise = random.gauss(0.0, 1e-5)
        values = [amplitude * s, amplitude * omega * c, -amplitude * omega * omega * s,
                  amplitude * s - lag * c + noise, amplitude * omega * c + lag * omega * s + noise / h]
        if random.random() < 0.03:
            values[random.randrange(5)] = random.choice(FAR_INPUTS)
        if random.random() < 0.03:
            h = random.choice(FAR_STEPS)
        result.append((values, h))
        t += 1e-3
    return result


def apply_sample(cores, sample):
    values, h = sample
    for core in cores:
        for name, value in zip(INPUTS, values):
            core[name] = value
    return h


class _PythonCore:
    """The Python core with the native core's item access."""

    def __init__(self, core):
        self.core = core

    def __setitem__(self, name, value):
        setattr(self.core, name, value)

    def __getitem__(self, name):
        return getattr(self.core, name)


def outcome(core, h):
    """Step ``core`` (native or Python): None, or the message of its refusal."""
    try:
        core.step(h)
    except (ValueError, FloatingPointError, OverflowError, ZeroDivisionError) as error:
        return str(error)
    return None


def step_all(cores, h):
    """Step every core; they all go on or all refuse with the same message."""
    outcomes = [outcome(core, h) for core in cores]
    assert outcomes == outcomes[:1] * len(outcomes)
    return outcomes[0]


def assert_same(c, py):
    assert bits(c[name] for name in OUTPUTS) == bits(getattr(py, name) for name in OUTPUTS)
    assert bits(c.get_state()) == bits(flatten(py.get_state()))


@pytest.mark.parametrize("velocity_source", [1, 2, 3])
@pytest.mark.parametrize("mode", sorted(MODES))
@SETTINGS
@given(data=st.data(), random=SEEDS)
def test_steps_are_bit_identical(mode, velocity_source, data, random):
    parameters = data.draw(controller_parameters(mode, velocity_source))
    c, py = native(parameters), python(parameters)
    c.reset()
    py.reset()
    assert_same(c, py)
    for sample in samples(random, 300):
        step_all([py, c], apply_sample([c, _PythonCore(py)], sample))
        assert_same(c, py)


@pytest.mark.parametrize("mode", sorted(MODES))
@SETTINGS
@given(parameters=st.data(), random=SEEDS, cut=st.integers(1, 199))
def test_a_saved_state_continues_identically(mode, parameters, random, cut):
    """A native state restored into a fresh native and a fresh Python core, and a Python state into C."""
    parameters = parameters.draw(controller_parameters(mode))
    c, py = native(parameters), python(parameters)
    c.reset()
    py.reset()
    run = samples(random, 200)
    for sample in run[:cut]:
        step_all([py, c], apply_sample([c, _PythonCore(py)], sample))
    saved = c.get_state()
    c2, py2 = native(parameters), python(parameters)
    c2.set_state(saved)
    py2.set_state(unflatten(saved, layout(parameters)))
    c3 = native(parameters)
    c3.set_state(flatten(py.get_state()))
    assert bits(c2.get_state()) == bits(saved) == bits(flatten(py2.get_state())) == bits(c3.get_state())
    for sample in run[cut:]:
        step_all([py2, c2, c3], apply_sample([c2, c3, _PythonCore(py2)], sample))
        assert_same(c2, py2)
        assert bits(c3.get_state()) == bits(c2.get_state())


def refusal(core, call, *args):
    """``core.call(*args)`` (native or Python): None, or the message of its refusal."""
    try:
        getattr(core, call)(*args)
    except (ValueError, FloatingPointError, OverflowError, ZeroDivisionError) as error:
        return str(error)
    return None


def _with(index, value, size=15, base=0.0):
    values = [base] * size
    values[index] = value
    return values


INVALID = [
    {"mode": 0}, {"mode": 6}, {"J": 0.0}, {"J": -1.0}, {"J": math.nan}, {"K": math.inf}, {"lambda_": 0.0},
    {"sigma0": -math.inf}, {"d0": -1e-9}, {"n_rules": 1}, {"n_rules": 16}, {"sigma1": -0.1}, {"sigma2": math.nan},
    {"Fc_pos": 0.0}, {"Fs_pos": math.inf}, {"Fc_neg": -0.02}, {"vs": 0.0}, {"stribeck_exponent": 0.0},
    {"lugre_gain": math.nan}, {"tau_max": -1.0}, {"velocity_source": 0}, {"velocity_source": 4},
    {"velocity_filter_cutoff": 0.0}, {"z_hat0": math.inf}, {"observer_discretization": 3},
    {"disturbance_observer": 2}, {"disturbance_observer": -1}, {"disturbance_bandwidth": 0.0},
    {"rule_velocity": _with(9, math.nan)}, {"rule_alpha": _with(14, math.inf)}, {"rule_gain": _with(0, -math.inf)},
    {"rule_velocity": [-1.0, -0.2, -0.2, 0.0, 0.002, 0.2, 1.0] + [0.0] * 8},
    {"rule_velocity": [-1.0, -0.2, -0.002, 0.0, 0.002, 0.2, 0.1] + [0.0] * 8},
    {"rule_alpha": [-1.0, 0.0, 1e-300] + [0.0] * 12},
    {"velocity_source": 3, "disturbance_observer": 0},
    {"Fs_pos": 0.01}, {"Fs_neg": 0.0199},
    {"J": math.nan, "mode": 0},  # the first offending field in field order: finiteness before ranges
    {"d0": -1.0, "K": 0.0},
]


@pytest.mark.parametrize("changes", INVALID, ids=lambda changes: ",".join(changes))
def test_invalid_parameters_are_refused_with_pythons_message(changes):
    parameters = ControllerParameters(**changes)
    py, c = python(parameters), native(parameters)
    message = refusal(py, "reset")
    assert message and message.startswith("ControllerParameters: ")
    assert refusal(c, "reset") == message
    assert refusal(c, "step", 1e-3) == refusal(py, "step", 1e-3) == message  # the first step resets
    valid = native(ControllerParameters())
    valid.reset()
    assert refusal(c, "set_state", valid.get_state()) == message


def test_the_parameters_read_at_reset_hold_until_the_next():
    """Parameters written after a reset change nothing until the next (the FMI layer writes them any time)."""
    parameters = ControllerParameters(mode=5, velocity_source=2, disturbance_observer=1)
    py, c = python(parameters), native(parameters)
    py.reset()
    c.reset()
    for core in (c, _PythonCore(py)):
        core["q_ref"], core["qd_ref"], core["q"] = 0.01, 0.1, 0.0
    py.parameters.J, py.parameters.mode, py.parameters.K = 1.0, 1, 5.0
    c["J"], c["mode"], c["K"] = 1.0, 1, 5.0
    for _ in range(5):
        step_all([py, c], 1e-3)
        assert_same(c, py)
    py.reset()
    c.reset()
    step_all([py, c], 1e-3)
    assert_same(c, py)
    assert len(c.get_state()) == 2 + 19 + 1  # now mode 1's state


def test_a_step_before_any_reset_resets_first():
    parameters = ControllerParameters(mode=3, velocity_source=2)
    py, c = python(parameters), native(parameters)
    for core in (c, _PythonCore(py)):
        core["q_ref"], core["q"] = 0.02, 0.01
    step_all([py, c], 1e-3)
    assert_same(c, py)


def test_invalid_states_are_refused_with_pythons_message():
    parameters = ControllerParameters(mode=3, disturbance_observer=1)
    py, c = python(parameters), native(parameters)
    py.reset()
    c.reset()
    step_all([py, c], 1e-3)
    good = list(c.get_state())
    other_mode = native(ControllerParameters(mode=1))
    other_mode.reset()
    flags = [2 + 13, 2 + 14]  # filter_started, eso_started
    states = [[], [3.0], [2.0] + good[1:], [3.5] + good[1:], [math.nan] + good[1:], list(other_mode.get_state()),
              good[:2], good[:10], good[:-1]]
    states += [good[:i] + [x] + good[i + 1:] for i in flags for x in (0.5, -1.0, math.nan, math.inf)]
    for state in states:
        message = refusal(py, "set_state", unflatten(state, layout(parameters)))
        assert message and refusal(c, "set_state", state) == message, state
        assert_same(c, py)  # unchanged
    assert refusal(c, "set_state", good + [0.0]) == (
        "a FuzzyFrictionController state of mode 3 has 25 values, not 24: it is not a state of this mode and "
        "layout version")
    for i in flags:  # -0.0 and 1.0 are false and true
        for x in (-0.0, 1.0):
            state = good[:i] + [x] + good[i + 1:]
            assert refusal(py, "set_state", unflatten(state, layout(parameters))) is None
            assert refusal(c, "set_state", state) is None
            assert_same(c, py)
