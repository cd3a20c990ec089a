"""Property: whatever parameters and inputs a host sends, every FMI call of every
servo-cosim FMU ends in fmi2OK or in a clean fmi2Error with a message.

hypothesis draws parameter sets (mostly near the defaults, some zero, negative,
huge, NaN or infinite) and sequences of inputs and communication steps, and
drives each FMU through fmpy. Checked on every example:

* no status but OK or Error (no Warning, Discard, Fatal) and no crash;
* an Error comes with a logged message; at initialization it names a
  parameter of the FMU;
* after an OK doStep every output is finite; a refused doStep leaves the
  outputs as they were.

The examples are derandomized (the same every run); set SERVO_COSIM_EXPLORE=1 to
draw new ones. Hangs are excluded by construction: a joint step gives up after
``servo_cosim.plant.integrator.MAX_SUBSTEPS`` sub-steps (tested in test_fmu_lifecycle.py).
"""
import math
import os
import re

from hypothesis import HealthCheck, event, given, settings, strategies as st
import pytest

from servo_cosim import build_fmus
from fmi_driver import ERROR, OK, Driver, all_finite

SPECIAL = [0.0, -1.0, 1e-300, 1e300, -1e300, math.nan, math.inf, -math.inf]


@pytest.fixture(scope="module")
def drivers(extracted_fmus):
    """FMU name -> one Driver, reused across examples through fmi2Reset."""
    out = {name: Driver(*extracted_fmus[name], instance_name="property") for name in build_fmus.FMUS}
    yield out
    for d in out.values():
        d.free()


def real_near(default):
    """A Real parameter: mostly a scaled default (sign flips included), sometimes a special value."""
    scale = default if default != 0.0 else 1.0
    return st.one_of(
        st.floats(-3.0, 3.0).map(lambda f: scale * f),
        st.sampled_from(SPECIAL),
        st.floats(allow_nan=True, allow_infinity=True))


def parameter_sets(d):
    """Up to six parameters of Driver ``d`` with drawn values."""
    choices = []
    for v in d.md.modelVariables:
        if v.causality != "parameter":
            continue
        if v.type == "Integer":
            choices.append(st.tuples(st.just(v.name), st.integers(-3, 20)))
        else:
            choices.append(st.tuples(st.just(v.name), real_near(float(v.start))))
    return st.lists(st.one_of(choices), max_size=6).map(dict)


def input_values():
    return st.one_of(st.floats(-2.0, 2.0), st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True))


def communication_steps():
    return st.one_of(st.sampled_from([1e-3, 1e-3, 1e-3, 1e-4, 1e-2]), st.sampled_from(SPECIAL[:2] + SPECIAL[5:]),
                     st.floats(-0.01, 0.05), st.just(2.0))


def parameter_names(d):
    """Base names (``rule_velocity`` for ``rule_velocity[3]``) of d's parameters."""
    return {re.sub(r"\[\d+\]$", "", v.name) for v in d.md.modelVariables if v.causality == "parameter"}


def exercise(d, parameters, steps):
    """One example: reset, initialize with ``parameters``, then run ``steps``."""
    d.ok("reset")
    outcome, messages = d.start(parameters)
    if outcome == ERROR:
        event("refused at initialization")
        assert messages, "fmi2Error at initialization without a message"
        named = parameter_names(d)
        assert any(re.search(rf"\b{re.escape(n)}(\[\d+\])? = ", m) for m in messages for n in named), messages
        return
    outputs = d.names("output")
    t = 0.0
    for inputs, h in steps:
        assert d.set_inputs(dict(zip(d.names("input"), inputs)))[0] == OK if d.names("input") else True
        before = d.get(outputs)
        outcome, messages, _ = d.call("doStep", t, h)
        after = d.get(outputs)
        if outcome == OK:
            assert all_finite(after), dict(zip(outputs, after))
            t += h
        else:
            event("a doStep refused")
            assert messages, "fmi2Error at doStep without a message"
            assert [repr(x) for x in after] == [repr(x) for x in before]  # refused: nothing changed
            return
    event("every doStep accepted")


def example_settings(n):
    return settings(max_examples=n, deadline=None, derandomize=os.environ.get("SERVO_COSIM_EXPLORE") is None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.mark.parametrize("name", list(build_fmus.FMUS))
def test_every_call_ends_in_ok_or_a_clean_error(drivers, name):
    d = drivers[name]
    n_inputs = len(d.names("input"))

    @example_settings(150)
    @given(parameters=parameter_sets(d),
           steps=st.lists(st.tuples(st.lists(input_values(), min_size=n_inputs, max_size=n_inputs),
                                    communication_steps()), max_size=8))
    def check(parameters, steps):
        exercise(d, parameters, steps)

    check()


@pytest.mark.parametrize("name", ["FrictionJoint", "FuzzyFrictionController"])
def test_valid_parameters_and_wild_inputs_never_give_a_non_finite_output(drivers, name):
    # Default parameters, so every example reaches the stepping phase.
    d = drivers[name]
    n_inputs = len(d.names("input"))

    @example_settings(150)
    @given(steps=st.lists(st.tuples(st.lists(input_values(), min_size=n_inputs, max_size=n_inputs),
                                    communication_steps()), min_size=1, max_size=12))
    def check(steps):
        exercise(d, {}, steps)

    check()
