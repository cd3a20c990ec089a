"""A core's saved state as named fields in a versioned, flat layout.

A core (the joint, the controller) saves its state as a flat tuple of numbers and
flags, which the FMU serializes as JSON (``fmu_src/core_slave.py``). A
:class:`StateLayout` names every entry once: :meth:`StateLayout.pack` writes the
fields in their order behind the layout's version, and :meth:`StateLayout.unpack`
reads them back by name, refusing (ValueError naming the field) a state of another
version, of another length or with a value of the wrong kind. Get, set and the
serialized form therefore follow one list of fields.

Standard library only: this module runs inside the FMUs.
"""
import math

__all__ = ["Field", "StateLayout"]

_KIND_WORDS = {float: "a finite number", int: "an integer", bool: "true or false", None: "a finite number"}


class Field:
    """One named field of a saved state.

    Parameters
    ----------
    name : str
        Field name.
    kind : type or None
        ``float`` (a finite number; an int is accepted and read back as a float),
        ``int``, ``bool``, or None (a finite int or float, read back as it is: for a
        part whose owner checks its entries itself).
    size : int, optional
        Number of entries of a list field; None for a single value.
    """

    __slots__ = ("name", "kind", "size")

    def __init__(self, name, kind=float, size=None):
        if kind not in _KIND_WORDS:
            raise TypeError(f"state field {name}: kind {kind!r} is not float, int, bool or None")
        self.name, self.kind, self.size = name, kind, size

    def __repr__(self):
        return f"Field({self.name!r}, {getattr(self.kind, '__name__', None)}" + (f", {self.size})" if self.size is not None else ")")

    def problem(self, value):
        """Why one entry ``value`` cannot be a value of this field, or None."""
        if self.kind is bool:
            ok = isinstance(value, bool)
        elif self.kind is int:
            ok = isinstance(value, int) and not isinstance(value, bool)
        else:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        return None if ok else f"{value!r} is not {_KIND_WORDS[self.kind]}"


class StateLayout:
    """The versioned flat layout of a core's saved state.

    Parameters
    ----------
    owner : str
        What the state belongs to, for error messages (``"FrictionJoint"``).
    version : int
        Layout version, the first entry of every packed state; raise it when the
        fields change.
    fields : sequence of Field
        The fields, in their order in the packed state.
    """

    def __init__(self, owner, version, fields):
        self.owner, self.version, self.fields = owner, int(version), tuple(fields)
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names):
            raise ValueError(f"{owner} state layout names a field twice: {names}")
        self.length = 1 + sum(1 if f.size is None else f.size for f in self.fields)

    def names(self):
        """The field names, in order."""
        return tuple(f.name for f in self.fields)

    def pack(self, values):
        """The flat state: the version, then every field of ``values`` (a mapping by name) in order.

        Raises
        ------
        ValueError
            When a list field has another number of entries than the layout says.
        """
        state = [self.version]
        for f in self.fields:
            value = values[f.name]
            if f.size is None:
                state.append(value)
            else:
                if len(value) != f.size:
                    raise ValueError(f"{self.owner} state field {f.name} has {len(value)} entries, "
                                     f"the layout {f.size}")
                state.extend(value)
        return tuple(state)

    def unpack(self, state, expect=None):
        """The fields of a flat state by name, each converted to its kind (lists for list fields).

        Parameters
        ----------
        state : sequence
            A state :meth:`pack` made (possibly through JSON).
        expect : mapping, optional
            Values some fields must have (``{"friction_model": 3}``), checked before
            the length, so that a state of another configuration is named as such.

        Raises
        ------
        ValueError
            One line naming the problem: another version, an unexpected value, another
            length, or an entry of the wrong kind.
        """
        state = tuple(state)
        if not state or state[0] != self.version or isinstance(state[0], bool):
            found = f"first entry {state[0]!r}" if state else "empty"
            raise ValueError(f"not a {self.owner} state of layout version {self.version} ({found})")
        values, position = {}, 1
        for f in self.fields:
            count = 1 if f.size is None else f.size
            entries = state[position:position + count]
            position += count
            if len(entries) < count:
                break
            for i, entry in enumerate(entries):
                problem = f.problem(entry)
                if problem:
                    where = f.name if f.size is None else f"{f.name}[{i + 1}]"
                    raise ValueError(f"{self.owner} state field {where} = {problem}")
            kind = f.kind or (lambda x: x)
            values[f.name] = kind(entries[0]) if f.size is None else [kind(x) for x in entries]
            if expect and f.name in expect and values[f.name] != expect[f.name]:
                raise ValueError(f"a {self.owner} state with {f.name} = {values[f.name]!r} given to one "
                                 f"with {f.name} = {expect[f.name]!r}")
        if len(state) != self.length:
            raise ValueError(f"a {self.owner} state of layout version {self.version} has {self.length} entries "
                             f"({', '.join(self.names())}), this one {len(state)}")
        return values
