"""Figures of a scenario's runs, in the manner of the paper's Fig. 7-9.

``<run>.png``: (a) the tracking error ``e = q_ref - q`` [mrad] against time
[s], on the same scale for every run of the scenario; (b) the joint position
(black) and the reference (grey, dotted) [rad]; when the run's CSV records
them, (c) the control torque and (d) the true friction torque of the plant
against the controller's estimate [N.m].
``comparison.png``: one panel per run (the errors in mrad on one shared
scale: readable with five modes), a close-up of each run's error around the
first velocity reversal after the transient, and the RMS values.
The errors are drawn from the full-rate metric signals; torques and friction
from the recorded (decimated) CSV.
"""
import numpy as np

from servo_cosim.scenarios.output.figures import pyplot, save_figure
from servo_cosim.scenarios.output.metrics import tracking_error
from servo_cosim.scenarios.output.results import read_csv

#: rad -> mrad, the unit of every error axis.
MRAD = 1e3

__all__ = ["write_figures", "plot_run", "plot_comparison", "error_scale", "first_reversal"]


def _title(entry):
    mode = f" (mode {entry['mode']})" if entry.get("mode") is not None else ""
    text = f"{entry['name']}{mode}"
    if entry.get("description"):
        text += f": {entry['description']}"
    if not entry.get("complete", True):
        text += f" [{entry['status']}, {entry['steps_done']}/{entry['n_steps']} steps]"
    return text


def _partial(entry):
    """The run stopped before its last step (interrupted, diverged, failed): its errors cover part of the time."""
    return entry.get("steps_done", 0) < entry.get("n_steps", 0)


def error_scale(signal_sets, transient=0.0):
    """Half-height [mrad] of the error axes shared by every run: the largest |e| after the transient."""
    largest = 0.0
    for signals in signal_sets.values():
        after = signals["time"] >= signals["time"][0] + transient
        e = np.abs(tracking_error(signals)[after])
        e = e[np.isfinite(e)]
        if e.size:
            largest = max(largest, float(e.max()))
    return 1.1 * MRAD * largest if largest > 0.0 else None


def plot_run(signals, entry, names, path, scale=None, recorded=None, torques=None):
    """Write the figure of one run.

    Parameters
    ----------
    signals : dict
        ``RunResult.signals`` (full rate).
    entry : dict
        The run's ``summary.json`` entry (name, mode, description, errors).
    names : tuple of str
        Labels of the reference and position variables.
    path : pathlib.Path
    scale : float, optional
        Half-height of the error axis [mrad] (shared across the scenario's runs).
    recorded : tuple, optional
        ``(columns, data)`` of the run's CSV, for the torque panels.
    torques : dict, optional
        ``{"tau", "friction", "estimate"}`` -> recorded column names.
    """
    plt = pyplot()
    t, e = signals["time"], tracking_error(signals)
    panels = [("tau",), ("friction", "estimate")]
    columns = recorded[0] if recorded is not None else []
    extra = [p for p in panels if torques and all(torques.get(k) in columns for k in p)]
    figure, axes = plt.subplots(2 + len(extra), 1, figsize=(9, 6.5 + 2.5 * len(extra)), sharex=True,
                                layout="constrained")
    top, bottom = axes[0], axes[1]
    top.plot(t, MRAD * e, color="black", linewidth=0.7)
    top.axhline(0.0, color="0.6", linewidth=0.5)
    top.set_ylabel("tracking error e = q_ref - q [mrad]")
    if scale:
        top.set_ylim(-scale, scale)
    rms = entry.get("rms_error")
    top.set_title("(a) tracking error" + (f", RMS {MRAD * rms:.3g} mrad" if rms is not None else "")
                  + (" (same scale for every run)" if scale else ""), fontsize=10)
    top.grid(True, linewidth=0.3)
    bottom.plot(t, signals["reference"], color="0.55", linestyle=":", linewidth=1.4, label=f"reference {names[0]}")
    bottom.plot(t, signals["position"], color="black", linewidth=0.7, label=f"position {names[1]}")
    bottom.set_ylabel("joint position [rad]")
    bottom.set_title("(b) joint position and reference", fontsize=10)
    bottom.legend(loc="upper right", fontsize=8)
    bottom.grid(True, linewidth=0.3)
    for axis, keys, letter in zip(axes[2:], extra, "cd"):
        data = recorded[1]
        column = lambda key: data[:, columns.index(torques[key])]
        if keys == ("tau",):
            axis.plot(data[:, 0], column("tau"), color="black", linewidth=0.7, label=torques["tau"])
            axis.set_title(f"({letter}) control torque", fontsize=10)
        else:
            axis.plot(data[:, 0], column("friction"), color="black", linewidth=0.9,
                      label=f"true friction {torques['friction']}")
            axis.plot(data[:, 0], column("estimate"), color="tab:red", linewidth=0.7, linestyle="--",
                      label=f"estimate {torques['estimate']}")
            axis.set_title(f"({letter}) true friction torque and its estimate", fontsize=10)
        axis.set_ylabel("torque [N.m]")
        axis.legend(loc="upper right", fontsize=8)
        axis.grid(True, linewidth=0.3)
    axes[-1].set_xlabel("time t [s]")
    figure.suptitle(_title(entry), fontsize=11)
    save_figure(figure, path, dpi=110)
    plt.close(figure)


def first_reversal(signals, transient, reversal_velocity):
    """``(start, stop)`` [s] of the first reversal window after the transient (|qd_ref| below the threshold), or None."""
    t, v = signals["time"], signals["reference_velocity"]
    inside = (t >= t[0] + transient) & (np.abs(v) < reversal_velocity)
    if not inside.any():
        return None
    first = int(np.argmax(inside))
    last = first + int(np.argmax(~inside[first:])) if (~inside[first:]).any() else t.size - 1
    width = max(t[last] - t[first], 10 * (t[1] - t[0]) if t.size > 1 else 0.0)
    return t[first] - width, t[last] + width


def plot_comparison(signal_sets, entries, path, transient=0.0, reversal_velocity=None):
    """One row per run: its error [mrad] on a shared scale (left), a reversal close-up (right); RMS bars below."""
    plt = pyplot()
    shown = [e for e in entries if signal_sets.get(e["name"]) and signal_sets[e["name"]]["time"].size]
    scale = error_scale({e["name"]: signal_sets[e["name"]] for e in shown}, transient)
    figure = plt.figure(figsize=(11, 2.0 * len(shown) + 3.2), layout="constrained")
    grid = figure.add_gridspec(len(shown) + 1, 3, height_ratios=[1.0] * len(shown) + [1.4])
    window = None
    if reversal_velocity is not None and shown:
        window = first_reversal(signal_sets[shown[0]["name"]], transient, reversal_velocity)
    for row, entry in enumerate(shown):
        signals = signal_sets[entry["name"]]
        t, e = signals["time"], MRAD * tracking_error(signals)
        left = figure.add_subplot(grid[row, :2])
        left.plot(t, e, color="black", linewidth=0.5)
        partial = f"\n{entry['status']} at {entry['steps_done']}/{entry['n_steps']}" if _partial(entry) else ""
        left.set_ylabel(f"{entry['name']}{partial}\ne [mrad]", fontsize=8)
        if scale:
            left.set_ylim(-scale, scale)
        left.grid(True, linewidth=0.3)
        if row == 0:
            left.set_title("tracking error e = q_ref - q, the same scale for every run", fontsize=10)
        if row == len(shown) - 1:
            left.set_xlabel("time t [s]")
        right = figure.add_subplot(grid[row, 2])
        if window is not None:
            mask = (t >= window[0]) & (t <= window[1])
            right.plot(t[mask], e[mask], color="tab:red", linewidth=0.8)
            left.axvspan(window[0], window[1], color="tab:red", alpha=0.15)
            if row == 0:
                right.set_title("close-up: first velocity reversal", fontsize=10)
        right.grid(True, linewidth=0.3)
        right.tick_params(labelsize=7)
    bottom = figure.add_subplot(grid[len(shown), :])
    measured = [e for e in entries if e.get("rms_error")]
    bars = bottom.bar([e["name"] + ("\n(partial)" if _partial(e) else "") for e in measured],
                      [MRAD * e["rms_error"] for e in measured], color=["white" if _partial(e) else "0.45"
                                                                        for e in measured],
                      edgecolor="0.45", hatch=[("//" if _partial(e) else None) for e in measured])
    for bar, entry in zip(bars, measured):
        ratio = entry.get("improvement_over_baseline")
        label = f"{entry['status']}, {entry['steps_done']}/{entry['n_steps']} steps" if _partial(entry) else (
            f"x{ratio:.1f}" if ratio is not None else None)
        if label is not None:
            bottom.annotate(label, (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                            ha="center", va="bottom", fontsize=8)
    bottom.set_yscale("log")
    bottom.set_ylabel("RMS error [mrad]")
    bottom.set_title("RMS error per run (label: RMS(baseline) / RMS(run); hatched: a partial run, its RMS over "
                     "the steps it ran, no ratio)", fontsize=10)
    bottom.grid(True, axis="y", linewidth=0.3)
    save_figure(figure, path, dpi=110)
    plt.close(figure)


def _torque_columns(system):
    """The recorded names of the control torque, the plant's true friction and the controller's estimate."""
    metrics = system.scenario.metrics
    plant = metrics.position.component
    controller = metrics.mode.component if metrics.mode is not None else None
    names = {"friction": f"{plant}.friction_torque"}
    if controller is not None:
        names.update({"tau": f"{controller}.tau", "estimate": f"{controller}.friction_estimate"})
    return names


def write_figures(system, summary, results, out_dir):
    """Write ``<run>.png`` for every run with data and ``comparison.png``; return their paths."""
    metrics = system.scenario.metrics
    names = (str(metrics.reference), str(metrics.position))
    paths = []
    signal_sets = {name: result.signals for name, result in results.items() if result.steps_done > 0}
    scale = error_scale(signal_sets, metrics.transient)
    torques = _torque_columns(system)
    for entry in summary["runs"]:
        signals = signal_sets.get(entry["name"])
        if signals is None:
            continue
        recorded = read_csv(out_dir / entry["csv"]) if entry.get("csv") else None
        path = out_dir / f"{entry['name']}.png"
        plot_run(signals, entry, names, path, scale=scale, recorded=recorded, torques=torques)
        paths.append(path)
    if len(signal_sets) > 1:
        path = out_dir / "comparison.png"
        plot_comparison(signal_sets, summary["runs"], path, metrics.transient, metrics.reversal_velocity)
        paths.append(path)
    return paths
