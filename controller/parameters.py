"""Parameters of the fuzzy friction controller (field order = FMU variable order).

Defaults are the paper's appendix A (J, K, lambda, sigma0, d0, rule velocities),
the rule poles derived from its friction levels (see :data:`DEFAULT_RULE_ALPHA`)
and injection gains chosen here by the stability analysis of docs/method.md#stability
(see :data:`DEFAULT_RULE_GAIN`).

Standard library only: this module runs inside the controller FMU.
"""
from dataclasses import dataclass, field, fields
import math

from ..common.declarations import meta as _meta, range_problem  # noqa: F401 (servo_cosim.controller.trajectory uses both)
from .fuzzy import PAPER_FRICTION_LEVEL, PAPER_RULE_VELOCITY, alphas_from_levels
from .modes import DEFAULT_MODE, MODES as _REGISTRY
from .modes import fuzzy_observer, lugre_observer, pd_only, static_feedforward

__all__ = [
    "MAX_RULES",
    "PD_ONLY",
    "FUZZY_MODEL",
    "FUZZY_OBSERVER",
    "STATIC_FEEDFORWARD",
    "LUGRE_OBSERVER",
    "MODES",
    "MODE_PARAMETERS",
    "FRICTION_PARAMETERS",
    "ignored_in_mode",
    "DEFAULT_RULE_ALPHA",
    "DEFAULT_RULE_GAIN",
    "ControllerParameters",
]

#: Fixed size of the rule arrays (FMU exposes rule_velocity[1]..[15]).
MAX_RULES = 15

# Controller modes (the FMU parameter ``mode``), by the names the paper's modes go by; every
# mode, these and any other, is an entry of controller/modes/ (``_REGISTRY``).
PD_ONLY = pd_only.MODE.number  #: tau = J q_r'' + K r, no friction compensation
FUZZY_MODEL = fuzzy_observer.FUZZY_MODEL_MODE.number  #: the fuzzy (TS) friction model as compensation, no injection (L = 0)
FUZZY_OBSERVER = fuzzy_observer.FUZZY_OBSERVER_MODE.number  #: the fuzzy observer-compensator with scheduled injection gains L_i (the default)
STATIC_FEEDFORWARD = static_feedforward.MODE.number  #: static Stribeck feed-forward on the reference velocity q_r'
LUGRE_OBSERVER = lugre_observer.MODE.number  #: LuGre observer with one fixed gain (Canudas de Wit et al. 1995)

#: Controller mode -> what it does.
MODES = {number: mode.summary for number, mode in _REGISTRY.items()}

#: The friction-model parameters each mode reads (FMI names without the array index); the
#: others of :data:`FRICTION_PARAMETERS` make no difference in that mode.
MODE_PARAMETERS = {number: mode.parameters for number, mode in _REGISTRY.items()}
FRICTION_PARAMETERS = frozenset(name for names in MODE_PARAMETERS.values() for name in names)


def ignored_in_mode(mode, name):
    """Why parameter ``name`` (an FMI name, ``rule_alpha[2]`` alike) makes no difference in ``mode``, or None.

    Returns
    -------
    str or None
        One sentence naming the mode and the parameters that do matter in it.
    """
    base = name.split("[", 1)[0]
    if mode not in MODE_PARAMETERS or base not in FRICTION_PARAMETERS or base in MODE_PARAMETERS[mode]:
        return None
    if not MODE_PARAMETERS[mode]:
        return f"mode {mode} ({MODES[mode]}) compensates no friction: '{name}' and every friction parameter are ignored"
    return (f"mode {mode} ({MODES[mode]}) ignores '{name}'; its friction model is "
            f"{', '.join(MODE_PARAMETERS[mode])}")


_SIGMA0 = 980.0

#: Rule poles alpha_i [1/s] from the paper's friction levels, read as Stribeck
#: levels without the viscous part: alpha_i = -sigma0 |v_i| / F_i, i.e.
#: -49000, -9800, -24.5, 0, -32.67, -13066.7, -65333.3 (|alpha| h = 13 at
#: 0.2 rad/s and 1 kHz).
DEFAULT_RULE_ALPHA = tuple(alphas_from_levels(PAPER_RULE_VELOCITY, PAPER_FRICTION_LEVEL, _SIGMA0))

#: Injection gains L_i [1] at the paper's rule velocities (docs/method.md#observer-and-control sign:
#: positive L stabilizes). Design, on the frozen-velocity error matrix
#: A(alpha(v), L(v)) of docs/method.md#stability:
#:
#: * v = 0 (alpha = 0): L = 0 leaves a pole at s = 0 (a wrong z_hat or a
#:   constant friction error is never corrected); L = 0.003 gives poles -18.8
#:   and -40.6 +- 47.6j (damping 0.65), a compromise between speed and damping
#:   (L = 0.001: -9.3, damping 0.88; L = 0.005: -21.4, damping 0.52).
#: * +-0.002 rad/s (alpha -24.5 / -32.7): the local error already decays at
#:   |alpha|; L = 0.003 keeps damping >= 0.67 and adds sigma0 L / |alpha| =
#:   0.12 / 0.09 N.m.s/rad of low-frequency stiffness against model error.
#: * +-0.2 rad/s (alpha -9800 / -13067): the error pole is so fast that L acts
#:   as extra proportional gain sigma0 L / |alpha| (0.10 / 0.075 N.m.s/rad)
#:   through the observer; blended towards the +-0.002 rules it is the only
#:   correction between the two coarse rules in the Stribeck region, where the
#:   7-rule model is poor (it halves the friction at 0.02 rad/s). L = 1 keeps
#:   the blended damping >= 0.62 (L = 2 would give 0.54, L = 5 0.39).
#: * +-1 rad/s: L = 0 as in the paper; between +-0.2 and +-1 rad/s the
#:   interpolated model reproduces the Coulomb level exactly (alpha is
#:   proportional to v there), and a large L only pulls the slowest pole from
#:   -50 towards -lambda.
#:
#: Result over every rule and a 2000-point-per-interval grid: all poles stable,
#: min damping 0.622 (near v = -0.0027 rad/s), slowest decay rate 18.8 1/s
#: (v = 0); checked in tests/test_controller_stability.py with numpy. In a
#: closed-loop check against a LuGre joint (paper trajectory, 1 kHz) this
#: schedule gave RMS error 1.26e-3 rad against 13.4e-3 for PD only (2.08e-3
#: with L = 0 at +-0.2 rad/s). The paper's literal eq. 12 pairing
#: A(alpha_i, L(v)) is also stable for these gains but poorly damped (that
#: pairing does not occur in the loop; see stability.schedule_report).
DEFAULT_RULE_GAIN = (0.0, 1.0, 0.003, 0.003, 0.003, 1.0, 0.0)


def _padded(values):
    """A MAX_RULES-long list of floats: ``values`` then zeros."""
    return [float(x) for x in values] + [0.0] * (MAX_RULES - len(values))


@dataclass
class ControllerParameters:
    """Parameters of :class:`controller.FuzzyFrictionController`.

    Field order is the FMU variable order; each field's metadata holds its SI
    ``unit`` and a one-line ``description`` (and ``size`` for arrays). The FMU
    exposes ``lambda_`` as ``lambda``. Rule arrays hold :data:`MAX_RULES`
    entries; the first ``n_rules`` are used, the rest are ignored.

    Friction-model parameters: ``sigma0, d0, rule_*`` define the fuzzy (TS)
    model of modes 2 and 3; ``sigma1, sigma2, Fc_*, Fs_*, vs,
    stribeck_exponent`` are the controller's own Stribeck/LuGre model for
    modes 4 and 5 (``sigma0`` is shared with mode 5).
    """

    mode: int = field(default=DEFAULT_MODE, metadata=_meta(
        "1", "Controller mode: " + ", ".join(f"{n} {m.label}" for n, m in _REGISTRY.items()),
        low=min(_REGISTRY), high=max(_REGISTRY),
        rule=", ".join(f"{n} ({m.label})" for n, m in _REGISTRY.items())))
    J: float = field(default=0.001, metadata=_meta(
        "kg.m2", "Joint inertia used by the control law", low=0.0, low_open=True))
    K: float = field(default=0.1, metadata=_meta(
        "N.m.s/rad", "Gain on the filtered tracking error r", low=0.0, low_open=True))
    lambda_: float = field(default=25.0, metadata=_meta(
        "1/s", "Filtered error corner: r = e' + lambda e", low=0.0, low_open=True))
    sigma0: float = field(default=_SIGMA0, metadata=_meta(
        "N.m/rad", "Bristle stiffness of the friction model", low=0.0, low_open=True))
    d0: float = field(default=0.05, metadata=_meta(
        "N.m.s/rad", "Viscous coefficient of the fuzzy friction model", low=0.0))
    n_rules: int = field(default=len(PAPER_RULE_VELOCITY), metadata=_meta(
        "1", "Number of fuzzy rules used (2..15)", low=2, high=MAX_RULES))
    rule_velocity: list = field(default_factory=lambda: _padded(PAPER_RULE_VELOCITY), metadata=_meta(
        "rad/s", "Rule velocity v_i, strictly increasing", MAX_RULES))
    rule_alpha: list = field(default_factory=lambda: _padded(DEFAULT_RULE_ALPHA), metadata=_meta(
        "1/s", "Local friction model pole alpha_i (<= 0)", MAX_RULES))
    rule_gain: list = field(default_factory=lambda: _padded(DEFAULT_RULE_GAIN), metadata=_meta(
        "1", "Observer injection gain L_i (mode 3)", MAX_RULES))
    sigma1: float = field(default=math.sqrt(_SIGMA0 * 0.001), metadata=_meta(
        "N.m.s/rad", "Bristle damping of the LuGre observer (mode 5)", low=0.0))
    sigma2: float = field(default=0.05, metadata=_meta(
        "N.m.s/rad", "Viscous coefficient of the Stribeck/LuGre model (modes 4, 5)", low=0.0))
    Fc_pos: float = field(default=0.015, metadata=_meta(
        "N.m", "Coulomb level for positive velocity (modes 4, 5)", low=0.0, low_open=True))
    Fs_pos: float = field(default=0.06, metadata=_meta(
        "N.m", "Static (break-away) level for positive velocity (modes 4, 5)"))
    Fc_neg: float = field(default=0.02, metadata=_meta(
        "N.m", "Coulomb level magnitude for negative velocity (modes 4, 5)", low=0.0, low_open=True))
    Fs_neg: float = field(default=0.08, metadata=_meta(
        "N.m", "Static level magnitude for negative velocity (modes 4, 5)"))
    vs: float = field(default=0.02, metadata=_meta(
        "rad/s", "Stribeck velocity (modes 4, 5)", low=0.0, low_open=True))
    stribeck_exponent: float = field(default=2.0, metadata=_meta(
        "1", "Stribeck exponent delta (modes 4, 5)", low=0.0, low_open=True))
    # k = 0.003: the same criterion as the fuzzy gain at v = 0 (damping 0.67,
    # slowest pole -18.6 1/s at v = 0 with K + sigma1 k in place of K).
    lugre_gain: float = field(default=0.003, metadata=_meta(
        "1", "Fixed injection gain k of the LuGre observer (mode 5)"))
    tau_max: float = field(default=0.0, metadata=_meta(
        "N.m", "Torque saturation magnitude (0 = none)", low=0.0))
    velocity_source: int = field(default=1, metadata=_meta(
        "1", "Velocity used: 1 measured qd input, 2 filtered differentiation of q, 3 disturbance observer's v_hat",
        low=1, high=3,
        rule="1 (qd input), 2 (filtered differentiation of q) or 3 (v_hat of the disturbance observer)"))
    velocity_filter_cutoff: float = field(default=100.0, metadata=_meta(
        "Hz", "Cutoff of the first-order differentiation filter (velocity_source 2)",
        low=0.0, low_open=True, rule="> 0 Hz"))
    z_hat0: float = field(default=0.0, metadata=_meta(
        "rad", "Initial friction state estimate"))
    observer_discretization: int = field(default=1, metadata=_meta(
        "1", "Observer sampling: 1 zero-order hold (frozen input), 2 ramp input with hold-interval mean",
        low=1, high=2, rule="1 (zero-order hold) or 2 (ramp input, hold-interval mean compensation)"))
    # The disturbance estimate (controller/disturbance.py), off by default; usable in every mode.
    disturbance_observer: int = field(default=0, metadata=_meta(
        "1", "Disturbance estimate: 0 off, 1 extended-state observer of q, v and a lumped torque d, tau - d_hat applied",
        low=0, high=1, rule="0 (off) or 1 (extended-state observer on)"))
    # 200 rad/s: chosen by `servo-cosim design --choose-bandwidth` on the paper's experiment with a
    # 12-bit encoder (docs/method.md#choosing-the-bandwidth).
    disturbance_bandwidth: float = field(default=200.0, metadata=_meta(
        "rad/s", "Bandwidth of the disturbance observer: its triple error pole at -bandwidth",
        low=0.0, low_open=True, rule="> 0 rad/s"))

    def validate(self):
        """Check every parameter.

        Raises
        ------
        ValueError
            Naming the first offending parameter (FMU name, 1-based array
            index), its value and the allowed range.
        """
        def fail(name, value, allowed):
            name = name.replace("lambda_", "lambda")  # the name users see (FMI, scenario files)
            raise ValueError(f"ControllerParameters: {name} = {value!r} is invalid; allowed: {allowed}")

        for f in fields(self):
            value = getattr(self, f.name)
            name = f.name.rstrip("_")
            if isinstance(value, list):
                if not len(value) <= MAX_RULES:
                    fail(name, value, f"at most {MAX_RULES} entries")
                for i, x in enumerate(value):
                    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                        fail(f"{name}[{i + 1}]", x, "a finite real number")
            elif f.type is int:
                is_integer = (not isinstance(value, bool) and isinstance(value, (int, float))
                              and math.isfinite(value) and value == int(value))
                if not is_integer:
                    fail(name, value, "an integer")
            else:
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                    fail(name, value, "a finite real number")

        for f in fields(self):  # the ranges declared on the fields
            value = getattr(self, f.name)
            allowed = None if isinstance(value, list) else range_problem(f, value)
            if allowed:
                fail(f.name.rstrip("_"), value, allowed)
        n = int(self.n_rules)
        for name in ("rule_velocity", "rule_alpha", "rule_gain"):
            if len(getattr(self, name)) < n:
                fail(name, getattr(self, name), f"at least n_rules = {n} entries")
        v = self.rule_velocity
        for i in range(1, n):
            if not v[i] > v[i - 1]:
                fail(f"rule_velocity[{i + 1}]", v[i], f"> rule_velocity[{i}] = {v[i - 1]!r} (strictly increasing)")
        for i in range(n):
            if not self.rule_alpha[i] <= 0.0:
                fail(f"rule_alpha[{i + 1}]", self.rule_alpha[i], "<= 0 (a stable local model)")
        if self.velocity_source == 3 and self.disturbance_observer != 1:
            fail("velocity_source", self.velocity_source,
                 "1 or 2 while disturbance_observer = 0 (v_hat needs disturbance_observer = 1)")
        for side in ("pos", "neg"):
            Fc, Fs = getattr(self, "Fc_" + side), getattr(self, "Fs_" + side)
            if not Fs >= Fc:
                fail("Fs_" + side, Fs, f">= Fc_{side} = {Fc!r}")
