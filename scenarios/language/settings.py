"""``--set COMPONENT.VARIABLE=VALUE``: a parameter value given on the command line.

:func:`parse_settings` reads the texts into ``{component: {variable: value}}``;
the value is read as a TOML value (``0.5``, ``3``, ``true``, ``"text"``,
``[1.0, 2.0]``), so it has the type it would have in a scenario file and is
checked like one when the scenario is bound to its FMUs (the variable's name
with the closest known one suggested, its FMI type, its declared range). A
``--set`` value wins over the component's ``parameters`` and over every run's
overrides: it is the value of this invocation for every run.
"""
import tomllib

from .errors import ScenarioError, closest

__all__ = ["parse_settings", "apply_settings", "format_value"]

FORM = "COMPONENT.VARIABLE=VALUE, e.g. --set plant.sigma0=500.0"
#: ``[experiment]`` keys that an option of ``servo-cosim run`` overrides (``--set`` sets FMU parameters only).
EXPERIMENT_OPTIONS = {"stop": "--stop-time T", "step": "--step H", "ordering": "--ordering NAME",
                      "clock": "--clock NAME"}


def _value(text, key, path):
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        raise ScenarioError(path, key, f"cannot read {text!r} as a value: write a number (0.5, 3), true or "
                                       f"false, a quoted string or an array [1.0, 2.0]") from None


def parse_settings(texts, scenario):
    """Check ``--set`` texts against the scenario's component names; ``{component: {variable: value}}``.

    Parameters
    ----------
    texts : list of str
        ``"COMPONENT.VARIABLE=VALUE"`` each; a later one for the same
        variable replaces an earlier one.
    scenario : servo_cosim.scenarios.language.scenario.Scenario

    Raises
    ------
    ScenarioError
        Not of the form, an unknown component (the closest named), a value
        that is not a TOML value. The variable and the value's type and
        range are checked by :func:`servo_cosim.scenarios.language.bind.bind`.
    """
    settings = {}
    for text in texts or ():
        name, equals, value = text.partition("=")
        component, dot, variable = name.strip().partition(".")
        key = f"--set {name.strip()}"
        if not equals or not dot or not component or not variable or not value.strip():
            raise ScenarioError(scenario.path, "--set", f"expected {FORM}; got {text!r}")
        if component == "experiment" and component not in scenario.components:
            raise ScenarioError(scenario.path, key, _experiment_hint(variable.strip()))
        if component not in scenario.components:
            raise ScenarioError(scenario.path, key, f"no component '{component}'"
                                                    f"{closest(component, scenario.components)}; components: "
                                                    f"{', '.join(scenario.components)}")
        settings.setdefault(component, {})[variable.strip()] = _value(value.strip(), key, scenario.path)
    return settings


def _experiment_hint(key):
    """Why ``--set experiment.KEY`` is refused, and what sets the key instead."""
    where = (f"give `{EXPERIMENT_OPTIONS[key]}` (an option of servo-cosim run)" if key in EXPERIMENT_OPTIONS
             else "edit the [experiment] table of the scenario file")
    return f"--set sets FMU parameters, and the experiment is no component: to change experiment.{key}, {where}"


def apply_settings(scenario, texts):
    """The scenario with the ``--set`` texts as its :attr:`settings` (checked by :func:`parse_settings`)."""
    parsed = parse_settings(texts, scenario)
    for component, values in parsed.items():
        scenario.settings.setdefault(component, {}).update(values)
    return scenario


def format_value(value):
    """A value as ``--set`` reads it back (TOML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    return repr(value)
