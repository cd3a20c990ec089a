"""Parameters of the friction-laden joint (docs/method.md#plant).

The field order of :class:`JointParameters` is the FMU's variable order; every
field carries ``metadata={"unit": ..., "description": ...}`` (FMI unit
notation) and list fields also ``"size"``, the fixed number of FMU variables
``name[1]..name[size]``. A companion integer field says how many list entries
are used. Float fields have float defaults and integer fields int defaults:
the FMU wrapper takes the FMI type (Real or Integer) from the default value.

Standard library only: this module runs inside the FMU.
"""
import math
from dataclasses import dataclass, field, fields

from ..common.declarations import meta as _meta, range_problem
from ..common.stribeck import stribeck_level
from .laws import FRICTION_LAWS, accepted_values, friction_law

# Friction laws, the values of ``JointParameters.friction_model`` (their entries: plant/laws/).
_NUMBERS = {law.constant: number for number, law in FRICTION_LAWS.items()}
STATIC = _NUMBERS["STATIC"]  #: Coulomb + viscous + Stribeck with a Karnopp stick band (no state)
DAHL = _NUMBERS["DAHL"]  #: Dahl bristle model
LUGRE = _NUMBERS["LUGRE"]  #: LuGre bristle model (the default "true" plant)
LOCAL_TS = _NUMBERS["LOCAL_TS"]  #: the paper's local Takagi-Sugeno model (eq. 2-6)
GMS = _NUMBERS["GMS"]  #: generalized Maxwell-slip, a few elements (Al-Bender et al. 2005)

FRICTION_MODEL_NAMES = {number: law.name for number, law in FRICTION_LAWS.items()}

TS_MAX_RULES = 15
GMS_MAX_ELEMENTS = 8

# Default true plant (docs/method.md#plant).
_J = 0.001
_SIGMA0 = 980.0
_FC_POS, _FS_POS, _FC_NEG, _FS_NEG = 0.015, 0.06, 0.02, 0.08
_VS = 0.02
_DELTA = 2.0

# The paper's rule velocities (Appendix A) [rad/s].
PAPER_RULE_VELOCITIES = (-1.0, -0.2, -0.002, 0.0, 0.002, 0.2, 1.0)


def _default_stribeck_level(v):
    """Stribeck level g(v) of the default plant [N.m]."""
    return stribeck_level(v, _FC_POS, _FS_POS, _FC_NEG, _FS_NEG, _VS, _DELTA)


def _padded(values, size, fill):
    values = list(values)
    return values + [fill] * (size - len(values))


def _default_ts_velocities():
    return _padded(PAPER_RULE_VELOCITIES, TS_MAX_RULES, 0.0)


def _default_ts_alphas():
    # alpha_i = -sigma0 |v_i| / g(v_i): the paper's levels F_i are Stribeck levels
    # g(v_i) without the viscous part, so steady sliding gives F = g(v_i) + d0 v_i.
    alphas = [-_SIGMA0 * abs(v) / _default_stribeck_level(v) if v != 0.0 else 0.0
              for v in PAPER_RULE_VELOCITIES]
    return _padded(alphas, TS_MAX_RULES, 0.0)


_GMS_DEFAULT_STIFFNESS_SHARE = (0.5, 0.25, 0.15, 0.1)  # of sigma0
_GMS_DEFAULT_FRACTION = (0.1, 0.2, 0.3, 0.4)


def _default_gms_stiffness():
    return _padded([_SIGMA0 * s for s in _GMS_DEFAULT_STIFFNESS_SHARE], GMS_MAX_ELEMENTS, 0.0)


def _default_gms_fraction():
    return _padded(_GMS_DEFAULT_FRACTION, GMS_MAX_ELEMENTS, 0.0)


@dataclass
class JointParameters:
    """Parameters of one robot joint with friction, J q'' = tau + tau_load - F.

    Defaults are the project's "true" plant: LuGre, asymmetric Stribeck curve
    (the negative side sticks harder), levels matching the paper's Appendix A.
    See :mod:`servo_cosim.plant.friction` for the equations of each law.
    """

    J: float = field(default=_J, metadata=_meta("kg.m2", "Joint inertia",
        low=0.0, low_open=True, rule="the joint inertia must be > 0 kg.m2"))
    friction_model: int = field(default=LUGRE, metadata=_meta(
        "1", "Friction law: " + ", ".join(f"{number} {law.label}" for number, law in FRICTION_LAWS.items()),
        low=min(FRICTION_LAWS), high=max(FRICTION_LAWS), rule=accepted_values()))
    sigma0: float = field(default=_SIGMA0, metadata=_meta(
        "N.m/rad", "Bristle (presliding) stiffness sigma0",
        low=0.0, low_open=True, rule="the bristle stiffness must be > 0 N.m/rad"))
    sigma1: float = field(default=2.0 * math.sqrt(_SIGMA0 * _J) * 0.5, metadata=_meta(
        "N.m.s/rad", "Bristle micro-damping sigma1 (LuGre only)",
        low=0.0, rule="must be >= 0"))
    sigma2: float = field(default=0.05, metadata=_meta(
        "N.m.s/rad", "Viscous friction coefficient sigma2 (d0 of the local TS law)",
        low=0.0, rule="must be >= 0"))
    Fc_pos: float = field(default=_FC_POS, metadata=_meta("N.m", "Coulomb level for v >= 0",
        low=0.0, rule="must be >= 0"))
    Fs_pos: float = field(default=_FS_POS, metadata=_meta("N.m", "Static (break-away) level for v >= 0"))
    Fc_neg: float = field(default=_FC_NEG, metadata=_meta("N.m", "Coulomb level for v < 0 (magnitude)",
        low=0.0, rule="must be >= 0"))
    Fs_neg: float = field(default=_FS_NEG, metadata=_meta(
        "N.m", "Static (break-away) level for v < 0 (magnitude)"))
    vs: float = field(default=_VS, metadata=_meta("rad/s", "Stribeck velocity",
        low=0.0, low_open=True, rule="the Stribeck velocity must be > 0 rad/s"))
    stribeck_exponent: float = field(default=_DELTA, metadata=_meta(
        "1", "Stribeck exponent delta in exp(-|v/vs|^delta)",
        low=0.1, high=10.0, rule="must be in [0.1, 10]"))
    karnopp_velocity: float = field(default=1e-4, metadata=_meta(
        "rad/s", "Karnopp stick band Dv of the static law: stuck while |v| < Dv and sub-break-away",
        low=0.0, low_open=True, rule="the stick band must be > 0 rad/s"))
    encoder_resolution: float = field(default=0.0, metadata=_meta(
        "rad", "Encoder resolution (q_measured = nearest multiple of it); 0 = ideal encoder",
        low=0.0, rule="must be >= 0 rad (0 = ideal)"))
    q0: float = field(default=0.0, metadata=_meta("rad", "Initial position"))
    qd0: float = field(default=0.0, metadata=_meta("rad/s", "Initial velocity"))
    z0: float = field(default=0.0, metadata=_meta(
        "rad", "Initial bristle deflection (GMS: element forces k_i z0, clipped to their slip levels)"))
    ts_n_rules: int = field(default=len(PAPER_RULE_VELOCITIES), metadata=_meta(
        "1", "Number of rules of the local TS law",
        low=2, high=TS_MAX_RULES, rule=f"must be in 2..{TS_MAX_RULES}"))
    ts_rule_velocity: list = field(default_factory=_default_ts_velocities, metadata=_meta(
        "rad/s", "Rule velocities v_i of the local TS law, strictly increasing", TS_MAX_RULES))
    ts_rule_alpha: list = field(default_factory=_default_ts_alphas, metadata=_meta(
        "1/s", "Rule eigenvalues alpha_i <= 0 of the local TS law (default -sigma0|v_i|/g(v_i))",
        TS_MAX_RULES))
    gms_n_elements: int = field(default=len(_GMS_DEFAULT_FRACTION), metadata=_meta(
        "1", "Number of Maxwell-slip elements of the GMS law",
        low=1, high=GMS_MAX_ELEMENTS, rule=f"must be in 1..{GMS_MAX_ELEMENTS}"))
    gms_stiffness: list = field(default_factory=_default_gms_stiffness, metadata=_meta(
        "N.m/rad", "Stiffness k_i of each GMS element (default: shares of sigma0)", GMS_MAX_ELEMENTS))
    gms_fraction: list = field(default_factory=_default_gms_fraction, metadata=_meta(
        "1", "Fraction a_i of the Stribeck level carried by each GMS element (sum 1)", GMS_MAX_ELEMENTS))
    gms_attraction: float = field(default=20.0, metadata=_meta(
        "N.m/s", "GMS attraction rate C of the slip law F_i' = sgn(v) C (a_i - F_i/s(v)), s(v) = sgn(v) g(v)",
        low=0.0, low_open=True, rule="must be > 0 N.m/s"))
    rel_tol: float = field(default=1e-6, metadata=_meta(
        "1", "Relative local error tolerance of the internal integrator (its error estimate is held to 0.7 times it)",
        low=1e-12, high=1e-2, rule="must be in [1e-12, 1e-2]"))
    abs_tol_q: float = field(default=1e-11, metadata=_meta(
        "rad", "Absolute local error tolerance on q, also used for z (GMS element forces: abs_tol_q * sigma0); "
        "the error estimate is held to 0.7 times it",
        low=0.0, low_open=True, rule="must be > 0 rad"))
    abs_tol_qd: float = field(default=1e-9, metadata=_meta(
        "rad/s", "Absolute local error tolerance on qd (the error estimate is held to 0.7 times it)",
        low=0.0, low_open=True, rule="must be > 0 rad/s"))
    position_noise_std: float = field(default=0.0, metadata=_meta(
        "rad", "Standard deviation of the Gaussian noise on the encoder reading, added before quantization; "
               "0 = none", low=0.0, rule="must be >= 0 rad (0 = no noise)"))
    velocity_noise_std: float = field(default=0.0, metadata=_meta(
        "rad/s", "Standard deviation of the Gaussian noise on qd_measured; 0 = none",
        low=0.0, rule="must be >= 0 rad/s (0 = no noise)"))
    noise_seed: int = field(default=1, metadata=_meta(
        "1", "Seed of the measurement-noise generator (the same seed gives the same noise)",
        low=0, high=2 ** 31 - 1, rule=f"must be in 0..{2 ** 31 - 1}"))

    def validate(self) -> None:
        """Check every parameter; raise ValueError naming the first bad one.

        Raises
        ------
        ValueError
            With a message "<name> = <value> is out of range: <rule>".
        """
        def bad(name, value, rule):
            raise ValueError(f"{name} = {value!r} is out of range: {rule}")

        for f in fields(self):
            value = getattr(self, f.name)
            if f.type is int:
                if isinstance(value, bool) or not isinstance(value, int):
                    bad(f.name, value, "must be an integer")
            elif f.type is list:
                if not isinstance(value, list) or len(value) != f.metadata["size"]:
                    bad(f.name, value, f"must be a list of {f.metadata['size']} numbers")
                for i, x in enumerate(value):
                    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                        bad(f"{f.name}[{i + 1}]", x, "must be a finite number")
            else:
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                    bad(f.name, value, "must be a finite number")

        for f in fields(self):  # the ranges declared on the fields
            value = getattr(self, f.name)
            allowed = None if isinstance(value, list) else range_problem(f, value)
            if allowed:
                bad(f.name, value, allowed)
        if not self.Fs_pos >= self.Fc_pos:
            bad("Fs_pos", self.Fs_pos, f"the static level must be >= Fc_pos = {self.Fc_pos} N.m")
        if not self.Fs_neg >= self.Fc_neg:
            bad("Fs_neg", self.Fs_neg, f"the static level must be >= Fc_neg = {self.Fc_neg} N.m")
        friction_law(self.friction_model).check(self)  # the law's own conditions (plant/laws/)

        n = self.ts_n_rules
        velocities = self.ts_rule_velocity[:n]
        for i in range(1, n):
            if not velocities[i] > velocities[i - 1]:
                bad(f"ts_rule_velocity[{i + 1}]", velocities[i],
                    f"rule velocities must be strictly increasing (previous {velocities[i - 1]} rad/s)")
        for i, alpha in enumerate(self.ts_rule_alpha[:n]):
            if alpha > 0.0:
                bad(f"ts_rule_alpha[{i + 1}]", alpha, "must be <= 0 1/s (a positive alpha is unstable)")

        m = self.gms_n_elements
        for i in range(m):
            if not self.gms_stiffness[i] > 0.0:
                bad(f"gms_stiffness[{i + 1}]", self.gms_stiffness[i], "must be > 0 N.m/rad")
            if not self.gms_fraction[i] > 0.0:
                bad(f"gms_fraction[{i + 1}]", self.gms_fraction[i], "must be > 0")
        total = math.fsum(self.gms_fraction[:m])
        if abs(total - 1.0) > 1e-9:
            bad("gms_fraction", self.gms_fraction[:m], f"the used fractions must sum to 1 (sum {total})")
