"""``servo-cosim design``: options, the check or choice of the gain schedule and what it prints.

A parameter file with ``rule_gain`` (or ``--gains``) is a given schedule:
it is checked, and refused (exit status 2) when a pole is in the closed
right half plane anywhere; otherwise a schedule is chosen. Writes
``<out>/designed.toml``, ``<out>/damping_low_velocity.png`` (the paper's
Fig. 4), ``<out>/damping_high_velocity.png`` (Fig. 5) and
``<out>/schedule.png``. The method: ``docs/method.md#choosing-the-gains``.

The disturbance observer (``controller/disturbance.py``) is checked in the
sampled loop with the final schedule at ``--disturbance-bandwidth`` (default
the file's ``disturbance_bandwidth``), with the measured velocity and with its
own; ``--choose-bandwidth`` picks the bandwidth by running the paper experiment
(docs/method.md#choosing-the-bandwidth).
"""
import argparse
import datetime
from pathlib import Path

from servo_cosim.controller.fuzzy import PAPER_RULE_VELOCITY
from servo_cosim.controller.parameter_file import CONTROLLER_TABLE, load_parameter_file, read_parameter_file
from servo_cosim.controller.parameters import DEFAULT_RULE_GAIN
from servo_cosim.scenarios.cli.common import CommandFailed, add_fmu_dir, announce_fmu_folder
from servo_cosim.scenarios.cli.exit_codes import EXIT_OK
from servo_cosim.scenarios.output.parameter_files import CONTROLLER_COMMENTS, write_parameter_file
from servo_cosim.scenarios.output.results import check_output_folder
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.workflows.design.choose import choose_schedule
from servo_cosim.scenarios.workflows.design.model import CRITERIA, DesignSettings, PAPER_SIGN_GAIN, rule_points, model_from_file
from servo_cosim.scenarios.workflows.design.disturbance import BandwidthChoice, choose_bandwidth, eso_check
from servo_cosim.scenarios.workflows.design.paper import paper_eso_metrics, paper_rms
from servo_cosim.scenarios.workflows.design.plots import plot_damping_maps, plot_schedule
from servo_cosim.scenarios.workflows.design.stability import check_schedule, instability_message, sampled_check, stability_boundary

__all__ = ["PARSER", "add_arguments", "run", "design_table"]

PARSER = {"help": "check or choose the observer gains by local stability (docs/method.md#stability)"}


def _gain_list(text):
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def add_arguments(parser):
    """Add the ``design`` options to ``parser`` (an ``argparse.ArgumentParser``)."""
    d = DesignSettings()
    parser.add_argument("--params", required=True, metavar="FILE",
                        help="parameter file (from servo-cosim identify, or a designed one)")
    parser.add_argument("--out", default="results/design", metavar="DIR",
                        help="output folder (default results/design)")
    parser.add_argument("--gains", type=_gain_list, metavar="L,L,...",
                        help="check this schedule instead of the file's rule_gain (one gain per rule; "
                             "write --gains=-0.1,... when the first is negative)")
    parser.add_argument("--choose", action="store_true",
                        help="choose a new schedule even when the file has rule_gain (reported for comparison)")
    parser.add_argument("--criterion", choices=CRITERIA, default=d.criterion,
                        help="max-gain: largest gains meeting the criteria (default); "
                             "max-damping: largest minimum damping")
    parser.add_argument("--min-damping", type=float, default=d.min_damping, metavar="Z",
                        help=f"smallest damping of any error pole (default {d.min_damping})")
    parser.add_argument("--min-rate", type=float, default=d.min_rate, metavar="R",
                        help=f"smallest decay rate of the slowest error pole [1/s] (default {d.min_rate:g})")
    parser.add_argument("--sample-period", type=float, default=d.sample_period, metavar="H",
                        help=f"controller sample period [s] (default {d.sample_period:g})")
    parser.add_argument("--bandwidth", type=float, default=d.bandwidth, metavar="B",
                        help=f"bound on |s| h of the two slowest poles (default {d.bandwidth})")
    parser.add_argument("--max-gain", type=float, default=d.max_gain, metavar="L",
                        help=f"largest gain considered (default {d.max_gain:g})")
    parser.add_argument("--points", type=int, default=d.points_per_interval, metavar="N",
                        help=f"check-grid points per rule interval (default {d.points_per_interval})")
    parser.add_argument("--paper-check", type=float, default=0.0, metavar="SECONDS",
                        help="also run the paper scenario (fuzzy observer) for this long with the chosen and "
                             "the controller's default gains and print the RMS errors (default: skip)")
    parser.add_argument("--disturbance-bandwidth", type=float, default=None, metavar="W",
                        help="disturbance-observer bandwidth to check [rad/s] (default: the file's "
                             "disturbance_bandwidth, else the controller's default)")
    c = BandwidthChoice()
    parser.add_argument("--choose-bandwidth", action="store_true",
                        help="choose the disturbance-observer bandwidth: the smallest RMS error of the paper "
                             "experiment among the stable candidates whose torque roughness is within the bound")
    parser.add_argument("--bandwidths", type=_gain_list, default=list(c.candidates), metavar="W,W,...",
                        help="candidate bandwidths [rad/s] (default " + ",".join(f"{b:g}" for b in c.candidates) + ")")
    parser.add_argument("--encoder-resolution", type=float, default=c.encoder_resolution, metavar="RAD",
                        help=f"encoder count of the bandwidth runs [rad] (default 2 pi / 2^12 = "
                             f"{c.encoder_resolution:.4g})")
    parser.add_argument("--max-roughness", type=float, default=None, metavar="NM",
                        help="largest torque roughness [N.m] (default: that of PD alone differentiating the "
                             "same encoder)")
    parser.add_argument("--bandwidth-velocity", type=int, choices=(1, 3), default=3, metavar="SOURCE",
                        help="velocity of the bandwidth runs: 3 the observer's v_hat (default), 1 the plant's "
                             "velocity output (then PD alone uses it too)")
    parser.add_argument("--bandwidth-stop", type=float, default=c.stop, metavar="SECONDS",
                        help=f"length of each bandwidth run [s] (default {c.stop:g}, the whole paper experiment)")
    add_fmu_dir(parser)
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")


def _format_check(label, check, points, sampled=None):
    r, e = check["report"], check["report_eq12"]
    lines = [
        f"{label}: {'stable' if check['stable'] else 'UNSTABLE'}; blended A(alpha(v), L(v)): smallest damping "
        f"{check['min_damping']:.4f} at v = {check['v_min_damping']:.6g} rad/s, slowest rate "
        f"{check['slowest_rate']:.4g} 1/s at v = {check['v_slowest']:.6g} rad/s, largest loop-pole modulus "
        f"{check['loop_modulus']:.4g} rad/s at v = {check['v_loop_modulus']:.6g} rad/s",
        f"    servo_cosim.controller.stability.schedule_report (blended, {min(points, 400)} points/interval): damping "
        f"{r['min_damping']:.4f} at v = {r['v_min_damping']:.6g}, rate {r['slowest_rate']:.4g} at v = "
        f"{r['v_slowest']:.6g}, stable {r['stable']}",
        f"    paper eq. 12 pairings A(alpha_i, L(v)), A(alpha_i+1, L(v)): damping {e['min_damping']:.4f} at v = "
        f"{e['v_min_damping']:.6g}, rate {e['slowest_rate']:.4g} at v = {e['v_slowest']:.6g}, stable {e['stable']}",
        f"    {'v_i [rad/s]':>12s} {'alpha_i [1/s]':>14s} {'L_i':>11s} {'damping':>8s} {'rate [1/s]':>11s} "
        f"{'loop |s|':>9s}",
    ]
    if sampled is not None:
        lines.insert(3, f"    sampled-data check (zero-order hold, exact observer update, h = {sampled['h']:g} s): "
                        f"{'stable' if sampled['stable'] else 'UNSTABLE'}, largest eigenvalue modulus "
                        f"{sampled['max_modulus']:.6f} at v = {sampled['v_max_modulus']:.6g} rad/s")
    for rule in check["per_rule"]:
        lines.append(f"    {rule['v']:12.5g} {rule['alpha']:14.6g} {rule['L']:11.5g} {rule['min_damping']:8.4f} "
                     f"{rule['rate']:11.4g} {rule['loop_modulus']:9.4g}")
    return "\n".join(lines)


def run(args):
    """Run ``servo-cosim design``; returns the exit status.

    0: schedule chosen (or the given one is stable) and written; 2: usage
    error or a given schedule that is unstable somewhere (the message names
    the velocities); 1: the paper check failed to run.
    """
    settings = DesignSettings(min_damping=args.min_damping, min_rate=args.min_rate,
                              sample_period=args.sample_period, bandwidth=args.bandwidth,
                              max_gain=args.max_gain, points_per_interval=args.points, criterion=args.criterion)
    check_output_folder(args.out)
    try:
        settings.check()
        p, has_gains = model_from_file(args.params)
    except ValueError as error:  # a setting out of range, an unreadable parameter file: names the value
        raise ScenarioError(None, None, str(error)) from None
    n = int(p.n_rules)
    velocity, alphas = rule_points(p)
    given = None
    if args.gains is not None:
        if len(args.gains) != n:
            raise ScenarioError(None, "--gains", f"{len(args.gains)} values; the model has {n} rules")
        given = list(args.gains)
    elif has_gains:
        given = list(p.rule_gain[:n])

    print(f"model: {n} rules at v = {', '.join(f'{x:g}' for x in velocity)} rad/s; J = {p.J:g}, K = {p.K:g}, "
          f"lambda = {p.lambda_:g}, sigma0 = {p.sigma0:.6g}")
    boundary = stability_boundary(alphas, p)
    print("stable region (eigenvalues): L > L_min(alpha_i) = "
          + ", ".join(f"{b:.4g}" for b in boundary) + " at the rules (Routh-Hurwitz: docs/method.md#stability)")
    schedules = {}
    checks = {}
    if given is not None:
        check = check_schedule(p, given, settings)
        checks["given"] = check
        sampled = ({**sampled_check(p, given, settings.sample_period), "h": settings.sample_period}
                   if check["stable"] else None)
        print(_format_check("given schedule L = [" + ", ".join(f"{g:g}" for g in given) + "]", check,
                            settings.points_per_interval, sampled))
        if not check["stable"]:
            raise ScenarioError(None, None, f"the given gain schedule is {instability_message(p, check)}; "
                                            f"refusing it (every L > L_min(alpha) is stable: in the paper's "
                                            f"'-l r' sign, l = -L)")
        schedules["given"] = given
    if given is None or args.choose:
        try:
            chosen = choose_schedule(p, settings)
        except ValueError as error:  # no schedule meets the criteria: they are the user's options
            raise ScenarioError(None, None, str(error)) from None
        check = check_schedule(p, chosen, settings)
        checks["chosen"] = check
        schedules["chosen"] = chosen
        sampled = {**sampled_check(p, chosen, settings.sample_period), "h": settings.sample_period}
        print(f"criterion {settings.criterion}: damping >= {settings.min_damping}, slowest rate >= "
              f"{settings.min_rate:g} 1/s, two slowest |s| <= {settings.bandwidth:g}/h = {settings.max_modulus:g} rad/s")
        print(_format_check("chosen schedule L = [" + ", ".join(f"{g:.5g}" for g in chosen) + "]", check,
                            settings.points_per_interval, sampled))
        final = chosen
    else:
        final = given
    if n == len(PAPER_RULE_VELOCITY) and tuple(velocity) == PAPER_RULE_VELOCITY:
        schedules.setdefault("controller default", list(DEFAULT_RULE_GAIN))

    bandwidth = p.disturbance_bandwidth if args.disturbance_bandwidth is None else args.disturbance_bandwidth
    if args.choose_bandwidth:
        bandwidth = _choose_bandwidth(args, p, final, settings)
    elif not bandwidth > 0.0:
        raise ScenarioError(None, "--disturbance-bandwidth", f"{bandwidth!r}: expected > 0 rad/s")
    observer = {source: eso_check(p, final, settings.sample_period, bandwidth, source) for source in (1, 3)}
    print(_format_eso(bandwidth, settings.sample_period, observer))

    out = Path(args.out)
    final_check = checks["chosen" if "chosen" in checks else "given"]
    table = design_table(settings, final, final_check, boundary, sampled, chosen="chosen" in checks)
    table.update(eso_table(bandwidth, observer, chosen=args.choose_bandwidth))
    written = [_write_designed(args, out, final, table, bandwidth if args.choose_bandwidth else None)]
    if not args.no_plots:
        written += _write_figures(p, schedules, final, out, settings)
    if args.paper_check > 0:
        _paper_check(args, final, schedules)
    print(f"wrote {', '.join(str(x) for x in written)}")
    return EXIT_OK


def design_table(settings, final, final_check, boundary, sampled, chosen):
    """The ``[design]`` table of ``designed.toml``: the criteria and the check of the final schedule."""
    return {
        "criterion": settings.criterion if chosen else "given schedule (checked)",
        "min_damping": settings.min_damping, "min_rate": settings.min_rate,
        "sample_period": settings.sample_period, "bandwidth": settings.bandwidth,
        "points_per_interval": settings.points_per_interval,
        "rule_gain": [float(x) for x in final],
        "worst_damping": final_check["min_damping"], "v_worst_damping": final_check["v_min_damping"],
        "slowest_rate": final_check["slowest_rate"], "v_slowest_rate": final_check["v_slowest"],
        "largest_loop_modulus": final_check["loop_modulus"],
        "eq12_worst_damping": final_check["eq12"]["min_damping"],
        "eq12_v_worst_damping": final_check["eq12"]["v_min_damping"],
        "stability_boundary": [float(b) for b in boundary],
        "sampled_stable": sampled["stable"],
        "sampled_max_modulus": sampled["max_modulus"],
    }


def _format_eso(bandwidth, h, observer):
    """The lines of the disturbance observer's check in the sampled loop."""
    lines = [f"disturbance observer, bandwidth {bandwidth:g} rad/s (triple pole at z = exp(-{bandwidth:g} h), "
             f"h = {h:g} s), sampled loop with the schedule over the rule range:"]
    for source, label in ((1, "measured velocity (velocity_source 1)"), (3, "its own v_hat (velocity_source 3)")):
        c = observer[source]
        low, high = c["inertia_margin"]
        lines.append(f"    {label}: {'stable' if c['stable'] else 'UNSTABLE'}, largest |z| {c['max_modulus']:.6f} at "
                     f"v = {c['v_max_modulus']:.6g} rad/s; smallest damping {c['min_damping']:.4f} at v = "
                     f"{c['v_min_damping']:.6g}; slowest rate {c['slowest_rate']:.4g} 1/s at v = "
                     f"{c['v_slowest']:.6g}; stable for a true inertia of {low:.3g} to {high:.3g} J")
    return "\n".join(lines)


def eso_table(bandwidth, observer, chosen):
    """The disturbance observer's entries of the ``[design]`` table."""
    table = {"disturbance_bandwidth": bandwidth,
             "disturbance_bandwidth_chosen": bool(chosen)}
    for source in (1, 3):
        c = observer[source]
        table.update({f"eso_v{source}_stable": c["stable"], f"eso_v{source}_max_modulus": c["max_modulus"],
                      f"eso_v{source}_min_damping": c["min_damping"], f"eso_v{source}_slowest_rate": c["slowest_rate"],
                      f"eso_v{source}_inertia_margin": [float(x) for x in c["inertia_margin"]]})
    return table


def _choose_bandwidth(args, p, final, settings):
    """Run the paper experiment per candidate bandwidth, print the trade-off and return the choice [rad/s].

    Raises
    ------
    ScenarioError
        Bad options or parameter file, or no candidate meets the bound.
    CommandFailed
        The runs failed.
    """
    choice = BandwidthChoice(candidates=tuple(args.bandwidths), encoder_resolution=args.encoder_resolution,
                             max_roughness=args.max_roughness if args.max_roughness is not None else 1.0,
                             stop=args.bandwidth_stop)
    try:
        choice.check()
        values = load_parameter_file(args.params)
    except ValueError as error:
        raise ScenarioError(None, None, str(error)) from None
    values = {k: v for k, v in values.items() if not k.startswith("rule_gain[")}
    values.update({f"rule_gain[{i + 1}]": float(g) for i, g in enumerate(final)})
    announce_fmu_folder(args.fmu_dir)
    try:
        results = paper_eso_metrics(values, choice.candidates, choice.encoder_resolution, stop=choice.stop,
                                    velocity_source=args.bandwidth_velocity, fmu_dir=args.fmu_dir)
    except RuntimeError as error:
        raise CommandFailed(f"the bandwidth runs failed: {error}") from error
    pd = results.pop(None)
    if args.max_roughness is None:
        choice.max_roughness = pd["torque_roughness"]
    source = args.bandwidth_velocity
    stable = {b: eso_check(p, final, settings.sample_period, b, source)["stable"] for b in choice.candidates}
    print(f"bandwidth runs: the paper experiment, {choice.stop:g} s, encoder {choice.encoder_resolution:.4g} rad, "
          f"fuzzy_observer_eso with {'its own v_hat' if source == 3 else 'the measured velocity'}; PD alone "
          f"({'velocity differentiated' if source == 3 else 'measured velocity'}): RMS error "
          f"{pd['rms_error']:.4e} rad, torque roughness {pd['torque_roughness']:.4e} N.m")
    print(f"    {'bandwidth [rad/s]':>18s} {'RMS error [rad]':>16s} {'over PD':>8s} {'roughness [N.m]':>16s} "
          f"{'sampled loop':>13s}")
    for b in choice.candidates:
        r = results[b]
        print(f"    {b:18g} {r['rms_error']:16.4e} {pd['rms_error'] / r['rms_error']:8.2f} "
              f"{r['torque_roughness']:16.4e} {'stable' if stable[b] else 'UNSTABLE':>13s}")
    chosen = choose_bandwidth(results, choice, stable)
    if chosen is None:
        raise ScenarioError(None, "--bandwidths", f"no candidate bandwidth is stable with a torque roughness <= "
                                                  f"{choice.max_roughness:.4g} N.m; give lower --bandwidths or a "
                                                  f"larger --max-roughness")
    print(f"chosen bandwidth {chosen:g} rad/s: the smallest RMS error with a torque roughness <= "
          f"{choice.max_roughness:.4g} N.m" + (" (PD alone's)" if args.max_roughness is None else ""))
    return chosen


def _write_designed(args, out, final, table, bandwidth=None):
    """``<out>/designed.toml``: the parameter file with ``rule_gain`` (and a chosen bandwidth) set, the ``[design]`` table."""
    document = read_parameter_file(args.params)
    document[CONTROLLER_TABLE]["rule_gain"] = [float(x) for x in final]
    if bandwidth is not None:
        document[CONTROLLER_TABLE]["disturbance_bandwidth"] = float(bandwidth)
    document["design"] = table
    header = [f"designed by servo-cosim design from {args.params}, "
              f"{datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
              "[controller]: FuzzyFrictionController parameters by FMI name (rule_gain: the design);",
              "[design]: criteria and the frozen-velocity check of the schedule (docs/method.md#stability)."]
    source_lines = [line[2:] for line in Path(args.params).read_text(encoding="utf-8").splitlines()
                    if line.startswith("# ")][:2]
    header += [f"from: {line}" for line in source_lines]
    path = out / "designed.toml"
    write_parameter_file(path, header, document, {CONTROLLER_TABLE: CONTROLLER_COMMENTS})
    return path


def _write_figures(p, schedules, final, out, settings):
    """The damping maps (the paper's Fig. 4 and 5) and the schedule figure; returns their paths."""
    n = int(p.n_rules)
    marks = {"chosen" if "chosen" in schedules else "given": final}
    if "controller default" in schedules:
        marks["controller default"] = schedules["controller default"]
    marks["paper l_i as L = -l (unstable at v = 0)"] = [-g for g in PAPER_SIGN_GAIN][:n] \
        if n == len(PAPER_SIGN_GAIN) else final
    written = []
    for kind, name in (("low", "damping_low_velocity.png"), ("high", "damping_high_velocity.png")):
        plot_damping_maps(p, marks, out / name, kind, settings)
        written.append(out / name)
    plot_schedule(p, schedules, out / "schedule.png", settings)
    return written + [out / "schedule.png"]


def _paper_check(args, final, schedules):
    """Run the paper scenario with the designed (and the default) gains and print the errors.

    Raises
    ------
    CommandFailed
        A run of the paper scenario failed.
    """
    compare = {"designed": final}
    if "controller default" in schedules:
        compare["controller default"] = schedules["controller default"]
    announce_fmu_folder(args.fmu_dir)
    try:
        rms = paper_rms(load_parameter_file(args.params), compare, stop=args.paper_check, fmu_dir=args.fmu_dir)
    except RuntimeError as error:
        raise CommandFailed(f"the paper check failed: {error}") from error
    for label, metrics in rms.items():
        print(f"paper scenario, fuzzy_observer, {args.paper_check:g} s, {label} gains: RMS error "
              f"{metrics['rms_error']:.4e} rad, max {metrics['max_error']:.4e} rad, reversal peak "
              f"{metrics['reversal_peak_error']:.4e} rad")

