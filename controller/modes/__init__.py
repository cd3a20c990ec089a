"""The controller modes, one entry each (docs/method.md#controller-modes).

:data:`MODES` maps the FMU parameter ``mode`` to its :class:`ControllerMode`:
its names, the friction parameters it reads and its step logic (a
:class:`Compensation` subclass). The controller's dispatch, the ``mode``
parameter's description and accepted values, the warnings about ignored
parameters, the docs' mode table and the tests all read this table. A new
mode is one module with its ``ControllerMode`` and one line below.

Standard library only: this package runs inside the controller FMU.
"""
from . import fuzzy_observer, lugre_observer, pd_only, static_feedforward
from .registry import Compensation, ControllerMode

__all__ = ["MODES", "DEFAULT_MODE", "ControllerMode", "Compensation"]

#: FMU ``mode`` number -> its entry, in number order.
MODES = {mode.number: mode for mode in (
    pd_only.MODE,
    fuzzy_observer.FUZZY_MODEL_MODE,
    fuzzy_observer.FUZZY_OBSERVER_MODE,
    static_feedforward.MODE,
    lugre_observer.MODE,
)}

#: The mode a controller runs unless told otherwise: the paper's observer-compensator.
DEFAULT_MODE = fuzzy_observer.FUZZY_OBSERVER_MODE.number
