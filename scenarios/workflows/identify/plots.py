"""The figures of an identification: the presliding curve (the paper's Fig. 1) and the Stribeck curve (Fig. 2)."""
import numpy as np

from servo_cosim.scenarios.output.figures import pyplot, save_figure
from servo_cosim.scenarios.workflows.identify.fits import dahl_position


# -- figures -----------------------------------------------------------------------------------

def plot_presliding(result, path):
    """Paper Fig. 1: torque against micro-displacement, with the fitted Dahl curves."""
    plt = pyplot()

    p = result.presliding
    figure, axis = plt.subplots(figsize=(7.5, 5.5), layout="constrained")
    positive, negative = result.presliding_records
    axis.plot(1e6 * (positive["position"] - positive["position"][0]), positive["torque"], color="black",
              linewidth=0.8, label=f"torque triangle +-{abs(result.presliding_amplitudes[0]):.3g} N.m (one loop)")
    axis.plot(1e6 * (negative["position"] - negative["position"][0]), negative["torque"], color="0.5",
              linewidth=0.8, label=f"virgin curve to {result.presliding_amplitudes[1]:.3g} N.m")
    for amplitude, breakaway, offset in ((result.presliding_amplitudes[0], p.breakaway_pos, p.offset_pos),
                                         (result.presliding_amplitudes[1], p.breakaway_neg, p.offset_neg)):
        if not np.isfinite(breakaway):  # not fitted: the encoder was too coarse
            continue
        torque = np.linspace(0.0, amplitude, 200)
        axis.plot(1e6 * dahl_position(torque, p.sigma0, breakaway, offset), torque, color="tab:red",
                  linewidth=1.2, linestyle="--")
    span = 0.5 * min(abs(a) for a in result.presliding_amplitudes)
    axis.plot(1e6 * np.array([-span, span]) / p.sigma0, [-span, span], color="tab:blue", linewidth=1.0,
              label=f"slope sigma0 = {p.sigma0:.4g} N.m/rad at the origin")
    axis.plot([], [], color="tab:red", linestyle="--",
              label=f"Dahl fit, breakaway {p.breakaway_pos:.3g} / {p.breakaway_neg:.3g} N.m")
    axis.set_xlabel("micro-displacement q - q(0) [micro-rad]")
    axis.set_ylabel("applied torque [N.m]")
    axis.set_title("Presliding (Dahl) curve below break-away (paper Fig. 1)", fontsize=10)
    axis.axhline(0.0, color="0.8", linewidth=0.5)
    axis.axvline(0.0, color="0.8", linewidth=0.5)
    axis.grid(True, linewidth=0.3)
    axis.legend(fontsize=8, loc="lower right")
    save_figure(figure, path, dpi=110)
    plt.close(figure)


def plot_stribeck(result, path):
    """Paper Fig. 2: friction levels around the velocity reversal, both signs (asymmetry)."""
    plt = pyplot()

    v, total, _ = result.stribeck_levels()
    signed = np.sign(v) * total
    s = result.stribeck
    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 5), layout="constrained")
    curve_v = np.concatenate([-np.geomspace(1.0, 1e-4, 300), np.geomspace(1e-4, 1.0, 300)])
    curve = np.sign(curve_v) * (s.level(curve_v) + result.d0 * np.abs(curve_v))
    rules = np.array(result.rule_velocity)
    rule_levels = np.sign(rules) * (np.array(result.rule_level) + result.d0 * np.abs(rules))
    unsteady = [x for x in result.segments if not x.steady]
    for axis, linear in ((left, False), (right, True)):
        axis.plot(curve_v, curve, color="tab:red", linewidth=1.0, label="Stribeck fit + d0 v")
        axis.plot(v, signed, "o", color="black", markersize=4, label="measured (steady segments)")
        if unsteady:
            axis.plot([x.velocity for x in unsteady], [x.level for x in unsteady], "x", color="0.5",
                      label="not steady (left out)")
        axis.plot(rules[rules != 0], rule_levels[rules != 0], "s", markerfacecolor="none", color="tab:blue",
                  markersize=8, label="rule levels F_i")
        axis.axhline(0.0, color="0.8", linewidth=0.5)
        axis.axvline(0.0, color="0.8", linewidth=0.5)
        axis.set_xlabel("velocity v [rad/s]")
        axis.set_ylabel("friction level F (mean torque in steady sliding) [N.m]")
        axis.grid(True, linewidth=0.3)
        if linear:
            limit = 0.1
            axis.set_xlim(-limit, limit)
            axis.set_title("(b) around the velocity reversal, linear axis", fontsize=10)
        else:
            axis.set_xscale("symlog", linthresh=1e-3)
            axis.set_title("(a) whole grid, symmetric log axis", fontsize=10)
            axis.legend(fontsize=8, loc="upper left")
    figure.suptitle(f"Friction levels (paper Fig. 2): Fs+ {s.Fs_pos:.3g}, Fs- {s.Fs_neg:.3g}, "
                    f"Fc+ {s.Fc_pos:.3g}, Fc- {s.Fc_neg:.3g} N.m, vs {s.vs:.3g} rad/s, d0 {result.d0:.3g} N.m.s/rad",
                    fontsize=10)
    save_figure(figure, path, dpi=110)
    plt.close(figure)
