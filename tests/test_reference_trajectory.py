"""Reference trajectory: profiles, analytic derivatives, timing, state, validation."""
import dataclasses
import json
import math
import re

import numpy as np
import pytest

from servo_cosim.controller import ReferenceTrajectory, TrajectoryParameters
from servo_cosim.controller.trajectory import paper_profile, triangle_wave

H = 1e-3


def make(**overrides):
    trajectory = ReferenceTrajectory(TrajectoryParameters(**overrides))
    trajectory.reset()
    return trajectory


def check_derivatives(trajectory, times, dt=1e-6, rel=1e-6, abs_=1e-9):
    """Central differences of q and qd against the analytic qd and qdd."""
    for t in times:
        q_m, qd_m, _, _ = trajectory.evaluate(t - dt)
        q_p, qd_p, _, _ = trajectory.evaluate(t + dt)
        _, qd, qdd, _ = trajectory.evaluate(t)
        assert (q_p - q_m) / (2 * dt) == pytest.approx(qd, rel=rel, abs=abs_), t
        assert (qd_p - qd_m) / (2 * dt) == pytest.approx(qdd, rel=rel, abs=abs_ * 1e3), t


def test_declarations_and_metadata():
    assert ReferenceTrajectory.INPUTS == ()
    assert [x[0] for x in ReferenceTrajectory.OUTPUTS] == ["q_ref", "qd_ref", "qdd_ref", "tau_ref"]
    defaults = TrajectoryParameters()
    for f in dataclasses.fields(TrajectoryParameters):
        assert f.metadata["unit"] and f.metadata["description"]
        value = getattr(defaults, f.name)
        if isinstance(value, list):
            assert f.metadata["size"] == 16 and len(value) == 16 and all(type(x) is float for x in value)
        elif f.name in ("profile", "n_segments"):
            assert type(value) is int
        else:
            assert type(value) is float, f.name


def test_paper_profile_is_eq_13():
    trajectory = make()
    for t in np.linspace(0.0, 100.0, 1001):
        q, _, _, tau = trajectory.evaluate(t)
        assert q == pytest.approx(math.sin(2 * math.pi * 0.1 * t) * math.sin(2 * math.pi * 0.1 * t / 10.0),
                                  abs=1e-15)
        assert tau == 0.0
    # 100 s envelope period, many reversals at many speeds.
    qd = np.array([trajectory.evaluate(t)[1] for t in np.arange(0.0, 100.0, 0.01)])
    assert np.count_nonzero(np.diff(np.sign(qd)) != 0) >= 18
    a = 2 * math.pi * 0.1
    assert trajectory.evaluate(0.0)[:3] == pytest.approx((0.0, 0.0, 2 * a * (a / 10.0)))


def test_paper_profile_derivatives():
    check_derivatives(make(), np.linspace(0.1, 99.9, 97))
    check_derivatives(make(amplitude=0.3, frequency=0.5, envelope_ratio=4.0, offset=2.0),
                      np.linspace(0.1, 20.0, 41))
    q, qd, qdd = paper_profile(1.3, 2.0, 0.2, 5.0)
    assert make(amplitude=2.0, frequency=0.2, envelope_ratio=5.0).evaluate(1.3)[:3] == (q, qd, qdd)


def test_sine_profile():
    trajectory = make(profile=2, amplitude=0.4, frequency=2.0, offset=-0.1)
    t = 0.123
    q, qd, qdd, tau = trajectory.evaluate(t)
    w = 2 * math.pi * 2.0
    assert (q, qd, qdd) == pytest.approx((-0.1 + 0.4 * math.sin(w * t), 0.4 * w * math.cos(w * t),
                                          -0.4 * w * w * math.sin(w * t)))
    assert tau == 0.0
    check_derivatives(trajectory, np.linspace(0.01, 2.0, 50))


def segment_trajectory(**overrides):
    settings = dict(profile=3, n_segments=4, segment_velocity=[0.01, -0.02, 0.2, 0.001] + [0.0] * 12,
                    segment_duration=2.0, transition_time=0.5, offset=0.1)
    settings.update(overrides)
    return make(**settings)


def test_segments_hold_their_velocity():
    trajectory = segment_trajectory()
    for k, v in enumerate([0.01, -0.02, 0.2, 0.001]):
        for tau in (0.5, 1.0, 1.999):
            _, qd, qdd, _ = trajectory.evaluate(2.0 * k + tau)
            assert qd == pytest.approx(v, abs=1e-15) and qdd == 0.0
    # After the last segment: back to rest, position held.
    q_end = trajectory.evaluate(8.5)[0]
    for t in (8.5, 9.0, 50.0):
        q, qd, qdd, _ = trajectory.evaluate(t)
        assert (qd, qdd) == (0.0, 0.0) and q == pytest.approx(q_end, abs=1e-15)
    assert trajectory.evaluate(-1.0) == (0.1, 0.0, 0.0, 0.0)


def test_segments_are_smooth_and_consistent():
    trajectory = segment_trajectory()
    times = np.linspace(0.0, 10.0, 200001)
    values = np.array([trajectory.evaluate(t)[:3] for t in times])
    dt = times[1] - times[0]
    # Position is the integral of velocity, velocity the integral of acceleration (trapezoid rule).
    q_int = 0.1 + np.concatenate([[0.0], np.cumsum((values[1:, 1] + values[:-1, 1]) / 2 * dt)])
    v_int = np.concatenate([[0.0], np.cumsum((values[1:, 2] + values[:-1, 2]) / 2 * dt)])
    assert np.max(np.abs(q_int - values[:, 0])) < 1e-9
    assert np.max(np.abs(v_int - values[:, 1])) < 1e-7
    # Continuous position, velocity and acceleration: no jumps between samples.
    assert np.max(np.abs(np.diff(values[:, 0]))) < 0.2 * dt * 1.01
    assert np.max(np.abs(np.diff(values[:, 1]))) < 1.0 * dt  # |qdd| <= 1.5 |dv| / T = 0.66
    assert np.max(np.abs(np.diff(values[:, 2]))) < 1e-3
    check_derivatives(trajectory, [0.1, 0.3, 2.2, 4.4, 6.49, 8.25, 8.6])


def test_segments_without_transition_have_continuous_position():
    trajectory = segment_trajectory(transition_time=0.0)
    assert trajectory.evaluate(2.0 - 1e-12)[0] == pytest.approx(trajectory.evaluate(2.0)[0], abs=1e-12)
    assert trajectory.evaluate(2.0 - 1e-9)[1] == 0.01 and trajectory.evaluate(2.0)[1] == -0.02
    assert trajectory.evaluate(1.0)[0] == pytest.approx(0.1 + 0.01)


def test_segments_start_at_t_zero():
    """Segment 0 covers [0, D): with no transition its velocity holds from t = 0 on; before, rest."""
    trajectory = segment_trajectory(transition_time=0.0)
    assert trajectory.evaluate(0.0) == (0.1, 0.01, 0.0, 0.0)
    assert trajectory.evaluate(-1e-9) == (0.1, 0.0, 0.0, 0.0)
    assert segment_trajectory().evaluate(0.0) == (0.1, 0.0, 0.0, 0.0)  # the transition starts at rest


@pytest.mark.parametrize("transition", [0.0, 0.2])
def test_segment_index_survives_the_rounding_of_t_over_the_duration(transition):
    """t just below a segment boundary whose quotient t / D rounds up to the next index."""
    duration = 0.7
    t = 3.4999999999999996  # < 5 * 0.7 = 3.5, but t / 0.7 rounds to 5.0
    assert t < 5 * duration and int(t / duration) == 5
    velocities = [0.01 * (k + 1) * (-1) ** k for k in range(6)]
    trajectory = make(profile=3, n_segments=6, segment_velocity=velocities + [0.0] * 10,
                      segment_duration=duration, transition_time=transition, offset=0.1)
    q, qd, qdd, _ = trajectory.evaluate(t)
    assert (qd, qdd) == (velocities[4], 0.0)  # the end of segment 4, not the start of segment 5
    q_expected = 0.1 + sum(v * duration - 0.5 * (v - v_prev) * transition
                           for v, v_prev in zip(velocities[:5], [0.0] + velocities[:4]))
    assert q == pytest.approx(q_expected, rel=1e-12)


def test_default_segments_are_the_identification_grid():
    """16 segments of 4 s (transition 0.5 s): a 1-2-5 grid from 1e-3 to 0.2 rad/s, alternating sign."""
    p = TrajectoryParameters()
    grid = [0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2]
    assert p.segment_velocity == [s * v for v in grid for s in (1.0, -1.0)]
    assert (p.n_segments, p.segment_duration) == (16, 4.0)
    trajectory = make(profile=3)
    for k, v in enumerate(p.segment_velocity):
        _, qd, qdd, _ = trajectory.evaluate(4.0 * k + 3.0)
        assert (qd, qdd) == (v, 0.0)
    assert trajectory.evaluate(16 * 4.0 + 3.0)[1:3] == (0.0, 0.0)


def test_torque_triangle():
    trajectory = make(profile=4, torque_amplitude=0.04, torque_period=20.0)
    # the second period and negative times: periodic in t
    for t, expected in ((0.0, 0.0), (5.0, 0.04), (2.5, 0.02), (10.0, 0.0), (15.0, -0.04), (20.0, 0.0),
                        (25.0, 0.04), (17.5, -0.02), (30.0, 0.0), (32.5, -0.02), (37.5, -0.02), (-5.0, -0.04),
                        (-17.5, 0.02)):
        q, qd, qdd, tau = trajectory.evaluate(t)
        assert tau == pytest.approx(expected, abs=1e-15)
        assert (q, qd, qdd) == (0.0, 0.0, 0.0)
    taus = np.array([triangle_wave(t, 0.04, 20.0) for t in np.linspace(0, 40, 40001)])
    assert np.max(np.abs(np.diff(taus))) <= 4 * 0.04 / 20.0 * 1e-3 * 1.0001  # slope 4A/P, continuous


def test_step_profile():
    trajectory = make(profile=5, step_height=0.01, step_time=0.5, offset=0.2)
    assert trajectory.evaluate(0.4999) == (0.2, 0.0, 0.0, 0.0)
    assert trajectory.evaluate(0.5) == pytest.approx((0.21, 0.0, 0.0, 0.0), abs=1e-15)
    assert trajectory.evaluate(3.0)[0] == pytest.approx(0.21, abs=1e-15)


def test_timing_reset_and_step():
    trajectory = ReferenceTrajectory(TrajectoryParameters(profile=2, amplitude=1.0, frequency=1.0))
    trajectory.reset(0.25)
    assert trajectory.time == 0.25
    assert trajectory.q_ref == pytest.approx(1.0)  # outputs at the start time
    trajectory.step(0.25)
    assert trajectory.time == 0.5
    assert (trajectory.q_ref, trajectory.qd_ref, trajectory.qdd_ref, trajectory.tau_ref) == trajectory.evaluate(0.5)


def test_time_accumulates_without_drift():
    trajectory = make()
    for _ in range(100000):
        trajectory.step(H)
    assert trajectory.time == pytest.approx(100.0, abs=2e-14)
    assert trajectory.q_ref == pytest.approx(0.0, abs=1e-12)


def test_state_round_trip():
    trajectory = segment_trajectory()
    for _ in range(1234):
        trajectory.step(H)
    state = json.loads(json.dumps(trajectory.get_state()))
    other = ReferenceTrajectory(dataclasses.replace(trajectory.parameters))
    other.set_state(state)
    for _ in range(3000):
        trajectory.step(H)
        other.step(H)
        assert (other.time, other.q_ref, other.qd_ref, other.qdd_ref) == \
            (trajectory.time, trajectory.q_ref, trajectory.qd_ref, trajectory.qdd_ref)
    with pytest.raises(ValueError):
        other.set_state((2, 0.0))


@pytest.mark.parametrize("name,value", [
    ("profile", 0), ("profile", 6), ("frequency", 0.0), ("envelope_ratio", -1.0), ("n_segments", 0),
    ("n_segments", 17), ("segment_duration", 0.0), ("transition_time", -0.1), ("transition_time", 5.0),
    ("torque_period", 0.0), ("amplitude", math.nan), ("step_time", math.inf), ("profile", 1.5),
])
def test_validate_rejects_each_bad_parameter(name, value):
    p = TrajectoryParameters(**{name: value})
    with pytest.raises(ValueError, match=rf"\b{name}\b") as info:
        p.validate()
    assert repr(value) in str(info.value)
    with pytest.raises(ValueError):
        ReferenceTrajectory(p).reset()


def test_validate_checks_segment_entries():
    p = TrajectoryParameters()
    p.segment_velocity[3] = math.nan
    with pytest.raises(ValueError, match=r"segment_velocity\[4\]"):
        p.validate()
    with pytest.raises(ValueError, match="start_time"):
        ReferenceTrajectory().reset(math.nan)


VALIDATION_MESSAGES = [
    (dict(profile=0), "profile = 0 is invalid; allowed: 1 (paper), 2 (sine), 3 (segments), 4 (torque triangle), "
                      "5 (step)"),
    (dict(profile=1.5), "profile = 1.5 is invalid; allowed: an integer"),
    (dict(profile="3"), "profile = '3' is invalid; allowed: an integer"),
    (dict(profile=math.inf), "profile = inf is invalid; allowed: an integer"),
    (dict(profile=True), "profile = True is invalid; allowed: an integer"),
    (dict(n_segments=math.nan), "n_segments = nan is invalid; allowed: an integer"),
    (dict(step_height="x"), "step_height = 'x' is invalid; allowed: a finite real number"),
    (dict(offset=math.inf), "offset = inf is invalid; allowed: a finite real number"),
    (dict(segment_velocity=[0.0] * 15 + [math.inf]), "segment_velocity[16] = inf is invalid; allowed: a finite "
                                                     "real number"),
    (dict(segment_velocity=[0.0] * 15 + ["a"]), "segment_velocity[16] = 'a' is invalid; allowed: a finite "
                                                "real number"),
    (dict(frequency=0.0), "frequency = 0.0 is invalid; allowed: > 0"),
    (dict(n_segments=17), "n_segments = 17 is invalid; allowed: 1..16"),
    (dict(transition_time=5.0), "transition_time = 5.0 is invalid; allowed: 0 .. segment_duration = 4.0"),
    (dict(amplitude=True), "amplitude = True is invalid; allowed: a finite real number"),
    (dict(segment_velocity=[0.0] * 17), f"segment_velocity = {[0.0] * 17!r} is invalid; allowed: at most 16 entries"),
    (dict(segment_velocity=[0.0] * 3), "segment_velocity = [0.0, 0.0, 0.0] is invalid; allowed: at least "
                                       "n_segments = 16 entries"),
    (dict(segment_velocity=[0.0, True] + [0.0] * 14), "segment_velocity[2] = True is invalid; allowed: a finite "
                                                      "real number"),
]


def test_integral_floats_and_exactly_16_segments_are_valid():
    TrajectoryParameters(profile=3.0, n_segments=3.0, segment_velocity=[0.0] * 3).validate()
    TrajectoryParameters(n_segments=16, segment_velocity=[0.0] * 16, transition_time=4.0).validate()
    TrajectoryParameters(transition_time=0.0).validate()


@pytest.mark.parametrize("overrides, message", VALIDATION_MESSAGES)
def test_validation_messages_name_the_value_and_what_is_allowed(overrides, message):
    with pytest.raises(ValueError) as info:
        TrajectoryParameters(**overrides).validate()
    assert str(info.value) == "TrajectoryParameters: " + message


def test_step_and_state_messages():
    trajectory = make()
    for h in (0.0, 2.0):
        with pytest.raises(ValueError) as info:
            trajectory.step(h)
        assert str(info.value) == f"h = {h!r} is out of range: the communication step must be > 0 and <= 1.0 s"
    with pytest.raises(ValueError) as info:
        ReferenceTrajectory().reset(math.nan)
    assert str(info.value) == "ReferenceTrajectory: start_time = nan is invalid; allowed: finite"
    with pytest.raises(FloatingPointError) as info:
        make(profile=2, amplitude=1e308, frequency=1e300)
    assert str(info.value) == ("ReferenceTrajectory: the outputs at t = 0.0 s are not finite (0.0, inf, nan, 0.0); "
                               "profile 2 uses amplitude = 1e+308, frequency = 1e+300, offset = 0.0: "
                               "bring them to a physical scale")
    with pytest.raises(ValueError) as info:
        trajectory.set_state((2, 0.0))
    assert str(info.value) == "not a ReferenceTrajectory state (named values expected, got (2, 0.0))"


def test_a_fresh_trajectory_is_at_rest_at_t_zero_and_configures_on_first_use():
    """Before reset: time 0 and zero outputs (the FMU's start values, which a host may read before
    initialization ends); evaluate and step then read the parameters themselves."""
    fresh = ReferenceTrajectory()
    assert fresh.get_state() == {"state_of": "ReferenceTrajectory", "version": 2, "time": 0.0, "carry": 0.0,
                                 "q_ref": 0.0, "qd_ref": 0.0, "qdd_ref": 0.0, "tau_ref": 0.0}
    assert fresh.evaluate(2.5) == make().evaluate(2.5)
    started = make()
    for _ in range(5):
        fresh.step(H)
        started.step(H)
    assert fresh.get_state() == started.get_state()


def test_parameters_are_read_on_reset():
    trajectory = make(profile=2, amplitude=0.5, frequency=1.0)
    before = trajectory.evaluate(0.1)
    trajectory.parameters.amplitude = 2.0
    assert trajectory.evaluate(0.1) == before
    trajectory.reset()
    assert trajectory.evaluate(0.1)[:3] == pytest.approx(tuple(4.0 * x for x in before[:3]), rel=1e-15, abs=0.0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_an_infinite_output_of_either_sign_is_refused_and_the_step_undone(sign):
    trajectory = make(profile=5, offset=sign * 1e308, step_height=sign * 1e308, step_time=0.5)
    assert trajectory.q_ref == sign * 1e308  # finite at t = 0
    state = trajectory.get_state()
    with pytest.raises(FloatingPointError, match=rf"not finite \({'-' if sign < 0 else ''}inf, 0.0, 0.0, 0.0\)"):
        trajectory.step(0.5)
    assert trajectory.get_state() == state


def test_the_largest_communication_step_is_accepted():
    trajectory = make()
    trajectory.step(ReferenceTrajectory.MAX_COMMUNICATION_STEP)
    assert trajectory.time == 1.0 and trajectory.q_ref == trajectory.evaluate(1.0)[0]
    with pytest.raises(ValueError, match="out of range"):
        trajectory.step(math.nextafter(1.0, 2.0))


def _edited_state(edit):
    state = make().get_state()
    edit(state)
    return state


@pytest.mark.parametrize("state, fragment", [
    ((1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), "not a ReferenceTrajectory state (named values expected"),
    (_edited_state(lambda s: s.update(version=1)), "it has state_of 'ReferenceTrajectory', version 1"),
    (_edited_state(lambda s: s.update(state_of="FuzzyFrictionController")), "it has state_of 'FuzzyFrictionController'"),
    (_edited_state(lambda s: s.pop("carry")), "the entries carry missing"),
    (_edited_state(lambda s: s.update(phase=0.0)), "the unknown phase"),
    (_edited_state(lambda s: s.update(time="0")), "time = '0' is not a number"),
])
def test_set_state_refuses_another_version_or_layout(state, fragment):
    trajectory = make()
    for _ in range(3):
        trajectory.step(H)
    before = trajectory.get_state()
    with pytest.raises(ValueError, match=re.escape(fragment)):
        trajectory.set_state(state)
    assert trajectory.get_state() == before
