"""Reference trajectory generator (docs/method.md#reference-trajectory, docs/method.md#identification).

Outputs ``q_ref`` [rad], ``qd_ref`` [rad/s], ``qdd_ref`` [rad/s2] with analytic
derivatives, and ``tau_ref`` [N.m] for open-loop torque experiments. Profiles
(integer ``profile``), all functions of absolute time ``t``:

1. The paper's eq. 13 (default): ``q = offset + A sin(2 pi f t) sin(2 pi f t / N)``,
   ``A = 1 rad``, ``f = 0.1 Hz``, ``N = envelope_ratio = 10``.
2. Sine: ``q = offset + A sin(2 pi f t)``.
3. Constant-velocity segments for Stribeck identification: segment ``k``
   (``k = 0 .. n_segments - 1``) covers ``[k D, (k + 1) D)`` with
   ``D = segment_duration``; in its first ``transition_time`` the velocity
   moves from the previous segment's velocity (0 before the first) to
   ``segment_velocity[k]`` along a smoothstep ``3 x^2 - 2 x^3``, so position,
   velocity and acceleration are continuous (acceleration is 0 at both ends of
   a transition; ``transition_time = 0`` gives velocity steps with continuous
   position). After the last segment the velocity returns to 0 the same way
   and the position is then held. Before ``t = 0`` the position is ``offset``.
4. Slow torque triangle for the presliding (Dahl) curve: ``tau_ref`` rises
   from 0 to ``torque_amplitude`` at ``P/4``, falls to ``-torque_amplitude``
   at ``3P/4`` and returns to 0 at ``P`` (``P = torque_period``), periodically;
   ``q_ref = offset``, ``qd_ref = qdd_ref = 0``.
5. Step: ``q_ref = offset + step_height`` for ``t >= step_time``, ``offset``
   before; ``qd_ref = qdd_ref = 0`` (the impulse is not represented).

``tau_ref`` is 0 except in profile 4.

Timing: :meth:`ReferenceTrajectory.reset` sets the time and the outputs at
the start time; after ``step(h)`` the time is ``t + h`` and the outputs
belong to ``t + h``. Time is accumulated with compensated summation so that
100 000 steps of 1 ms land on 100 s to the last bit or two.

Standard library only: this module runs inside the trajectory FMU.
"""
from dataclasses import dataclass, field, fields
import math

from .parameters import _meta, range_problem  # the one way to declare a parameter and its range
from .state import StateField, StateLayout

__all__ = [
    "MAX_SEGMENTS",
    "PROFILES",
    "TrajectoryParameters",
    "ReferenceTrajectory",
    "paper_profile",
    "sine_profile",
    "triangle_wave",
]

#: Fixed size of the segment velocity array (FMU exposes segment_velocity[1]..[16]).
MAX_SEGMENTS = 16

PROFILES = {
    1: "paper eq. 13: A sin(2 pi f t) sin(2 pi f t / N)",
    2: "sine",
    3: "constant-velocity segments",
    4: "torque triangle (q_ref constant)",
    5: "position step",
}

_TWO_PI = 2.0 * math.pi

#: Default identification velocities [rad/s]: a 1-2-5 grid from 1e-3 to 0.2
#: rad/s, alternating in sign so that the joint stays near its start.
DEFAULT_SEGMENT_VELOCITY = (0.001, -0.001, 0.002, -0.002, 0.005, -0.005, 0.01, -0.01,
                            0.02, -0.02, 0.05, -0.05, 0.1, -0.1, 0.2, -0.2)


# Largest communication step [s]: the reference feeds a 1 kHz servo loop, and a step
# of seconds is a mistake (a time in ms given as s) rather than a request.
MAX_COMMUNICATION_STEP = 1.0

# The parameters each profile's outputs depend on (named when an output is not finite).
_PROFILE_PARAMETERS = {
    1: ("amplitude", "frequency", "envelope_ratio", "offset"),
    2: ("amplitude", "frequency", "offset"),
    3: ("segment_velocity", "segment_duration", "transition_time", "offset"),
    4: ("torque_amplitude", "torque_period", "offset"),
    5: ("step_height", "offset"),
}


def paper_profile(t, amplitude, frequency, envelope_ratio):
    """The paper's eq. 13 and its analytic derivatives.

    ``q = A sin(a t) sin(b t)`` with ``a = 2 pi f`` and ``b = a / N``.

    Parameters
    ----------
    t : float
        Time [s].
    amplitude : float
        ``A`` [rad].
    frequency : float
        ``f`` [Hz].
    envelope_ratio : float
        ``N`` [1]: the envelope's period is ``N / f``.

    Returns
    -------
    tuple of float
        ``(q, qd, qdd)`` [rad, rad/s, rad/s2].
    """
    a = _TWO_PI * frequency
    b = a / envelope_ratio
    sa, ca = math.sin(a * t), math.cos(a * t)
    sb, cb = math.sin(b * t), math.cos(b * t)
    q = amplitude * sa * sb
    qd = amplitude * (a * ca * sb + b * sa * cb)
    qdd = amplitude * (2.0 * a * b * ca * cb - (a * a + b * b) * sa * sb)
    return q, qd, qdd


def sine_profile(t, amplitude, frequency):
    """``q = A sin(2 pi f t)`` and its derivatives ``(q, qd, qdd)`` [rad, rad/s, rad/s2]."""
    a = _TWO_PI * frequency
    s = math.sin(a * t)
    return amplitude * s, amplitude * a * math.cos(a * t), -amplitude * a * a * s


def triangle_wave(t, amplitude, period):
    """Triangle starting at 0 rising, peak ``amplitude`` at ``period / 4`` [N.m]."""
    phase = (t / period) % 1.0
    if phase < 0.25:
        return 4.0 * amplitude * phase
    if phase < 0.75:
        return amplitude * (2.0 - 4.0 * phase)
    return amplitude * (4.0 * phase - 4.0)


@dataclass
class TrajectoryParameters:
    """Parameters of :class:`controller.ReferenceTrajectory` (field order = FMU variable order)."""

    profile: int = field(default=1, metadata=_meta(
        "1", "Profile: 1 paper eq. 13, 2 sine, 3 velocity segments, 4 torque triangle, 5 step",
        low=min(PROFILES), high=max(PROFILES),
        rule="1 (paper), 2 (sine), 3 (segments), 4 (torque triangle), 5 (step)"))
    amplitude: float = field(default=1.0, metadata=_meta(
        "rad", "Position amplitude A (profiles 1, 2)"))
    frequency: float = field(default=0.1, metadata=_meta(
        "Hz", "Frequency f (profiles 1, 2)",
        low=0.0, low_open=True))
    envelope_ratio: float = field(default=10.0, metadata=_meta(
        "1", "Envelope period / carrier period N of eq. 13 (profile 1)",
        low=0.0, low_open=True))
    offset: float = field(default=0.0, metadata=_meta(
        "rad", "Constant added to q_ref (all profiles)"))
    n_segments: int = field(default=MAX_SEGMENTS, metadata=_meta(
        "1", "Number of constant-velocity segments used (profile 3, 1..16)",
        low=1, high=MAX_SEGMENTS))
    segment_velocity: list = field(default_factory=lambda: [float(x) for x in DEFAULT_SEGMENT_VELOCITY],
                                   metadata=_meta("rad/s", "Velocity of each segment (profile 3)", MAX_SEGMENTS))
    segment_duration: float = field(default=4.0, metadata=_meta(
        "s", "Duration of each segment, transition included (profile 3)",
        low=0.0, low_open=True))
    transition_time: float = field(default=0.5, metadata=_meta(
        "s", "Smooth velocity transition at the start of each segment (profile 3)",
        low=0.0))
    torque_amplitude: float = field(default=0.04, metadata=_meta(
        "N.m", "Amplitude of the torque triangle (profile 4)"))
    torque_period: float = field(default=20.0, metadata=_meta(
        "s", "Period of the torque triangle (profile 4)",
        low=0.0, low_open=True))
    step_height: float = field(default=0.01, metadata=_meta(
        "rad", "Height of the position step (profile 5)"))
    step_time: float = field(default=0.0, metadata=_meta(
        "s", "Time of the position step (profile 5)"))

    def validate(self):
        """Check every parameter.

        Raises
        ------
        ValueError
            Naming the first offending parameter, its value and the allowed range.
        """
        def fail(name, value, allowed):
            raise ValueError(f"TrajectoryParameters: {name} = {value!r} is invalid; allowed: {allowed}")

        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, list):
                if not len(value) <= MAX_SEGMENTS:
                    fail(f.name, value, f"at most {MAX_SEGMENTS} entries")
                for i, x in enumerate(value):
                    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                        fail(f"{f.name}[{i + 1}]", x, "a finite real number")
            elif f.type is int:
                is_integer = (not isinstance(value, bool) and isinstance(value, (int, float))
                              and math.isfinite(value) and value == int(value))
                if not is_integer:
                    fail(f.name, value, "an integer")
            elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                fail(f.name, value, "a finite real number")
        for f in fields(self):  # the ranges declared on the fields
            value = getattr(self, f.name)
            allowed = None if isinstance(value, list) else range_problem(f, value)
            if allowed:
                fail(f.name, value, allowed)
        if len(self.segment_velocity) < int(self.n_segments):
            fail("segment_velocity", self.segment_velocity, f"at least n_segments = {int(self.n_segments)} entries")
        if not 0.0 <= self.transition_time <= self.segment_duration:
            fail("transition_time", self.transition_time, f"0 .. segment_duration = {self.segment_duration!r}")


#: The saved state (:meth:`ReferenceTrajectory.get_state`): the time, its summation carry and the outputs.
_STATE = StateLayout({"state_of": "ReferenceTrajectory", "version": 2}, (
    StateField("time"), StateField("carry", "_carry"),
    StateField("q_ref"), StateField("qd_ref"), StateField("qdd_ref"), StateField("tau_ref"),
))


class ReferenceTrajectory:
    """Stateful shell: time plus the profile outputs at that time.

    Parameters
    ----------
    parameters : TrajectoryParameters, optional
        Defaults to the paper's eq. 13. Read on :meth:`reset`.

    Attributes
    ----------
    time : float
        Current time [s]; the outputs belong to it.
    q_ref, qd_ref, qdd_ref, tau_ref : float
        Outputs [rad, rad/s, rad/s2, N.m].
    """

    MAX_COMMUNICATION_STEP = MAX_COMMUNICATION_STEP  # [s], the largest step accepted
    INPUTS = ()
    OUTPUTS = (
        ("q_ref", "rad", "Reference position"),
        ("qd_ref", "rad/s", "Reference velocity (analytic derivative)"),
        ("qdd_ref", "rad/s2", "Reference acceleration (analytic derivative)"),
        ("tau_ref", "N.m", "Reference torque for open-loop experiments (profile 4)"),
    )

    def __init__(self, parameters=None):
        self.parameters = parameters if parameters is not None else TrajectoryParameters()
        self.time = 0.0
        self._carry = 0.0
        self.q_ref = self.qd_ref = self.qdd_ref = self.tau_ref = 0.0
        self._configured = False

    def _configure(self):
        p = self.parameters
        p.validate()
        self._profile = int(p.profile)
        self._amplitude = float(p.amplitude)
        self._frequency = float(p.frequency)
        self._envelope_ratio = float(p.envelope_ratio)
        self._offset = float(p.offset)
        self._torque_amplitude = float(p.torque_amplitude)
        self._torque_period = float(p.torque_period)
        self._step_height = float(p.step_height)
        self._step_time = float(p.step_time)
        n = int(p.n_segments)
        self._duration = float(p.segment_duration)
        self._transition = float(p.transition_time)
        # Segment n is the final return to rest; precompute each segment's
        # start velocity, target velocity and start position.
        targets = [float(x) for x in p.segment_velocity[:n]] + [0.0]
        starts = [0.0] + targets[:-1]
        positions = [0.0]
        for k in range(n):
            positions.append(positions[-1] + self._segment_displacement(starts[k], targets[k], self._duration))
        self._n_segments = n
        self._segment_start_velocity = starts
        self._segment_velocity = targets
        self._segment_position = positions
        self._configured = True

    def _segment_displacement(self, v0, v1, tau):
        """Displacement [rad] after ``tau`` s into a segment going from v0 to v1."""
        tr = self._transition
        if tau < tr:
            x = tau / tr
            return v0 * tau + (v1 - v0) * tr * x * x * x * (1.0 - 0.5 * x)
        return v0 * tr + 0.5 * (v1 - v0) * tr + v1 * (tau - tr)

    def evaluate(self, t):
        """Outputs at time ``t`` without changing the state.

        Returns
        -------
        tuple of float
            ``(q_ref, qd_ref, qdd_ref, tau_ref)`` [rad, rad/s, rad/s2, N.m].
        """
        if not self._configured:
            self._configure()
        profile = self._profile
        if profile == 1:
            q, qd, qdd = paper_profile(t, self._amplitude, self._frequency, self._envelope_ratio)
            return self._offset + q, qd, qdd, 0.0
        if profile == 2:
            q, qd, qdd = sine_profile(t, self._amplitude, self._frequency)
            return self._offset + q, qd, qdd, 0.0
        if profile == 3:
            if t < 0.0:
                return self._offset, 0.0, 0.0, 0.0
            k = int(t / self._duration)
            if k > self._n_segments:
                k = self._n_segments
            tau = t - k * self._duration
            if tau < 0.0:  # rounding of t / duration
                k -= 1
                tau = t - k * self._duration
            v0 = self._segment_start_velocity[k]
            v1 = self._segment_velocity[k]
            q = self._offset + self._segment_position[k] + self._segment_displacement(v0, v1, tau)
            tr = self._transition
            if tau < tr:
                x = tau / tr
                return q, v0 + (v1 - v0) * x * x * (3.0 - 2.0 * x), (v1 - v0) * 6.0 * x * (1.0 - x) / tr, 0.0
            return q, v1, 0.0, 0.0
        if profile == 4:
            return self._offset, 0.0, 0.0, triangle_wave(t, self._torque_amplitude, self._torque_period)
        # profile 5
        if t >= self._step_time:
            return self._offset + self._step_height, 0.0, 0.0, 0.0
        return self._offset, 0.0, 0.0, 0.0

    def reset(self, start_time=0.0):
        """Validate the parameters, set the time and the outputs at ``start_time`` [s].

        Raises
        ------
        ValueError
            If a parameter or ``start_time`` is invalid.
        """
        start_time = float(start_time)
        if not math.isfinite(start_time):
            raise ValueError(f"ReferenceTrajectory: start_time = {start_time!r} is invalid; allowed: finite")
        self._configure()
        self.time = start_time
        self._carry = 0.0
        self.q_ref, self.qd_ref, self.qdd_ref, self.tau_ref = self._finite_outputs(start_time)

    def step(self, h):
        """Advance time by ``h`` [s]; the outputs then belong to the new time.

        Parameters
        ----------
        h : float
            Communication step [s], 0 < h <= MAX_COMMUNICATION_STEP.

        Raises
        ------
        ValueError
            If h is out of range.
        FloatingPointError
            If an output is not finite (parameters far out of scale). A step is all
            or nothing: when it raises, the state is as before the call.
        """
        if not 0.0 < h <= MAX_COMMUNICATION_STEP:
            raise ValueError(f"h = {h!r} is out of range: the communication step must be > 0 and "
                             f"<= {MAX_COMMUNICATION_STEP} s")
        # Kahan summation: the rounding of each addition is carried to the next.
        y = h - self._carry
        t = self.time + y
        outputs = self._finite_outputs(t)
        self._carry = (t - self.time) - y
        self.time = t
        self.q_ref, self.qd_ref, self.qdd_ref, self.tau_ref = outputs

    def _finite_outputs(self, t):
        """:meth:`evaluate` at ``t``, raising FloatingPointError when an output is not finite."""
        outputs = self.evaluate(t)
        if not -math.inf < sum(outputs) < math.inf:
            p = self.parameters
            used = ", ".join(f"{name} = {getattr(p, name)!r}" for name in _PROFILE_PARAMETERS[self._profile])
            raise FloatingPointError(
                f"ReferenceTrajectory: the outputs at t = {t!r} s are not finite {tuple(outputs)!r}; "
                f"profile {self._profile} uses {used}: bring them to a physical scale")
        return outputs

    def get_state(self):
        """Time, carry and outputs as a dict of named JSON values (layout version 2)."""
        return _STATE.save(getattr(self, field.attribute) for field in _STATE.fields)

    def set_state(self, state):
        """Restore a state from :meth:`get_state` (parameters are taken as they are now).

        Raises
        ------
        ValueError
            If ``state`` is not a ReferenceTrajectory state of this layout version
            (an entry missing, foreign or not a number), or a parameter is invalid;
            then nothing has changed.
        """
        values = _STATE.restore(state)
        self._configure()
        for field, value in zip(_STATE.fields, values):
            setattr(self, field.attribute, value)
