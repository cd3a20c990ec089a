"""The one place that sets up matplotlib: files only (the Agg backend), written whole.

Import pyplot through :func:`pyplot`; it chooses the backend the first time,
so that importing a module that draws costs nothing until it draws.
"""
from pathlib import Path

from servo_cosim.scenarios.output.results import atomic_write

__all__ = ["pyplot", "save_figure"]


def pyplot():
    """``matplotlib.pyplot``, with the Agg backend (no display needed)."""
    import matplotlib  # here, not at the top: the command line starts without it
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save_figure(figure, path, **options):
    """``figure.savefig`` through :func:`~servo_cosim.scenarios.output.results.atomic_write`; the format follows the suffix.

    Parameters
    ----------
    figure : matplotlib.figure.Figure
    path : str or pathlib.Path
        ``.png`` (or any format matplotlib knows by its suffix).
    **options
        Passed to ``savefig`` (``dpi`` ...).
    """
    path = Path(path)
    with atomic_write(path, binary=True) as handle:
        figure.savefig(handle, format=path.suffix.lstrip(".") or "png", **options)
