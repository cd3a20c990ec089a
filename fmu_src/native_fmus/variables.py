"""The C declarations of a native FMU's variables, generated from the core declarations.

:func:`variables_header` turns the variable list of a pythonfmu slave
(``core_slave.variable_specs``: inputs, outputs, parameters in value-reference order)
and its start values into a C header. For the model ``FrictionJoint`` it declares

* ``FrictionJointParameters``, ``FrictionJointInputs``, ``FrictionJointOutputs``: one
  member per declared field or port, named as in Python (a trailing underscore
  dropped: ``lambda_`` is ``lambda``), ``double`` for Real, ``int`` for Integer, list
  parameters as arrays of their declared size;
* ``FrictionJointVariables``: the three of them as ``parameters``, ``inputs``, ``outputs``;
* ``FrictionJoint_START``: a ``FrictionJointVariables`` holding every start value
  (the parameter set baked in, the inputs' declared starts, the outputs as a fresh core
  computes them);
* ``FrictionJoint_VARIABLES``: one ``VariableInfo`` per FMI variable, in
  value-reference order, with its name, type, causality and offset in the struct.

Start values are written as ``repr`` of the Python float, which a C compiler reads
back to the same double.
"""
from pathlib import Path

__all__ = ["variables_header", "c_name"]

_C_TYPES = {"Real": "double", "Integer": "int"}
_CAUSALITY = {"parameter": "CAUSALITY_PARAMETER", "input": "CAUSALITY_INPUT", "output": "CAUSALITY_OUTPUT"}
_STRUCT = {"parameter": "parameters", "input": "inputs", "output": "outputs"}

# The VariableInfo type, shared with the FMI layer (common/fmi2_native.c), which includes the file itself.
VARIABLE_INFO = (Path(__file__).resolve().parent / "common" / "variable_info.h").read_text(encoding="utf-8")


def c_name(attribute):
    """The C member name of a Python field or port (``lambda_`` -> ``lambda``)."""
    return attribute[:-1] if attribute.endswith("_") else attribute


def _literal(value, type_name):
    if type_name == "Integer":
        return str(int(value))
    text = repr(float(value))
    if text in ("inf", "-inf", "nan"):
        raise ValueError(f"start value {text} has no C literal")
    return text if any(c in text for c in ".e") else text + ".0"


def variables_header(model, specs, starts):
    """The C header of model ``model``'s variables.

    Parameters
    ----------
    model : str
        Model identifier, e.g. ``"FrictionJoint"`` (a C identifier).
    specs : list of core_slave.VariableSpec
        The FMU's variables in value-reference order.
    starts : dict
        ``{FMI name: start value}`` for every variable in ``specs``.

    Returns
    -------
    str
        The header's text.
    """
    members = {"parameter": [], "input": [], "output": []}
    sizes = {}
    for spec in specs:
        key = (spec.causality, spec.attribute)
        if spec.index is None:
            members[spec.causality].append((c_name(spec.attribute), spec, None))
        elif key not in sizes:
            sizes[key] = sum(1 for s in specs if (s.causality, s.attribute) == key)
            members[spec.causality].append((c_name(spec.attribute), spec, sizes[key]))
    guard = f"SERVO_COSIM_{model.upper()}_VARIABLES_H"
    lines = [f"/* {model}'s variables, generated from the declarations of its pythonfmu slave: do not edit. */",
             f"#ifndef {guard}", f"#define {guard}", "", "#include <stddef.h>", "", VARIABLE_INFO]
    for causality, suffix in (("parameter", "Parameters"), ("input", "Inputs"), ("output", "Outputs")):
        lines.append("typedef struct {")
        for name, spec, size in members[causality]:
            unit = f" [{spec.unit}]" if spec.unit else ""
            description = spec.description if size is None else spec.description.rsplit(" (element", 1)[0]
            array = f"[{size}]" if size else ""
            lines.append(f"    {_C_TYPES[spec.type_name]} {name}{array}; /* {description}{unit} */".replace("*/ */", "*/"))
        if not members[causality]:
            lines.append("    char none; /* no variables of this causality */")
        lines.append(f"}} {model}{suffix};")
        lines.append("")
    lines += ["typedef struct {", f"    {model}Parameters parameters;", f"    {model}Inputs inputs;",
              f"    {model}Outputs outputs;", f"}} {model}Variables;", ""]

    def initializer(causality):
        parts = []
        for name, spec, size in members[causality]:
            if size is None:
                parts.append(f".{name} = {_literal(starts[spec.name], spec.type_name)}")
            else:
                values = [_literal(starts[s.name], s.type_name) for s in specs
                          if (s.causality, s.attribute) == (causality, spec.attribute)]
                parts.append(f".{name} = {{{', '.join(values)}}}")
        return "{" + ", ".join(parts) + "}" if parts else "{0}"

    lines.append(f"/* The start values: what the FMU runs with when the host sets nothing. */")
    lines.append(f"static const {model}Variables {model}_START = {{")
    lines += [f"    .{_STRUCT[c]} = {initializer(c)}," for c in ("parameter", "input", "output")]
    lines += ["};", ""]
    lines.append(f"#define {model.upper()}_N_VARIABLES {len(specs)}")
    lines.append(f"/* Value reference = position. */")
    lines.append(f"static const VariableInfo {model}_VARIABLES[{len(specs)}] = {{")
    for spec in specs:
        member = f"{_STRUCT[spec.causality]}.{c_name(spec.attribute)}"
        if spec.index is not None:
            member += f"[{spec.index}]"
        kind = "TYPE_REAL" if spec.type_name == "Real" else "TYPE_INTEGER"
        lines.append(f'    {{"{spec.name}", {kind}, {_CAUSALITY[spec.causality]}, offsetof({model}Variables, {member})}},')
    lines += ["};", "", f"#endif /* {guard} */", ""]
    return "\n".join(lines)
