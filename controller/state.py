"""A core's saved state by name: one list of fields that saving, restoring and checking share.

A core declares its state as :class:`StateField` entries (the name in the
saved state, the attribute that holds the value, its kind). A
:class:`StateLayout` is that list with the state's identity (whose state it
is, the layout version and whatever else must match, such as a controller's
mode): :meth:`StateLayout.save` turns the values, in field order, into a
JSON-serializable ``dict`` of named values; :meth:`StateLayout.restore`
checks a ``dict`` against the same fields (the identity, every name present,
none foreign, each value of its kind) and gives the values back in field
order. There is no offset to keep in step with the fields: a field added to
a declaration is saved, checked and restored by its name.

Standard library only: this module runs inside the controller and trajectory FMUs.
"""
from collections import namedtuple

__all__ = ["StateField", "StateLayout"]


class StateField(namedtuple("StateField", "name attribute kind")):
    """One named value of a saved state.

    Attributes
    ----------
    name : str
        Key in the saved state.
    attribute : str
        Attribute of the core that holds the value (default: ``name``).
    kind : type
        ``float`` (a real number; an int is read as a float) or ``bool``.
    """

    __slots__ = ()

    def __new__(cls, name, attribute=None, kind=float):
        return super().__new__(cls, name, attribute or name, kind)


def _of_kind(value, kind):
    if kind is bool:
        return isinstance(value, bool)
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class StateLayout:
    """The named fields of one saved state, with its identity.

    Parameters
    ----------
    identity : dict
        Entries a restored state must carry with exactly these values, e.g.
        ``{"state_of": "ReferenceTrajectory", "version": 2}``; saved first.
    fields : sequence of StateField
        The values, in the order :meth:`save` takes and :meth:`restore` gives
        them; names unique and distinct from the identity's keys.
    """

    def __init__(self, identity, fields):
        self.identity = dict(identity)
        self.fields = tuple(fields)
        names = [field.name for field in self.fields]
        repeated = sorted({name for name in names if names.count(name) > 1} | (set(names) & set(self.identity)))
        if repeated:
            raise ValueError(f"state fields named twice: {repeated}")

    @property
    def names(self):
        """The field names in order (the identity's keys not included)."""
        return [field.name for field in self.fields]

    def save(self, values):
        """The saved state: the identity, then each field's name with its value from ``values`` (in field order)."""
        values = tuple(values)
        if len(values) != len(self.fields):
            raise ValueError(f"{len(values)} values for the {len(self.fields)} state fields {self.names}")
        state = dict(self.identity)
        for field, value in zip(self.fields, values):
            state[field.name] = bool(value) if field.kind is bool else value
        return state

    def problem(self, state):
        """Why ``state`` is not a state of this layout, in one sentence, or None."""
        owner = self.identity.get("state_of", "core")
        if not isinstance(state, dict):
            return f"not a {owner} state (named values expected, got {_short(state)})"
        if any(state.get(key) != value for key, value in self.identity.items()):
            wanted = ", ".join(f"{key} {value!r}" for key, value in self.identity.items())
            found = ", ".join(f"{key} {state.get(key)!r}" for key in self.identity)
            return f"not a state of this {owner} ({wanted}): it has {found}"
        missing = [name for name in self.names if name not in state]
        foreign = sorted(set(state) - set(self.identity) - set(self.names))
        if missing or foreign:
            return (f"a {owner} state with {'the entries ' + ', '.join(missing) if missing else 'no entry'} "
                    f"missing and {'the unknown ' + ', '.join(foreign) if foreign else 'none unknown'}")
        for field in self.fields:
            if not _of_kind(state[field.name], field.kind):
                wanted = "true or false" if field.kind is bool else "a number"
                return f"{owner} state entry {field.name} = {_short(state[field.name])} is not {wanted}"
        return None

    def restore(self, state):
        """The values of ``state`` (a dict from :meth:`save`) in field order, each of its field's kind.

        Raises
        ------
        ValueError
            If ``state`` is not a state of this layout (:meth:`problem` says why).
        """
        problem = self.problem(state)
        if problem:
            raise ValueError(problem)
        return [field.kind(state[field.name]) for field in self.fields]


def _short(value):
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
