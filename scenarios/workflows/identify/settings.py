"""How the identification experiments are run and evaluated (``docs/method.md#identification``)."""
from dataclasses import dataclass
import math

from servo_cosim.controller.fuzzy import PAPER_RULE_VELOCITY
from servo_cosim.controller.parameters import MAX_RULES
from servo_cosim.controller.trajectory import MAX_SEGMENTS


#: Velocity magnitudes [rad/s] of the slow segments (long segments: the joint
#: must build up the break-away torque through the loop's tracking error).
DEFAULT_SLOW_VELOCITIES = (0.001, 0.002, 0.003, 0.005, 0.007, 0.01, 0.014, 0.02, 0.03)
#: Velocity magnitudes [rad/s] of the fast segments.
DEFAULT_FAST_VELOCITIES = (0.05, 0.07, 0.1, 0.2, 0.5, 1.0)

#: Resolution of a 20-bit encoder on the joint [rad] (2 pi / 2^20, about 6.0e-6 rad).
ENCODER_20_BIT = 2.0 * math.pi / 2 ** 20


class SettingError(ValueError):
    """A setting out of range: ``setting`` names the :class:`Settings` field, ``value`` and ``rule`` say why."""

    def __init__(self, setting, value, rule):
        super().__init__(f"identification setting {setting} = {value!r} is invalid: {rule}")
        self.setting, self.value, self.rule = setting, value, rule


@dataclass
class Settings:
    """How the identification experiments are run and evaluated.

    Attributes
    ----------
    slow_velocities, fast_velocities : tuple of float
        Velocity magnitudes [rad/s] of the constant-velocity segments, run in
        both directions; each set is one run per direction (at most 16
        segments each), in the order given.
    slow_segment_duration, fast_segment_duration : float
        Segment length [s] of the slow and of the fast runs.
    transition_time : float
        Smooth velocity transition at the start of each segment [s].
    window_fraction : float
        Last fraction of each segment averaged for the level [1].
    stribeck_step : float
        Communication step of the constant-velocity runs [s].
    pd_gain, pd_lambda : float
        ``K`` [N.m.s/rad] and ``lambda`` [1/s] of the identification PD loop.
    velocity_tolerance, ripple_limit, drift_limit : float
        Steadiness tests of a segment [1] (docs/method.md#identification).
    viscous_from : float
        Smallest ``|v|`` [rad/s] used for the viscous slope ``d0``.
    presliding_fraction : float
        Peak of the torque triangle as a fraction of the break-away level
        (the level at the slowest measured velocity of that side) [1].
    presliding_period : float
        Period of the torque triangle [s]; the virgin curve lasts a quarter.
    presliding_step : float
        Communication step of the presliding runs [s].
    inertia : float
        Joint inertia ``J`` [kg.m2], known (nameplate / CAD), not identified;
        it goes into the parameter file and sets ``sigma1``.
    rule_velocity : tuple of float
        Rule velocities ``v_i`` [rad/s] of the fuzzy model (paper's by default).
    """

    slow_velocities: tuple = DEFAULT_SLOW_VELOCITIES
    fast_velocities: tuple = DEFAULT_FAST_VELOCITIES
    slow_segment_duration: float = 2.5
    fast_segment_duration: float = 1.0
    transition_time: float = 0.2
    window_fraction: float = 0.5
    stribeck_step: float = 5e-4
    pd_gain: float = 3.0
    pd_lambda: float = 50.0
    velocity_tolerance: float = 0.03
    ripple_limit: float = 0.25
    drift_limit: float = 0.03
    viscous_from: float = 0.2
    presliding_fraction: float = 0.8
    presliding_period: float = 20.0
    presliding_step: float = 1e-3
    inertia: float = 0.001
    rule_velocity: tuple = PAPER_RULE_VELOCITY

    def check(self):
        """Raise :class:`SettingError` (a ValueError) naming the first setting out of range."""
        def bad(name, rule):
            raise SettingError(name, getattr(self, name), rule)

        for name in ("slow_velocities", "fast_velocities"):
            values = getattr(self, name)
            if len(values) > MAX_SEGMENTS:
                bad(name, f"at most {MAX_SEGMENTS} velocities per run (the reference FMU's segment_velocity)")
            if any(not (v > 0.0 and math.isfinite(v)) for v in values):
                bad(name, "velocity magnitudes must be finite and > 0 rad/s")
        if not self.slow_velocities and not self.fast_velocities:
            bad("slow_velocities", "at least one velocity is needed")
        for name in ("slow_segment_duration", "fast_segment_duration", "stribeck_step", "pd_gain",
                     "pd_lambda", "presliding_period", "presliding_step", "inertia", "viscous_from"):
            if not getattr(self, name) > 0.0:
                bad(name, "must be > 0")
        if not 0.0 < self.window_fraction < 1.0:
            bad("window_fraction", "must be in (0, 1)")
        if not 0.0 < self.presliding_fraction < 1.0:
            bad("presliding_fraction", "must be in (0, 1): the triangle must stay below break-away")
        for name in ("slow_segment_duration", "fast_segment_duration"):
            if not self.transition_time < (1.0 - self.window_fraction) * getattr(self, name):
                bad(name, f"too short: the {self.transition_time:g} s transition must end before the averaging "
                          f"window (the segment's last {self.window_fraction:g})")
        v = list(self.rule_velocity)
        if not 2 <= len(v) <= MAX_RULES or any(b <= a for a, b in zip(v, v[1:])):
            bad("rule_velocity", f"2..{MAX_RULES} strictly increasing velocities")
