"""The figure of ``servo-cosim compare``: one run of two result folders overlaid, variable by variable."""
from servo_cosim.scenarios.output.figures import pyplot, save_figure

__all__ = ["write_compare_figure"]


def write_compare_figure(comparison, run, path):
    """Draw every variable both folders record for ``run``: A and B overlaid (left), B - A (right).

    Parameters
    ----------
    comparison : servo_cosim.scenarios.workflows.compare.FolderComparison
    run : str
        A run compared value by value (in ``comparison.runs``).
    path : str or pathlib.Path

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    columns_a, data_a = comparison.a.read(run)
    columns_b, data_b = comparison.b.read(run)
    names = [c for c in columns_a[1:] if c in columns_b]
    largest = {d.variable: d for d in comparison.differences if d.run == run and not d.note}
    plt = pyplot()
    figure, axes = plt.subplots(max(1, len(names)), 2, figsize=(12, 2.2 * max(1, len(names)) + 0.8),
                                squeeze=False, sharex=True, layout="constrained")
    time = data_a[:, 0]
    for (axis, difference), name in zip(axes, names):
        a, b = data_a[:, columns_a.index(name)], data_b[:, columns_b.index(name)]
        unit = largest[name].unit or "1"  # "1": a dimensionless or undeclared unit
        axis.plot(time, a, color="black", linewidth=0.8, label=f"A {comparison.a.path}")
        axis.plot(time, b, color="tab:red", linewidth=0.8, linestyle="--", label=f"B {comparison.b.path}")
        axis.set_ylabel(f"{name} [{unit}]", fontsize=8)
        axis.legend(loc="upper right", fontsize=7)
        difference.plot(time, b - a, color="tab:red", linewidth=0.8)
        verdict = "equal" if largest[name].equal else "differs"
        difference.set_title(f"B - A: largest {largest[name].largest:.3e}, {verdict}", fontsize=8)
        difference.set_ylabel(f"[{unit}]", fontsize=8)
        for each in (axis, difference):
            each.grid(True, linewidth=0.3)
            each.tick_params(labelsize=7)
    axes[-1, 0].set_xlabel("time t [s]")
    axes[-1, 1].set_xlabel("time t [s]")
    figure.suptitle(f"compare {comparison.a.scenario}, run {run} (rtol {comparison.rtol:g}, atol {comparison.atol:g})",
                    fontsize=11)
    save_figure(figure, path, dpi=100)
    plt.close(figure)
    return path
