"""Compare a native (C) core with its Python core: parameters, inputs, outputs and states bit for bit.

The native state is the Python ``get_state()`` dict flattened to doubles in its order
without the ``state_of`` entry (that names the model): the identity's numbers (the layout
version, the controller's mode), then every field, ``True``/``False`` as 1.0/0.0.
:func:`unflatten` is the inverse, for feeding a native state to the Python core.
"""
import struct

from servo_cosim import build_fmus


def bits(values):
    """The doubles as their bit patterns: equal exactly when the numbers are the same bit for bit."""
    return tuple(struct.pack("<d", float(x)).hex() for x in values)


def set_parameters(core, model, parameters):
    """Write a Python parameters dataclass into the native core's variables, by FMI name."""
    for spec in build_fmus.variables_of(model):
        if spec.causality != "parameter":
            continue
        value = getattr(parameters, spec.attribute)
        core[spec.name] = value[spec.index] if spec.index is not None else value


def flatten(state):
    """A Python core's ``get_state()`` dict as the native core's doubles."""
    return tuple(float(value) for key, value in state.items() if key != "state_of")


def _number(x):
    """An identity number as a state carries it: an int when integral (as Python saved it)."""
    return int(x) if x == int(x) and abs(x) < 2.0 ** 53 else x


def unflatten(values, layout):
    """Native doubles as the dict a Python core's ``set_state`` takes (``layout``: its StateLayout).

    Values beyond the layout's are not representable; fewer values leave the last entries out.
    """
    values = list(values)
    state = {"state_of": layout.identity["state_of"]}
    keys = [key for key in layout.identity if key != "state_of"]
    fields = list(layout.fields)
    for key, x in zip(keys + [field.name for field in fields], values):
        state[key] = x
    for key in keys:
        if key in state and state[key] == state[key] and abs(state[key]) != float("inf"):
            state[key] = _number(state[key])
    for field in fields:
        if field.kind is bool and field.name in state and state[field.name] in (0.0, 1.0):
            state[field.name] = bool(state[field.name])
    return state
