"""The identification of the friction model on a plant FMU (``docs/method.md#identification``).

:mod:`~scenarios.workflows.identify.settings` (how the experiments are run),
:mod:`~scenarios.workflows.identify.rig` (the co-simulations),
:mod:`~scenarios.workflows.identify.fits` (the curve fits),
:mod:`~scenarios.workflows.identify.procedure` (the three experiments in
order, and the parameter file they give) and
:mod:`~scenarios.workflows.identify.plots` (the figures). The command is
:mod:`scenarios.cli.identify`.
"""
