"""The design of the observer gains by local stability (``docs/method.md#stability``).

:mod:`~scenarios.workflows.design.model` (settings, the model from a
parameter file), :mod:`~scenarios.workflows.design.stability` (error poles,
the boundary, a schedule checked), :mod:`~scenarios.workflows.design.choose`
(the gain chooser), :mod:`~scenarios.workflows.design.plots` (the figures)
and :mod:`~scenarios.workflows.design.paper` (the paper experiment with a
schedule). The command is :mod:`scenarios.cli.design`.
"""
