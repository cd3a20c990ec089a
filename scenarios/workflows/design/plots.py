"""The figures of a design: damping maps over (velocity, gain) (the paper's Fig. 4 and 5) and the schedule."""
import numpy as np

from servo_cosim.scenarios.output.figures import pyplot, save_figure
from servo_cosim.scenarios.workflows.design.model import rule_points
from servo_cosim.scenarios.workflows.design.stability import error_poles_grid, pole_measures, schedule_grid, stability_boundary


# -- figures -----------------------------------------------------------------------------------

def _map_axes(kind):
    if kind == "low":
        alpha = np.linspace(-100.0, 0.0, 161)
        L = np.concatenate([-np.geomspace(1.0, 1e-5, 90), [0.0], np.geomspace(1e-5, 10.0, 120)])
    else:
        alpha = -np.geomspace(1e5, 10.0, 161)
        L = np.concatenate([-np.geomspace(100.0, 1e-3, 75), [0.0], np.geomspace(1e-3, 100.0, 120)])
    return alpha, L


def plot_damping_maps(p, schedules, path, kind, settings):
    """Damping maps over ``(alpha, L)``, the paper's Fig. 4 (``kind="low"``) or Fig. 5 (``"high"``).

    Three panels: (a) the dominant real pole (largest real part) [1/s]; (b) the damping of the
    complex pair (white where all three poles are real); (c) the smallest
    damping of the three poles, the design criterion, with the
    ``min_damping`` contour. Unstable regions are hatched and bounded by the
    stability boundary ``L_min(alpha)`` (:func:`stability_boundary`). The
    rules of each schedule are marked.

    Parameters
    ----------
    p : ControllerParameters
    schedules : dict
        ``{label: gains}`` to mark.
    path : pathlib.Path
    kind : str
        ``"low"``: ``alpha`` in [-100, 0] (very low velocities, linear axis);
        ``"high"``: ``alpha`` in [-1e5, -10] (log axis of ``-alpha``).
    settings : DesignSettings
    """
    import matplotlib.colors as colors

    plt = pyplot()

    alpha, L = _map_axes(kind)
    AA, LL = np.meshgrid(alpha, L)
    m = pole_measures(error_poles_grid(AA, LL, p))
    unstable = m["max_real"] >= 0.0
    boundary = stability_boundary(alpha, p)
    x = alpha if kind == "low" else -alpha
    X = AA if kind == "low" else -AA
    figure, axes = plt.subplots(1, 3, figsize=(17, 5.6), layout="constrained", sharey=True)
    real = m["real_pole"]
    panels = [
        (axes[0], real, "(a) dominant real pole s [1/s]", colors.SymLogNorm(linthresh=1.0, vmin=-1e5, vmax=1e3),
         "RdBu_r"),
        (axes[1], m["pair_damping"], "(b) damping of the complex pair", colors.Normalize(-1.0, 1.0), "RdBu"),
        (axes[2], m["min_damping"], "(c) smallest damping of the three poles", colors.Normalize(-1.0, 1.0), "RdBu"),
    ]
    velocity, alphas = rule_points(p)
    for axis, values, title, norm, cmap in panels:
        mesh = axis.pcolormesh(X, LL, values, norm=norm, cmap=cmap, shading="auto")
        figure.colorbar(mesh, ax=axis, shrink=0.85)
        axis.contourf(X, LL, unstable.astype(float), levels=[0.5, 1.5], colors="none", hatches=["xx"])
        axis.plot(x, boundary, color="black", linewidth=1.2)
        if axis is axes[2]:
            axis.contour(X, LL, m["min_damping"], levels=[settings.min_damping], colors="gold", linewidths=1.2)
        axis.set_yscale("symlog", linthresh=1e-5 if kind == "low" else 1e-3)
        if kind == "high":
            axis.set_xscale("log")
            axis.set_xlabel("-alpha [1/s] (log)")
        else:
            axis.set_xlabel("alpha [1/s]")
        axis.set_title(title, fontsize=10)
        for (label, gains), marker in zip(schedules.items(), "os^vD"):
            gains = np.asarray(gains, float)[:velocity.size]
            inside = (alphas >= alpha.min()) & (alphas <= alpha.max())
            axis.plot((alphas if kind == "low" else -alphas)[inside], gains[inside], marker, markersize=7,
                      markerfacecolor="none", markeredgecolor="black", linestyle="none", label=label)
    axes[0].set_ylabel("injection gain L [1] (symlog; the paper's l = -L)")
    axes[0].plot([], [], color="black", label="stability boundary L_min(alpha)")
    axes[0].fill_between([], [], hatch="xx", facecolor="none", label="unstable")
    axes[2].plot([], [], color="gold", label=f"damping = {settings.min_damping}")
    axes[0].legend(fontsize=7, loc="lower left")
    axes[2].legend(fontsize=7, loc="lower left")
    which = "very low velocities (paper Fig. 4)" if kind == "low" else "higher velocities (paper Fig. 5)"
    figure.suptitle(f"Error dynamics A(alpha, L) at {which}: K = {p.K:g}, lambda = {p.lambda_:g}, "
                    f"sigma0 = {p.sigma0:.4g}, J = {p.J:g}", fontsize=11)
    save_figure(figure, path, dpi=100)
    plt.close(figure)


def plot_schedule(p, schedules, path, settings):
    """Smallest damping and slowest decay rate over the velocity grid, per schedule (blended matrix)."""
    plt = pyplot()

    figure, (top, bottom) = plt.subplots(2, 1, figsize=(10, 7), sharex=True, layout="constrained")
    velocity, _ = rule_points(p)
    for label, gains in schedules.items():
        v, a, L, _ = schedule_grid(p, gains, settings.points_per_interval)
        m = pole_measures(error_poles_grid(a, L, p))
        top.plot(v, m["min_damping"], linewidth=1.0, label=label)
        bottom.plot(v, m["rate"], linewidth=1.0, label=label)
    top.axhline(settings.min_damping, color="gold", linewidth=1.0, label=f"min damping {settings.min_damping}")
    top.axhline(0.0, color="red", linewidth=0.8)
    bottom.axhline(settings.min_rate, color="gold", linewidth=1.0, label=f"min rate {settings.min_rate:g} 1/s")
    for axis in (top, bottom):
        axis.set_xscale("symlog", linthresh=1e-3)
        axis.grid(True, linewidth=0.3)
        for v in velocity:
            axis.axvline(v, color="0.8", linewidth=0.5)
    top.set_ylabel("smallest damping of A(alpha(v), L(v))")
    bottom.set_ylabel("slowest decay rate [1/s]")
    bottom.set_xlabel("velocity v [rad/s] (rule velocities: grey lines)")
    top.legend(fontsize=8)
    bottom.legend(fontsize=8)
    figure.suptitle("Frozen-velocity check of the gain schedules, blended pole and gain", fontsize=11)
    save_figure(figure, path, dpi=110)
    plt.close(figure)
