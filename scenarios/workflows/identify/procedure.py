"""The identification procedure: the three experiments on a rig, the fits, and the parameter file they give.

:func:`identify` runs the experiments in order (``docs/method.md#identification``);
:func:`identification_tables` turns the result into the tables of
``identified.toml`` (the format: ``docs/scenarios.md#parameter-files``).
"""
from dataclasses import dataclass, field
import datetime
import math
from pathlib import Path

import numpy as np

from servo_cosim.controller.fuzzy import alphas_from_levels
from servo_cosim.controller.parameter_file import CONTROLLER_TABLE
from servo_cosim.controller.parameters import ControllerParameters
from servo_cosim.scenarios.output.parameter_files import CONTROLLER_COMMENTS
from servo_cosim.scenarios.workflows.identify.fits import (PreslidingFit, StribeckFit, fit_presliding, fit_stribeck, fit_viscous,
                                              levels_at, presliding_resolution_problem, virgin_curve)
from servo_cosim.scenarios.workflows.identify.rig import run_presliding, run_stribeck
from servo_cosim.scenarios.workflows.identify.settings import Settings


# -- the workflow ------------------------------------------------------------------------------

class IdentificationError(RuntimeError):
    """The experiments ran but their data do not support a fit (the message says what is missing)."""


@dataclass
class Identification:
    """Everything :func:`identify` measured and derived (units as in docs/method.md#identification)."""

    settings: Settings
    plant: str
    plant_parameters: dict
    loop_velocity: object
    segments: list  # of SegmentLevel, every run in order
    d0: float
    viscous_intercepts: dict
    stribeck: StribeckFit
    presliding: PreslidingFit
    presliding_amplitudes: tuple  # (positive, negative) [N.m]
    presliding_records: list  # the raw records (positive run with its loop, negative virgin run)
    rule_velocity: list
    rule_level: list
    rule_alpha: list
    wall_time: float = 0.0
    warnings: list = field(default_factory=list)

    @property
    def steady(self):
        """The steady segments."""
        return [s for s in self.segments if s.steady]

    def stribeck_levels(self):
        """``(velocity, |F|, g)`` arrays of the steady segments: ``g = |F| - d0 |v|``."""
        steady = self.steady
        v = np.array([s.velocity for s in steady])
        total = np.array([abs(s.level) for s in steady])
        return v, total, total - self.d0 * np.abs(v)


def _display_path(path):
    """``path`` relative to the working directory when it is inside it."""
    path = Path(path)
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def identify(rig, settings=None, echo=None):
    """Run the three identification experiments on ``rig`` and derive the fuzzy model.

    Parameters
    ----------
    rig : Rig
    settings : Settings, optional
    echo : callable, optional
        Receives one progress line per experiment.

    Returns
    -------
    Identification
    """
    import time

    started = time.perf_counter()
    settings = settings or Settings()
    settings.check()
    echo = echo or (lambda line: None)
    warnings = []
    segments = []
    for sign in (1.0, -1.0):
        for velocities, duration in ((settings.slow_velocities, settings.slow_segment_duration),
                                     (settings.fast_velocities, settings.fast_segment_duration)):
            if not velocities:
                continue
            signed = [sign * v for v in velocities]
            echo(f"constant-velocity segments {signed[0]:+g} .. {signed[-1]:+g} rad/s "
                 f"({len(signed)} x {duration:g} s at {settings.stribeck_step * 1e3:g} ms)")
            segments += run_stribeck(rig, signed, duration, settings)
    for s in segments:
        if not s.steady:
            warnings.append(f"segment at {s.command:+g} rad/s is not steady (mean velocity {s.velocity:+.4g} "
                            f"rad/s, torque ripple {s.ripple:.2f}, drift {s.drift:.3f}); left out of the fits")
    steady = [s for s in segments if s.steady]
    for sign, name in ((1.0, "positive"), (-1.0, "negative")):
        slow = [s for s in steady if s.velocity * sign > 0 and abs(s.velocity) < settings.viscous_from]
        if len(slow) < 2:
            raise IdentificationError(
                f"only {len(slow)} steady segment(s) below {settings.viscous_from:g} rad/s on the {name} side: "
                f"the joint does not slide steadily there under the identification loop (stick-slip or "
                f"not settled; raise --loop-gain, lengthen --slow-duration)")
    try:
        d0, intercepts = fit_viscous(steady, settings.viscous_from)
        v = np.array([s.velocity for s in steady])
        g = np.array([abs(s.level) for s in steady]) - d0 * np.abs(v)
        stribeck = fit_stribeck(v, g)
    except ValueError as error:
        raise IdentificationError(str(error)) from None
    for rule in settings.rule_velocity:
        side = np.abs(v[(v > 0) if rule > 0 else (v < 0)]) if rule != 0.0 else None
        tolerance = 1.0 + settings.velocity_tolerance
        if side is not None and side.size and not side.min() / tolerance <= abs(rule) <= side.max() * tolerance:
            warnings.append(f"rule velocity {rule:g} rad/s is outside the measured range of its side "
                            f"({side.min():g} .. {side.max():g} rad/s): its level is the nearest measured one")

    amplitudes = []
    for sign in (1.0, -1.0):
        side = [s for s in steady if s.velocity * sign > 0]
        if not side:
            raise IdentificationError(f"no steady constant-velocity segment on the {'positive' if sign > 0 else 'negative'} "
                                      f"side; the joint does not slide steadily under the identification loop "
                                      f"(raise --loop-gain, lengthen --slow-duration)")
        slowest = min(side, key=lambda s: abs(s.velocity))
        amplitudes.append(sign * settings.presliding_fraction * (abs(slowest.level) - d0 * abs(slowest.velocity)))
    echo(f"presliding torque triangles {amplitudes[0]:+.4g} N.m (one loop) and {amplitudes[1]:+.4g} N.m "
         f"(virgin curve), period {settings.presliding_period:g} s")
    records = [run_presliding(rig, amplitudes[0], settings, periods=1.25),
               run_presliding(rig, amplitudes[1], settings, periods=0.25)]
    curves = [virgin_curve(r, a) for r, a in zip(records, amplitudes)]
    coarse = presliding_resolution_problem(curves, rig.plant_parameters.get("encoder_resolution"))
    if coarse is None:
        presliding = fit_presliding(curves)
    else:  # the sliding fits stand; sigma0 cannot be measured with this encoder
        default = ControllerParameters().sigma0
        warnings.append(f"{coarse}; sigma0 is NOT identified: the parameter file keeps the controller's "
                        f"default {default:g} N.m/rad (and the rule poles alpha_i follow from it)")
        echo(f"warning: {warnings[-1]}")
        presliding = PreslidingFit(sigma0=default, breakaway_pos=math.nan, breakaway_neg=math.nan,
                                   offset_pos=math.nan, offset_neg=math.nan, secant_sigma0=math.nan,
                                   rms_residual=math.nan, samples=0)

    rule_velocity = [float(x) for x in settings.rule_velocity]
    try:
        rule_level = levels_at(rule_velocity, v, g)
    except ValueError as error:
        raise IdentificationError(str(error)) from None
    rule_alpha = alphas_from_levels(rule_velocity, rule_level, presliding.sigma0)
    return Identification(settings=settings, plant=_display_path(rig.plant_fmu_path or rig.plant),
                          plant_parameters=dict(rig.plant_parameters), loop_velocity=rig.loop_velocity,
                          segments=segments, d0=d0, viscous_intercepts=intercepts, stribeck=stribeck,
                          presliding=presliding, presliding_amplitudes=tuple(amplitudes),
                          presliding_records=records, rule_velocity=rule_velocity, rule_level=rule_level,
                          rule_alpha=rule_alpha, wall_time=time.perf_counter() - started, warnings=warnings)


# -- the parameter file ------------------------------------------------------------------------

def controller_values(result, rule_gain=None):
    """The controller parameters an identification gives, by FMI name (arrays as lists).

    Parameters
    ----------
    result : Identification
    rule_gain : sequence of float, optional
        Injection gains ``L_i``. By default none is written: the gains are
        chosen by ``servo-cosim design`` (which treats a file's ``rule_gain``
        as a given schedule to check), and until then the controller keeps
        its own defaults (designed for the paper's 7 rules).

    Returns
    -------
    dict
    """
    n = len(result.rule_velocity)
    defaults = ControllerParameters()
    J = result.settings.inertia
    s = result.stribeck
    values = {
        "J": J, "K": defaults.K, "lambda": defaults.lambda_,
        "sigma0": result.presliding.sigma0, "d0": result.d0,
        "n_rules": n,
        "rule_velocity": list(result.rule_velocity),
        "rule_alpha": list(result.rule_alpha),
    }
    if rule_gain is not None:
        values["rule_gain"] = [float(x) for x in rule_gain]
    values.update({
        "sigma1": math.sqrt(result.presliding.sigma0 * J), "sigma2": result.d0,
        "Fc_pos": s.Fc_pos, "Fs_pos": s.Fs_pos, "Fc_neg": s.Fc_neg, "Fs_neg": s.Fs_neg,
        "vs": s.vs, "stribeck_exponent": s.delta,
    })
    return values


def identification_tables(result, rule_gain=None):
    """``(header, tables, comments)`` of the parameter file of an identification."""
    s = result.settings
    v, total, g = result.stribeck_levels()
    p = result.presliding
    plant_settings = ", ".join(f"{k} = {val!r}" for k, val in result.plant_parameters.items()) or "defaults"
    header = [
        f"identified by servo-cosim identify on {result.plant}, "
        f"{datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"plant parameters: {plant_settings}",
        "[controller]: FuzzyFrictionController parameters by FMI name (arrays: the first n_rules entries);",
        "[identification]: what was measured (docs/method.md#identification), for plots and design.",
    ]
    identification = {
        "sigma0": p.sigma0,
        "sigma0_identified": p.samples > 0,
        "sigma0_secant": p.secant_sigma0,
        "presliding_breakaway_pos": p.breakaway_pos,
        "presliding_breakaway_neg": p.breakaway_neg,
        "presliding_amplitude": list(result.presliding_amplitudes),
        "presliding_period": s.presliding_period,
        "presliding_rms_residual": p.rms_residual,
        "presliding_samples": p.samples,
        "d0": result.d0,
        "viscous_from": s.viscous_from,
        "stribeck_rms_relative_error": result.stribeck.rms_relative_error,
        "velocity": [float(x) for x in v],
        "friction_level": [float(x) for x in total],
        "stribeck_level": [float(x) for x in g],
        "rule_velocity": list(result.rule_velocity),
        "rule_level": list(result.rule_level),
        "unsteady_velocity": [s.command for s in result.segments if not s.steady],
        "loop_gain": s.pd_gain,
        "loop_lambda": s.pd_lambda,
        "loop_step": s.stribeck_step,
        "loop_velocity": result.loop_velocity or "differentiated position",
    }
    notes = {
        "sigma0": "N.m/rad, Dahl virgin-curve fit, both directions",
        "sigma0_identified": "false: the encoder was too coarse for presliding; sigma0 is the controller's default",
        "sigma0_secant": "N.m/rad, straight line on the first quarter of the virgin curves (cross-check)",
        "presliding_breakaway_pos": "N.m, asymptote of the positive virgin curve",
        "presliding_breakaway_neg": "N.m, magnitude",
        "presliding_amplitude": "N.m, torque triangle peaks (positive run: one loop, negative: virgin curve)",
        "d0": "N.m.s/rad, slope of |F| against |v| for |v| >= viscous_from",
        "velocity": "rad/s, mean velocity of each steady segment (encoder)",
        "friction_level": "N.m, |mean torque| = g(v) + d0 |v| in steady sliding",
        "stribeck_level": "N.m, friction_level - d0 |v|",
        "rule_level": "N.m, Stribeck level at the rule velocities (log-|v| interpolation; 0 at v = 0, unused)",
        "unsteady_velocity": "rad/s, segments left out (stick-slip or not settled)",
    }
    return header, {CONTROLLER_TABLE: controller_values(result, rule_gain), "identification": identification}, \
        {CONTROLLER_TABLE: CONTROLLER_COMMENTS, "identification": notes}
