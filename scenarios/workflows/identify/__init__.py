"""The identification of the friction model on a plant FMU (``docs/method.md#identification``).

:mod:`~servo_cosim.scenarios.workflows.identify.settings` (how the experiments are run),
:mod:`~servo_cosim.scenarios.workflows.identify.rig` (the co-simulations),
:mod:`~servo_cosim.scenarios.workflows.identify.fits` (the curve fits),
:mod:`~servo_cosim.scenarios.workflows.identify.procedure` (the three experiments in
order, and the parameter file they give) and
:mod:`~servo_cosim.scenarios.workflows.identify.plots` (the figures). The command is
:mod:`servo_cosim.scenarios.cli.identify`.
"""
