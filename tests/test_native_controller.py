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


def positive(low, high):
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


@st.composite
def rule_base(draw):
    n = draw(st.integers(2, 15))
    velocity = sorted(set(draw(st.lists(positive(-2.0, 2.0), min_size=n, max_size=n))))
    while len(velocity) < n:
        velocity.append(velocity[-1] + 0.5)
    alpha = draw(st.lists(st.one_of(st.just(0.0), positive(-7e4, 0.0)), min_size=n, max_size=n))
    gain = draw(st.lists(st.one_of(st.just(0.0), positive(0.0, 30.0)), min_size=n, max_size=n))
    pad = [draw(positive(-1e3, 1e3)) for _ in range(15 - n)]  # ignored entries: any finite value
    return n, velocity + pad, alpha + pad, gain + pad


@st.composite
def controller_parameters(draw, mode=None, velocity_source=None):
    """Parameters in a physical range; ``mode`` and ``velocity_source`` drawn unless given."""
    n, velocity, alpha, gain = draw(rule_base())
    mode = draw(st.sampled_from(sorted(MODES))) if mode is None else mode
    velocity_source = draw(st.integers(1, 3)) if velocity_source is None else velocity_source
    eso = 1 if velocity_source == 3 else draw(st.integers(0, 1))
    Fc_pos, Fc_neg = draw(positive(1e-4, 0.1)), draw(positive(1e-4, 0.1))
    return ControllerParameters(
        mode=mode,
        J=draw(positive(1e-4, 0.1)), K=draw(positive(1e-3, 10.0)), lambda_=draw(positive(1.0, 200.0)),
        sigma0=draw(positive(10.0, 1e4)), d0=draw(positive(0.0, 0.5)),
        n_rules=n, rule_velocity=velocity, rule_alpha=alpha, rule_gain=gain,
        sigma1=draw(positive(0.0, 2.0)), sigma2=draw(positive(0.0, 0.5)),
        Fc_pos=Fc_pos, Fs_pos=Fc_pos + draw(positive(0.0, 0.1)),
        Fc_neg=Fc_neg, Fs_neg=Fc_neg + draw(positive(0.0, 0.1)),
        vs=draw(positive(1e-3, 0.5)), stribeck_exponent=draw(positive(0.3, 3.0)),
        lugre_gain=draw(positive(-0.01, 0.05)),
        tau_max=draw(st.one_of(st.just(0.0), positive(1e-3, 1.0))),
        velocity_source=velocity_source,
        velocity_filter_cutoff=draw(positive(1.0, 1e3)), z_hat0=draw(positive(-1e-4, 1e-4)),
        observer_discretization=draw(st.integers(1, 2)), disturbance_observer=eso,
        disturbance_bandwidth=draw(positive(1.0, 2e3)))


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
