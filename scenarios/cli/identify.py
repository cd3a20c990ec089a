"""``servo-cosim identify``: options, the run of the identification and what it prints.

Writes ``<out>/identified.toml`` (a parameter file,
``docs/scenarios.md#parameter-files``), ``<out>/presliding.png`` and
``<out>/stribeck.png``. The procedure: ``docs/method.md#identification``.
"""
import argparse
import math
from pathlib import Path
import sys

from servo_cosim.scenarios.output.parameter_files import write_parameter_file
from servo_cosim.scenarios.cli.common import CommandFailed, add_fmu_dir, announce_fmu_folder
from servo_cosim.scenarios.cli.exit_codes import EXIT_OK
from servo_cosim.scenarios.output.results import check_output_folder
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.workflows.identify.plots import plot_presliding, plot_stribeck
from servo_cosim.scenarios.workflows.identify.procedure import IdentificationError, identification_tables, identify
from servo_cosim.scenarios.workflows.identify.rig import Rig
from servo_cosim.scenarios.workflows.identify.settings import SettingError, Settings

__all__ = ["PARSER", "add_arguments", "run", "summary_text"]

PARSER = {"help": "identify the friction model on a plant FMU (docs/method.md#identification)"}


def _parse_assignment(text):
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    value = value.strip()
    try:
        number = int(value)
    except ValueError:
        try:
            number = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name.strip()}: expected a number, got {value!r}") from None
    return name.strip(), number


def _velocity_list(text):
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    return values


def add_arguments(parser):
    """Add the ``identify`` options to ``parser`` (an ``argparse.ArgumentParser``)."""
    defaults = Settings()
    parser.add_argument("--plant", default="FrictionJoint", metavar="FMU",
                        help="plant FMU: a path to a .fmu, or FrictionJoint (dist/, default)")
    parser.add_argument("--out", default="results/identify", metavar="DIR",
                        help="output folder (default results/identify)")
    parser.add_argument("--plant-param", action="append", default=[], type=_parse_assignment, metavar="NAME=VALUE",
                        help="set a plant parameter, e.g. encoder_resolution=5.99e-6 (repeatable)")
    parser.add_argument("--encoder-bits", type=int, metavar="N",
                        help="shortcut: encoder_resolution = 2 pi / 2^N (servo-cosim joint)")
    parser.add_argument("--torque-input", default="tau", help="plant torque input (default tau)")
    parser.add_argument("--position-output", default="q_measured",
                        help="plant measured position output (default q_measured)")
    parser.add_argument("--velocity-output", default="qd",
                        help="plant velocity output for the identification loop (default qd; 'none' "
                             "differentiates the position)")
    parser.add_argument("--inertia", type=float, default=defaults.inertia, metavar="J",
                        help=f"known joint inertia [kg.m2] (default {defaults.inertia})")
    parser.add_argument("--loop-gain", type=float, default=defaults.pd_gain, metavar="K",
                        help=f"identification PD gain K [N.m.s/rad] (default {defaults.pd_gain})")
    parser.add_argument("--loop-lambda", type=float, default=defaults.pd_lambda, metavar="LAMBDA",
                        help=f"identification PD corner lambda [1/s] (default {defaults.pd_lambda})")
    parser.add_argument("--loop-step", type=float, default=defaults.stribeck_step, metavar="H",
                        help=f"communication step of the velocity runs [s] (default {defaults.stribeck_step})")
    parser.add_argument("--slow-velocities", type=_velocity_list, default=defaults.slow_velocities,
                        metavar="V,V,...", help="slow segment speeds [rad/s], both directions")
    parser.add_argument("--fast-velocities", type=_velocity_list, default=defaults.fast_velocities,
                        metavar="V,V,...", help="fast segment speeds [rad/s], both directions")
    parser.add_argument("--viscous-from", type=float, default=defaults.viscous_from, metavar="V",
                        help=f"smallest speed of the viscous fit [rad/s] (default {defaults.viscous_from})")
    parser.add_argument("--rule-velocities", type=_velocity_list, default=defaults.rule_velocity,
                        metavar="V,V,...", help="rule velocities of the fuzzy model (default the paper's)")
    parser.add_argument("--slow-duration", type=float, default=defaults.slow_segment_duration, metavar="S",
                        help=f"slow segment duration [s] (default {defaults.slow_segment_duration:g})")
    parser.add_argument("--fast-duration", type=float, default=defaults.fast_segment_duration, metavar="S",
                        help=f"fast segment duration [s] (default {defaults.fast_segment_duration:g})")
    parser.add_argument("--presliding-fraction", type=float, default=defaults.presliding_fraction, metavar="X",
                        help="torque triangle peak / break-away level (default 0.8)")
    parser.add_argument("--presliding-period", type=float, default=defaults.presliding_period, metavar="S",
                        help=f"torque triangle period [s] (default {defaults.presliding_period:g})")
    add_fmu_dir(parser)
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")


#: Identification setting (:class:`Settings` field) -> the option that sets it.
SETTING_OPTIONS = {
    "slow_velocities": "--slow-velocities", "fast_velocities": "--fast-velocities", "stribeck_step": "--loop-step",
    "pd_gain": "--loop-gain", "pd_lambda": "--loop-lambda", "slow_segment_duration": "--slow-duration",
    "fast_segment_duration": "--fast-duration", "viscous_from": "--viscous-from",
    "presliding_fraction": "--presliding-fraction", "presliding_period": "--presliding-period",
    "inertia": "--inertia", "rule_velocity": "--rule-velocities",
}


def run(args):
    """Run ``servo-cosim identify``; returns the exit status (:mod:`servo_cosim.scenarios.cli.exit_codes`)."""
    plant_parameters = dict(args.plant_param)
    if args.encoder_bits is not None:
        if not 1 <= args.encoder_bits <= 40:
            raise ScenarioError(None, "--encoder-bits", f"{args.encoder_bits}: expected 1..40")
        plant_parameters["encoder_resolution"] = 2.0 * math.pi / 2 ** args.encoder_bits
    settings = Settings(slow_velocities=tuple(args.slow_velocities), fast_velocities=tuple(args.fast_velocities),
                        stribeck_step=args.loop_step, pd_gain=args.loop_gain, pd_lambda=args.loop_lambda,
                        slow_segment_duration=args.slow_duration, fast_segment_duration=args.fast_duration,
                        viscous_from=args.viscous_from, presliding_fraction=args.presliding_fraction,
                        presliding_period=args.presliding_period,
                        inertia=args.inertia, rule_velocity=tuple(args.rule_velocities))
    velocity_output = None if args.velocity_output.lower() == "none" else args.velocity_output
    check_output_folder(args.out)  # before the identification runs, not after
    try:
        settings.check()
    except SettingError as error:
        option = SETTING_OPTIONS.get(error.setting)
        raise ScenarioError(None, option, f"{error.value!r} is invalid: {error.rule}" if option else str(error)) \
            from None
    announce_fmu_folder(args.fmu_dir)
    try:
        with Rig(args.plant, plant_parameters, args.torque_input, args.position_output, velocity_output,
                 args.fmu_dir) as rig:
            result = identify(rig, settings, echo=print)
    except IdentificationError as error:
        raise CommandFailed(f"identification failed: {error}") from error
    except RuntimeError as error:  # a co-simulation that failed while stepping
        raise CommandFailed(str(error)) from error
    out = Path(args.out)
    header, tables, comments = identification_tables(result)
    write_parameter_file(out / "identified.toml", header, tables, comments)
    written = [out / "identified.toml"]
    if not args.no_plots:
        plot_presliding(result, out / "presliding.png")
        plot_stribeck(result, out / "stribeck.png")
        written += [out / "presliding.png", out / "stribeck.png"]
    print(summary_text(result))
    for warning in result.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    print(f"wrote {', '.join(str(p) for p in written)} in {result.wall_time:.1f} s")
    return EXIT_OK


def summary_text(result):
    """The table printed by ``servo-cosim identify``."""
    p, s = result.presliding, result.stribeck
    presliding = (f"sigma0 = {p.sigma0:.5g} N.m/rad (Dahl fit on {p.samples} samples; straight-line cross-check "
                  f"{p.secant_sigma0:.5g}); presliding break-away {p.breakaway_pos:.4g} / {p.breakaway_neg:.4g} N.m"
                  if p.samples else f"sigma0 = {p.sigma0:.5g} N.m/rad NOT identified (the controller's default: "
                                    f"the encoder is too coarse for presliding, see the warning)")
    lines = [
        presliding,
        f"d0 = {result.d0:.5g} N.m.s/rad (|v| >= {result.settings.viscous_from:g} rad/s)",
        f"Stribeck fit: Fc+ {s.Fc_pos:.4g}, Fs+ {s.Fs_pos:.4g}, Fc- {s.Fc_neg:.4g}, Fs- {s.Fs_neg:.4g} N.m, "
        f"vs {s.vs:.4g} rad/s, delta {s.delta:.3g} (RMS relative error {s.rms_relative_error:.2%})",
        f"{'velocity [rad/s]':>17s} {'|F| [N.m]':>11s} {'g = |F|-d0|v|':>14s}  steady",
    ]
    for seg in result.segments:
        g = abs(seg.level) - result.d0 * abs(seg.velocity)
        lines.append(f"{seg.velocity:17.5g} {abs(seg.level):11.5g} {g:14.5g}  {'yes' if seg.steady else 'NO'}")
    lines.append(f"{'rule v_i [rad/s]':>17s} {'F_i [N.m]':>11s} {'alpha_i [1/s]':>14s}")
    for v, level, alpha in zip(result.rule_velocity, result.rule_level, result.rule_alpha):
        lines.append(f"{v:17.5g} {level:11.5g} {alpha:14.6g}")
    return "\n".join(lines)

