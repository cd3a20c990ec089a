"""Figures of a scenario's runs, in the manner of the paper's Fig. 7-9.

``<run>.png``: (a) the tracking error ``e = q_ref - q`` [rad] against time
[s]; (b) the joint position (black) and the reference (grey, dotted) [rad].
``comparison.png``: the errors of all runs on one axis and their RMS values.
Everything is drawn from the full-rate metric signals, not the decimated CSV.
"""
from scenarios.output.figures import pyplot, save_figure
from scenarios.output.metrics import tracking_error

__all__ = ["write_figures", "plot_run", "plot_comparison"]


def _title(entry):
    mode = f" (mode {entry['mode']})" if entry.get("mode") is not None else ""
    text = f"{entry['name']}{mode}"
    if entry.get("description"):
        text += f": {entry['description']}"
    if not entry.get("complete", True):
        text += f" [{entry['status']}, {entry['steps_done']}/{entry['n_steps']} steps]"
    return text


def plot_run(signals, entry, names, path):
    """Write the two-panel figure of one run.

    Parameters
    ----------
    signals : dict
        ``RunResult.signals`` (full rate).
    entry : dict
        The run's ``summary.json`` entry (name, mode, description, errors).
    names : tuple of str
        Labels of the reference and position variables.
    path : pathlib.Path
    """
    plt = pyplot()
    t, e = signals["time"], tracking_error(signals)
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True, layout="constrained")
    top.plot(t, e, color="black", linewidth=0.7)
    top.axhline(0.0, color="0.6", linewidth=0.5)
    top.set_ylabel("tracking error e = q_ref - q [rad]")
    rms = entry.get("rms_error")
    top.set_title("(a) tracking error" + (f", RMS {rms:.3g} rad" if rms is not None else ""), fontsize=10)
    top.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
    top.grid(True, linewidth=0.3)
    bottom.plot(t, signals["reference"], color="0.55", linestyle=":", linewidth=1.4, label=f"reference {names[0]}")
    bottom.plot(t, signals["position"], color="black", linewidth=0.7, label=f"position {names[1]}")
    bottom.set_xlabel("time t [s]")
    bottom.set_ylabel("joint position [rad]")
    bottom.set_title("(b) joint position and reference", fontsize=10)
    bottom.legend(loc="upper right", fontsize=8)
    bottom.grid(True, linewidth=0.3)
    figure.suptitle(_title(entry), fontsize=11)
    save_figure(figure, path, dpi=110)
    plt.close(figure)


def plot_comparison(signal_sets, entries, path):
    """Errors of every run on one axis (top) and their RMS values (bottom, log scale)."""
    plt = pyplot()
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(9, 7), layout="constrained",
                                         gridspec_kw={"height_ratios": [3, 2]})
    for entry in entries:
        signals = signal_sets.get(entry["name"])
        if not signals or signals["time"].size == 0:
            continue
        top.plot(signals["time"], tracking_error(signals), linewidth=0.6, label=entry["name"])
    top.set_xlabel("time t [s]")
    top.set_ylabel("tracking error e = q_ref - q [rad]")
    top.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
    top.legend(loc="upper right", fontsize=8)
    top.grid(True, linewidth=0.3)
    measured = [e for e in entries if e.get("rms_error")]
    bars = bottom.bar([e["name"] for e in measured], [e["rms_error"] for e in measured], color="0.45")
    for bar, entry in zip(bars, measured):
        ratio = entry.get("improvement_over_baseline")
        if ratio is not None:
            bottom.annotate(f"x{ratio:.1f}", (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                            ha="center", va="bottom", fontsize=8)
    bottom.set_yscale("log")
    bottom.set_ylabel("RMS tracking error [rad]")
    bottom.set_title("RMS error per run (label: RMS(baseline) / RMS(run))", fontsize=10)
    bottom.grid(True, axis="y", linewidth=0.3)
    save_figure(figure, path, dpi=110)
    plt.close(figure)


def write_figures(system, summary, results, out_dir):
    """Write ``<run>.png`` for every run with data and ``comparison.png``; return their paths."""
    metrics = system.scenario.metrics
    names = (str(metrics.reference), str(metrics.position))
    paths = []
    signal_sets = {name: result.signals for name, result in results.items() if result.steps_done > 0}
    for entry in summary["runs"]:
        signals = signal_sets.get(entry["name"])
        if signals is None:
            continue
        path = out_dir / f"{entry['name']}.png"
        plot_run(signals, entry, names, path)
        paths.append(path)
    if len(signal_sets) > 1:
        path = out_dir / "comparison.png"
        plot_comparison(signal_sets, summary["runs"], path)
        paths.append(path)
    return paths
