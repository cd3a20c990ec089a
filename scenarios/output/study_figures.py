"""The figures of ``servo-cosim sweep``, chosen by the study's shape.

* the named conditions of a study: a bar per condition and run (the median
  over the samples), ``ratio_conditions.png``;
* one axis: the ratio RMS(baseline) / RMS(run) of every run against the
  axis value, a line through the median of the samples with a band from
  their minimum to their maximum (no band without samples): ``ratio_<axis>.png``;
* two axes: a heatmap of the ratio per run (the median over the samples),
  ``heatmap_<run>.png``;
* samples (any number of axes): a box plot of the ratio per run over every
  case, ``ratio_box.png``;
* more than two axes: the box plot only (a table is in ``cases.csv``).

A case whose run did not finish has no ratio and is left out of the figure
(``cases.csv`` lists it with its status).
"""
import math

import numpy as np

from servo_cosim.scenarios.output.figures import pyplot, save_figure

__all__ = ["write_study_figures"]


def _ratios(rows, run):
    return [row for row in rows if row["run"] == run and row.get("improvement_over_baseline") is not None]


def _safe(name):
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in str(name))


def write_study_figures(prepared, rows, out_dir):
    """Write the figures into ``out_dir``; returns their paths."""
    plt = pyplot()
    axes, written = prepared.study.axes, []
    runs = [run for run in prepared.runs if run != prepared.scenario.metrics.baseline] or prepared.runs
    baseline = prepared.scenario.metrics.baseline or "baseline"
    label = f"RMS({baseline}) / RMS(run)"
    if len(axes) == 1 and axes[0].conditions is not None:
        written.append(_conditions_figure(plt, prepared, rows, runs, label, out_dir))
    elif len(axes) == 1:
        axis = axes[0]
        figure, ax = plt.subplots(figsize=(7, 4.5))
        for run in runs:
            xs, mid, low, high = [], [], [], []
            for value in axis.values:
                ratios = [row["improvement_over_baseline"] for row in _ratios(rows, run) if row[axis.name] == value]
                if ratios and not isinstance(value, str):
                    xs.append(value)
                    mid.append(float(np.median(ratios)))
                    low.append(min(ratios))
                    high.append(max(ratios))
            if xs:
                line, = ax.plot(xs, mid, marker="o", label=run)
                if prepared.study.sample_count > 1:
                    ax.fill_between(xs, low, high, alpha=0.2, color=line.get_color())
        ax.set_xlabel(axis.name + (" (x base value)" if axis.relative else ""))
        ax.set_ylabel(label)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        ax.set_title(f"{prepared.study.name}: {axis.name}"
                     + (" (median, band min-max of the samples)" if prepared.study.sample_count > 1 else ""))
        path = out_dir / f"ratio_{_safe(axis.name)}.png"
        save_figure(figure, path, dpi=110, bbox_inches="tight")
        plt.close(figure)
        written.append(path)
    elif len(axes) == 2:
        first, second = axes
        for run in runs:
            grid = np.full((len(second.values), len(first.values)), np.nan)
            for i, x in enumerate(first.values):
                for j, y in enumerate(second.values):
                    ratios = [row["improvement_over_baseline"] for row in _ratios(rows, run)
                              if row[first.name] == x and row[second.name] == y]
                    if ratios:
                        grid[j, i] = float(np.median(ratios))
            figure, ax = plt.subplots(figsize=(6.5, 5))
            image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(first.values)), [f"{v:g}" if not isinstance(v, str) else v for v in first.values])
            ax.set_yticks(range(len(second.values)), [f"{v:g}" if not isinstance(v, str) else v for v in second.values])
            for (j, i), value in np.ndenumerate(grid):
                if math.isfinite(value):
                    ax.text(i, j, f"{value:.3g}", ha="center", va="center", color="w", fontsize=8)
            ax.set_xlabel(first.name)
            ax.set_ylabel(second.name)
            figure.colorbar(image, ax=ax, label=label)
            ax.set_title(f"{prepared.study.name}: {run}")
            path = out_dir / f"heatmap_{_safe(run)}.png"
            save_figure(figure, path, dpi=110, bbox_inches="tight")
            plt.close(figure)
            written.append(path)
    if prepared.study.sample_count > 1 or len(axes) > 2:
        data = [[row["improvement_over_baseline"] for row in _ratios(rows, run)] for run in runs]
        if any(data):
            figure, ax = plt.subplots(figsize=(7, 4.5))
            ax.boxplot([d or [math.nan] for d in data])
            # the run names as tick labels: boxplot's own keyword is labels= up to matplotlib 3.8
            # and tick_labels= from 3.9 on (labels= is gone in 3.11); set_xticks takes them in both
            ax.set_xticks(range(1, len(runs) + 1), runs)
            ax.set_yscale("log")
            ax.set_ylabel(label)
            ax.grid(True, which="both", alpha=0.3)
            ax.set_title(f"{prepared.study.name}: {prepared.count} cases")
            path = out_dir / "ratio_box.png"
            save_figure(figure, path, dpi=110, bbox_inches="tight")
            plt.close(figure)
            written.append(path)
    return written


def _conditions_figure(plt, prepared, rows, runs, label, out_dir):
    names = prepared.study.axes[0].values
    figure, ax = plt.subplots(figsize=(8, 0.35 * len(names) * len(runs) + 1.5))
    height = 0.8 / len(runs)
    for k, run in enumerate(runs):
        values = []
        for name in names:
            ratios = [row["improvement_over_baseline"] for row in _ratios(rows, run) if row["condition"] == name]
            values.append(float(np.median(ratios)) if ratios else math.nan)
        positions = np.arange(len(names)) + (k - (len(runs) - 1) / 2) * height
        ax.barh(positions, values, height=height, label=run)
    ax.set_yticks(range(len(names)), names)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.axvline(1.0, color="k", linewidth=0.8)
    ax.set_xlabel(label)
    ax.grid(True, axis="x", which="both", alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title(f"{prepared.study.name}: {len(names)} conditions")
    path = out_dir / "ratio_conditions.png"
    save_figure(figure, path, dpi=110, bbox_inches="tight")
    plt.close(figure)
    return path
