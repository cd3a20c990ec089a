"""The design of the observer gains by local stability (``docs/method.md#stability``).

:mod:`~servo_cosim.scenarios.workflows.design.model` (settings, the model from a
parameter file), :mod:`~servo_cosim.scenarios.workflows.design.stability` (error poles,
the boundary, a schedule checked), :mod:`~servo_cosim.scenarios.workflows.design.choose`
(the gain chooser), :mod:`~servo_cosim.scenarios.workflows.design.plots` (the figures)
and :mod:`~servo_cosim.scenarios.workflows.design.paper` (the paper experiment with a
schedule). The command is :mod:`servo_cosim.scenarios.cli.design`.
"""
