"""The FrictionJoint core in C (fmu_src/native_fmus/FrictionJoint) against plant.FrictionJoint, bit for bit.

Both cores get the same parameters, inputs and steps; after every step their outputs and
their states (``get_state``, the C one flattened to doubles) must be the same doubles,
compared as bytes. hypothesis draws the parameters of every law (the static law's stick
band, the LuGre kernel with and without the square Stribeck exponent, random TS rules,
GMS elements), the torques and the steps, and a state round trip in the middle of each
run; the paper scenario's torque history is replayed into every law. The refusals
(parameters, steps, states) must carry the Python core's messages and leave the C core
as it was. The C Mersenne Twister and fsum are checked against ``random.Random`` and
``math.fsum``.
"""
import copy
import ctypes
import importlib.util
import math
import os
import random
import struct

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from native_core import NativeCore, compile_core
from servo_cosim.plant import DAHL, GMS, LOCAL_TS, LUGRE, STATIC, FrictionJoint, JointParameters
from servo_cosim.plant.joint import state_layout

SOURCES = ["FrictionJoint/joint.c", "FrictionJoint/laws.c", "FrictionJoint/friction.c", "FrictionJoint/integrator.c",
           "FrictionJoint/parameters.c", "common/pyfloat.c", "common/pyrandom.c", "common/pymath.c",
           "common/pynumbers.c"]
OUTPUTS = ("q", "qd", "qdd", "friction_torque", "bristle_state", "q_measured", "qd_measured")
LAWS = (STATIC, DAHL, LUGRE, LOCAL_TS, GMS)
SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def bits(values):
    """The doubles of ``values`` as bytes: equal only when every bit is (signed zeros, NaNs)."""
    values = [float(x) for x in values]
    return struct.pack(f"{len(values)}d", *values)


def native(p):
    """A C core with the parameters ``p`` (a JointParameters), reset."""
    core = NativeCore("FrictionJoint", SOURCES)
    set_parameters(core, p)
    core.reset()
    return core


def set_parameters(core, p):
    for name, value in vars(p).items():
        if isinstance(value, list):
            for i, x in enumerate(value):
                core[f"{name}[{i + 1}]"] = x
        else:
            core[name] = value


def typed(p, state):
    """The C core's flat doubles as Python's get_state() types them (ints, bools, floats)."""
    values, position = [int(state[0])], 1
    for field in state_layout(p).fields:
        count = field.size or 1
        entries = state[position:position + count]
        position += count
        if field.name == "sensing":
            values += list(entries[:2]) + [int(x) for x in entries[2:]]
        elif field.kind in (int, bool):
            values += [field.kind(int(x)) for x in entries]
        else:
            values += list(entries)
    return tuple(values)


def outcome(action):
    """The message of the exception ``action()`` raises, or None."""
    try:
        action()
    except (ValueError, ArithmeticError) as error:
        return str(error)
    return None


def assert_same(joint, core, where=""):
    assert bits(getattr(joint, n) for n in OUTPUTS) == bits(core[n] for n in OUTPUTS), where
    assert bits(joint.get_state()) == bits(core.get_state()), where


def step_both(joint, core, tau, tau_load, h, states=True):
    """One step of both with the same inputs: the same refusal (message) or none, the same outputs and
    (``states``) the same states; a refused step leaves the C core as it was. Returns the message or None."""
    joint.tau, joint.tau_load = tau, tau_load
    core["tau"], core["tau_load"] = tau, tau_load
    before = core.get_state() if states else None
    expected = outcome(lambda: joint.step(h))
    assert outcome(lambda: core.step(h)) == expected
    where = f"tau={tau!r} tau_load={tau_load!r} h={h!r}"
    if states:
        if expected is not None:  # the inputs (entries 5 and 6) aside
            assert bits(core.get_state()[7:]) == bits(before[7:]), where
        assert_same(joint, core, where)
    else:
        assert bits(getattr(joint, n) for n in OUTPUTS) == bits(core[n] for n in OUTPUTS), where
    return expected


# ---------------------------------------------------------------- strategies

def floats(low, high):
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


def zero_or(low, high):
    return st.one_of(st.just(0.0), floats(low, high))


@st.composite
def joint_parameters(draw, law):
    """Valid parameters of ``law`` around the default plant: levels, tolerances, noise and the law's own."""
    p = JointParameters(friction_model=law)
    p.J = draw(floats(2e-4, 5e-3))
    p.sigma0 = draw(floats(100.0, 5000.0))
    p.sigma1 = draw(zero_or(0.01, 3.0))
    p.sigma2 = draw(zero_or(0.001, 0.2))
    coulomb_low = 0.0 if law in (STATIC, LOCAL_TS) else 0.002
    p.Fc_pos = draw(floats(coulomb_low, 0.05))
    p.Fs_pos = p.Fc_pos + draw(zero_or(0.001, 0.08))
    p.Fc_neg = draw(floats(coulomb_low, 0.05))
    p.Fs_neg = p.Fc_neg + draw(zero_or(0.001, 0.08))
    p.vs = draw(floats(0.002, 0.1))
    p.stribeck_exponent = draw(st.one_of(st.just(2.0), floats(0.5, 4.0)))
    p.karnopp_velocity = draw(floats(1e-5, 1e-3))
    p.encoder_resolution = draw(zero_or(1e-6, 1e-3))
    p.q0 = draw(floats(-1.0, 1.0))
    p.qd0 = draw(st.one_of(st.just(0.0), floats(-0.3, 0.3)))
    p.z0 = draw(st.one_of(st.just(0.0), floats(-1e-4, 1e-4)))
    p.rel_tol = draw(floats(1e-9, 1e-4))
    p.abs_tol_q = draw(floats(1e-12, 1e-8))
    p.abs_tol_qd = draw(floats(1e-10, 1e-6))
    p.position_noise_std = draw(zero_or(1e-7, 1e-4))
    p.velocity_noise_std = draw(zero_or(1e-6, 1e-3))
    p.noise_seed = draw(st.integers(0, 2 ** 31 - 1))
    if law == LOCAL_TS:
        n = draw(st.integers(2, 15))
        velocities = sorted(draw(st.lists(floats(-1.5, 1.5), min_size=n, max_size=n, unique=True)))
        p.ts_n_rules = n
        p.ts_rule_velocity = velocities + [0.0] * (15 - n)
        p.ts_rule_alpha = draw(st.lists(floats(-3e4, 0.0), min_size=n, max_size=n)) + [0.0] * (15 - n)
    if law == GMS:
        n = draw(st.integers(1, 8))
        weights = draw(st.lists(floats(0.1, 1.0), min_size=n, max_size=n))
        p.gms_n_elements = n
        p.gms_stiffness = draw(st.lists(floats(10.0, 2000.0), min_size=n, max_size=n)) + [0.0] * (8 - n)
        p.gms_fraction = [w / math.fsum(weights) for w in weights] + [0.0] * (8 - n)
        p.gms_attraction = draw(floats(1.0, 100.0))
    return p


inputs = st.lists(st.tuples(floats(-0.3, 0.3), st.one_of(st.just(0.0), floats(-0.05, 0.05)),
                            st.one_of(st.sampled_from([1e-3, 1e-4, 5e-3]), floats(1e-5, 0.02))),
                  min_size=2, max_size=40)


# ---------------------------------------------------------------- runs

@pytest.mark.parametrize("law", LAWS)
@SETTINGS
@given(data=st.data())
def test_random_runs_with_a_state_round_trip_are_bit_identical(law, data):
    p = data.draw(joint_parameters(law))
    steps = data.draw(inputs)
    joint, core = FrictionJoint(copy.deepcopy(p)), native(p)
    assert_same(joint, core, "after reset")
    middle = len(steps) // 2
    for tau, tau_load, h in steps[:middle]:
        step_both(joint, core, tau, tau_load, h)
    # get_state in the middle, set_state into fresh cores; the C state read back by Python too.
    state = core.get_state()
    assert bits(state) == bits(joint.get_state())
    joint_copy, core_copy = FrictionJoint(copy.deepcopy(p)), native(p)
    joint_copy.set_state(typed(p, state))
    core_copy.set_state(state)
    assert_same(joint_copy, core_copy, "after set_state")
    for tau, tau_load, h in steps[middle:]:
        step_both(joint, core, tau, tau_load, h)
        step_both(joint_copy, core_copy, tau, tau_load, h)
    assert bits(core.get_state()) == bits(core_copy.get_state())


@pytest.mark.parametrize("law", LAWS)
def test_default_parameters_with_noise_over_a_sine_torque(law):
    p = JointParameters(friction_model=law, position_noise_std=1e-6, velocity_noise_std=1e-4,
                        encoder_resolution=1e-5, noise_seed=12345)
    joint, core = FrictionJoint(copy.deepcopy(p)), native(p)
    velocities = []
    for k in range(800):
        step_both(joint, core, 0.1 * math.sin(k * 8e-3) + 0.03 * math.sin(k * 0.05), 0.0, 1e-3, states=k % 50 == 0)
        velocities.append(joint.qd)
    assert_same(joint, core)
    assert max(velocities) > 0.1 and min(velocities) < -0.1  # it slid both ways


def _paper_history():
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks",
                        "plant_accuracy.py")
    spec = importlib.util.spec_from_file_location("plant_accuracy_benchmark", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench.record_history("paper", LUGRE, 4.0)


@pytest.fixture(scope="module")
def paper_history():
    """The applied torque of the paper scenario's closed loop every 1 ms, and its plant parameters."""
    return _paper_history()


@pytest.mark.parametrize("law", LAWS)
def test_the_paper_plant_input_history_is_bit_identical(paper_history, law):
    torques, p = paper_history
    p = copy.deepcopy(p)
    p.friction_model = law
    joint, core = FrictionJoint(copy.deepcopy(p)), native(p)
    for k, tau in enumerate(torques):
        step_both(joint, core, float(tau), 0.0, 1e-3, states=k % 200 == 0)
    assert_same(joint, core)
    assert len(torques) == 4000


# ---------------------------------------------------------------- refusals

@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("tau, tau_load, h", [
    (0.1, 0.0, 0.0), (0.1, 0.0, -1e-3), (0.1, 0.0, 1.0000000000000002), (0.1, 0.0, 2.0), (0.1, 0.0, math.nan),
    (0.1, 0.0, math.inf), (math.nan, 0.0, 1e-3), (math.inf, 0.0, 1e-3), (0.0, -math.inf, 1e-3),
    (1e308, 1e308, 1e-3),  # the sum overflows
    (1e300, 0.0, 1e-3), (1e200, 0.0, 1e-3), (1e30, 0.0, 1e-3),  # the integration overflows or stalls
    (0.2, 0.0, 1.0),  # the largest step
])
def test_refused_steps_have_the_python_message_and_change_nothing(law, tau, tau_load, h):
    p = JointParameters(friction_model=law)
    joint, core = FrictionJoint(copy.deepcopy(p)), native(p)
    step_both(joint, core, 0.05, 0.0, 1e-3)
    step_both(joint, core, tau, tau_load, h)
    step_both(joint, core, 0.05, 0.0, 1e-3)  # and both go on alike


@pytest.mark.parametrize("law", [DAHL, LUGRE])
def test_too_many_substeps_is_refused_with_the_python_message(law):
    p = JointParameters(friction_model=law, rel_tol=1e-12, abs_tol_q=1e-20, abs_tol_qd=1e-18)
    joint, core = FrictionJoint(copy.deepcopy(p)), native(p)
    assert "internal sub-steps" in step_both(joint, core, 0.2, 0.0, 1.0)


def _bad_parameters():
    """(law, field edits) of parameter sets validate() refuses, one problem each."""
    cases = [{"J": 0.0}, {"J": -1.0}, {"J": math.nan}, {"J": math.inf}, {"friction_model": 0},
             {"friction_model": 6}, {"sigma0": 0.0}, {"sigma1": -1.0}, {"sigma2": -0.1}, {"Fc_pos": -0.01},
             {"Fc_neg": -1.0}, {"vs": 0.0}, {"stribeck_exponent": 0.05}, {"stribeck_exponent": 11.0},
             {"karnopp_velocity": 0.0}, {"encoder_resolution": -1e-3}, {"q0": math.nan}, {"qd0": math.inf},
             {"z0": -math.inf}, {"ts_n_rules": 1}, {"ts_n_rules": 16}, {"gms_n_elements": 0},
             {"gms_n_elements": 9}, {"gms_attraction": 0.0}, {"rel_tol": 1e-13}, {"rel_tol": 0.1},
             {"abs_tol_q": 0.0}, {"abs_tol_qd": -1.0}, {"position_noise_std": -1.0},
             {"velocity_noise_std": math.nan}, {"noise_seed": -1}, {"Fs_pos": 0.01}, {"Fs_neg": 0.0},
             {"Fs_pos": 0.01, "sigma0": 0.0}, {("ts_rule_velocity", 3): math.nan},
             {("ts_rule_velocity", 4): -0.2}, {("ts_rule_velocity", 7): 0.2}, {("ts_rule_alpha", 2): 1.0},
             {("gms_stiffness", 2): 0.0}, {("gms_fraction", 1): -0.1}, {("gms_fraction", 4): 0.3},
             {("gms_fraction", 8): math.nan}, {("gms_fraction", 5): 1.0}, {"gms_n_elements": 3},
             {"encoder_resolution": 5e-324, "q0": 1.0}]  # valid, but the first reading has no integer
    yield from ((LUGRE, case) for case in cases)
    for law in LAWS:  # the laws that divide by g(v) need a Coulomb level
        yield law, {"Fc_pos": 0.0, "Fs_pos": 0.0}
        yield law, {"Fc_neg": 0.0}


@pytest.mark.parametrize("law, edits", list(_bad_parameters()))
def test_refused_parameters_have_the_python_message(law, edits):
    p = JointParameters(friction_model=law)
    for key, value in edits.items():
        if isinstance(key, tuple):
            getattr(p, key[0])[key[1] - 1] = value
        else:
            setattr(p, key, value)
    core = native(JointParameters(friction_model=law))
    core.step(1e-3)
    before = core.get_state()
    expected = outcome(lambda: FrictionJoint(copy.deepcopy(p)))
    set_parameters(core, p)
    assert outcome(core.reset) == expected
    if expected is not None:
        assert bits(core.get_state()) == bits(before)  # a refused reset keeps the core as it was
    else:  # accepted (a law that needs no Coulomb level): the same start
        assert_same(FrictionJoint(copy.deepcopy(p)), core)


@pytest.mark.parametrize("law", [STATIC, LUGRE])
def test_a_reading_that_fails_after_the_step_fails_alike(law):
    """The readings come after the step is committed: both cores raise, and both have moved."""
    p = JointParameters(friction_model=law, encoder_resolution=5e-324)
    joint, core = FrictionJoint(copy.deepcopy(p)), native(p)
    joint.tau = core["tau"] = 0.2
    expected = outcome(lambda: joint.step(1e-3))
    assert expected == "cannot convert float infinity to integer"
    assert outcome(lambda: core.step(1e-3)) == expected
    assert joint.q > 0.0
    assert_same(joint, core)


def test_no_state_before_the_first_reset():
    core = NativeCore("FrictionJoint", SOURCES)
    assert core.get_state() == ()


def _bad_states(law, state):
    """(description, state) of states set_state refuses, made from a valid ``state`` (Python's types)."""
    s = list(state)
    n_law = len(s) - 9 - 627
    word0, index = len(s) - 625, len(s) - 1

    def edit(position, value):
        t = list(s)
        t[position] = value
        return t

    yield "empty", []
    yield "version", edit(0, 3)
    yield "version float", edit(0, 3.5)
    yield "other law", edit(1, LUGRE if law != LUGRE else DAHL)
    yield "law not an int", edit(1, 2.5)
    yield "short", s[:-1]
    yield "long", s + [0]
    yield "very short", s[:5]
    yield "q nan", edit(2, math.nan)
    yield "h_sub inf", edit(4, math.inf)
    yield "friction_torque -inf", edit(8, -math.inf)
    yield "q_measured nan", edit(9 + n_law, math.nan)
    yield "word too large", edit(word0 + 3, 2 ** 32)
    yield "word negative", edit(word0 + 600, -1)
    yield "word fraction", edit(word0, 0.5)
    yield "index too large", edit(index, 625)
    yield "index negative", edit(index, -1)
    yield "all words zero", s[:word0] + [0] * 624 + [s[index]]
    if law == STATIC:
        yield "stuck not a bool", edit(9, 2)
        yield "direction not an int", edit(10, 0.5)
    elif law == GMS:
        yield "force nan", edit(10, math.nan)
        yield "slipping not a bool", edit(9 + n_law - 1, 3)
    else:
        yield "z inf", edit(9, math.inf)


@pytest.mark.parametrize("law", LAWS)
def test_refused_states_have_the_python_message_and_change_nothing(law):
    p = JointParameters(friction_model=law, position_noise_std=1e-6)
    joint, core = FrictionJoint(copy.deepcopy(p)), native(p)
    for _ in range(5):
        step_both(joint, core, 0.07, 0.0, 1e-3)
    before = core.get_state()
    for description, state in _bad_states(law, joint.get_state()):
        expected = outcome(lambda: joint.set_state(state))
        assert expected is not None, description
        assert outcome(lambda: core.set_state([float(x) for x in state])) == expected, description
        assert bits(core.get_state()) == bits(before), description
    assert_same(joint, core)


# ---------------------------------------------------------------- the generator and fsum

class _Generator(ctypes.Structure):
    _fields_ = [("words", ctypes.c_uint32 * 624), ("index", ctypes.c_int)]


@pytest.fixture(scope="module")
def library():
    lib = ctypes.CDLL(str(compile_core("FrictionJoint", SOURCES)))
    lib.pyrandom_seed.argtypes = [ctypes.POINTER(_Generator), ctypes.c_ulonglong]
    lib.pyrandom_random.argtypes = [ctypes.POINTER(_Generator)]
    lib.pyrandom_random.restype = ctypes.c_double
    lib.pyrandom_normalvariate.argtypes = [ctypes.POINTER(_Generator), ctypes.c_double, ctypes.c_double]
    lib.pyrandom_normalvariate.restype = ctypes.c_double
    lib.py_fsum.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.c_size_t, ctypes.POINTER(ctypes.c_double),
                            ctypes.POINTER(ctypes.c_char_p)]
    return lib


@settings(max_examples=100, deadline=None)
@given(seed=st.one_of(st.integers(0, 2 ** 31 - 1), st.integers(0, 2 ** 64 - 1),
                      st.sampled_from([0, 1, 2 ** 31 - 1, 2 ** 32 - 1, 2 ** 32, 2 ** 64 - 1])),
       sigma=floats(1e-9, 10.0))
def test_the_generator_is_random_Random(library, seed, sigma):
    generator = _Generator()
    library.pyrandom_seed(ctypes.byref(generator), seed)
    reference = random.Random(seed)
    assert tuple(generator.words) + (generator.index,) == reference.getstate()[1]
    assert bits(library.pyrandom_random(ctypes.byref(generator)) for _ in range(50)) == bits(
        reference.random() for _ in range(50))
    assert bits(library.pyrandom_normalvariate(ctypes.byref(generator), 0.0, sigma) for _ in range(700)) == bits(
        reference.normalvariate(0.0, sigma) for _ in range(700))  # past a regeneration of the 624 words
    assert tuple(generator.words) + (generator.index,) == reference.getstate()[1]


def _fsum_c(library, values):
    array = (ctypes.c_double * max(len(values), 1))(*values)
    total, error = ctypes.c_double(), ctypes.c_char_p()
    if library.py_fsum(array, len(values), ctypes.byref(total), ctypes.byref(error)) != 0:
        return error.value.decode()
    return total.value


def _fsum_python(values):
    try:
        return math.fsum(values)
    except (ValueError, OverflowError) as error:
        return str(error)


@settings(max_examples=300, deadline=None)
@given(values=st.lists(st.one_of(st.floats(), st.floats(-1e3, 1e3), st.floats(-1e-300, 1e-300),
                                 st.sampled_from([1e308, -1e308, 1e16, 1.0, -1.0, 2.0 ** -1074, 0.1])),
                       max_size=30))
def test_fsum_is_math_fsum(library, values):
    got, expected = _fsum_c(library, values), _fsum_python(values)
    if isinstance(expected, str):
        assert got == expected
    else:
        assert bits([got]) == bits([expected]) or (math.isnan(got) and math.isnan(expected))


def test_fsum_corner_cases(library):
    for values in ([1e308, 1e308], [math.inf, -math.inf], [math.inf, 1.0], [math.nan, 1.0], [],
                   [1.0, 1e100, 1.0, -1e100], [1e16, 1.0, 1e-16], [0.1] * 10, [-0.0], [-0.0, 0.0]):
        got, expected = _fsum_c(library, values), _fsum_python(values)
        if isinstance(expected, float) and math.isnan(expected):
            assert math.isnan(got)
        elif isinstance(expected, str):
            assert got == expected, values
        else:
            assert bits([got]) == bits([expected]), values
