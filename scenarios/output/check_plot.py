"""The figure of a failed ``servo-cosim check``: each failing variable against its reference band."""
import numpy as np

from servo_cosim.scenarios.output.figures import pyplot, save_figure
from servo_cosim.scenarios.output.results import read_csv

__all__ = ["write_check_figure"]


def write_check_figure(trajectory, comparison, path):
    """Draw the run and the band ``reference +- (atol + rtol |reference|)`` of every failing variable.

    Parameters
    ----------
    trajectory : servo_cosim.scenarios.workflows.check.Trajectory
    comparison : servo_cosim.scenarios.workflows.check.Comparison
    path : str or pathlib.Path

    Returns
    -------
    pathlib.Path
        ``path``; a ValueError when no failing variable can be drawn.
    """
    columns, data = read_csv(comparison.reference)
    failing = [m for m in comparison.mismatches if m.variable in columns and m.variable in trajectory.columns
               and not m.note]
    if not failing:
        raise ValueError("no variable with values outside its band to draw")
    plt = pyplot()
    figure, axes = plt.subplots(len(failing), 2, figsize=(12, 2.8 * len(failing)), squeeze=False,
                                layout="constrained")
    rows = min(len(data), len(trajectory.data))
    time = data[:rows, 0]
    for (axis, near), mismatch in zip(axes, failing):
        unit = trajectory.units.get(mismatch.variable) or "1"  # "1": a dimensionless or undeclared unit
        expected = data[:rows, columns.index(mismatch.variable)]
        actual = trajectory[mismatch.variable][:rows]
        band = mismatch.atol + mismatch.rtol * np.abs(expected)
        axis.fill_between(time, expected - band, expected + band, color="tab:green", alpha=0.3,
                          label=f"reference +- (atol {mismatch.atol:g} + rtol {mismatch.rtol:g} |ref|)")
        axis.plot(time, expected, color="tab:green", lw=0.8)
        axis.plot(time, actual, color="tab:red", lw=0.8, label="this run")
        axis.set_ylabel(f"{mismatch.variable} [{unit}]")
        # the deviation against the band: visible however small both are against the values
        near.fill_between(time, -band, band, color="tab:green", alpha=0.3, label="band")
        near.plot(time, actual - expected, color="tab:red", lw=0.8, label="run - reference")
        near.set_ylabel(f"deviation of {mismatch.variable} [{unit}]")
        for each in (axis, near):
            each.axvline(mismatch.first_time, color="k", ls=":", lw=0.8,
                         label=f"first outside, t = {mismatch.first_time:.4g} s")
            each.legend(loc="best", fontsize=7)
            each.grid(True, linewidth=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    figure.suptitle(f"check {trajectory.scenario.name}, run {trajectory.run}: against {comparison.reference.name}")
    save_figure(figure, path, dpi=110)
    plt.close(figure)
    return path
