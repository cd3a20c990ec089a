"""The study language of ``servo-cosim sweep``: a base scenario, axes and random samples.

A study file (TOML)::

    description = "friction levels and encoder"
    scenario = "paper"                 # a bundled scenario or a path relative to this file
    runs = ["pd_only", "fuzzy_observer"]   # optional: these runs of it (the baseline among them)
    stop = 100.0                       # optional: the stop time [s]
    torque = "controller.tau"          # optional: the torque whose roughness cases.csv reports

    [[axes]]                           # the axes combine as a grid
    name = "friction"
    variables = ["plant.Fc_pos", "plant.Fs_pos", "plant.Fc_neg", "plant.Fs_neg"]
    values = [0.8, 1.0, 1.2]           # or range = { start = 0.8, stop = 1.2, num = 5 }
    relative = true                    # each value times the base value of every variable

    [[conditions]]                     # optional: named one-off conditions, one more axis ("condition")
    name = "sigma0 x0.5"
    scale = { "plant.sigma0" = 0.5 }   # factors of the base values
    values = { "plant.noise_seed" = 2 }   # absolute values; "experiment.step" and
                                          # "experiment.stop" [s] set the case's experiment
    runs = { fuzzy_observer_eso = { "controller.velocity_source" = 3 } }
                                          # values for one run only, over the condition's values

    [samples]                          # optional Monte Carlo: `count` seeded draws per grid point
    count = 20
    seed = 1
    [[samples.variables]]
    variable = "plant.sigma0"
    distribution = "uniform"           # low, high; "normal": mean, std
    low = 0.5
    high = 2.0
    relative = true

A *case* is one grid point (and one sample): ``{component.variable: value}``
in absolute values (and the values of single runs, ``{run: {component.variable: value}}``), resolved by :func:`cases` against the base values of the
bound scenario (relative values need one). Every case runs the chosen runs
of the base scenario, so each ratio is against that case's own baseline.
"""
from dataclasses import dataclass, field
import itertools
from pathlib import Path
import random

from servo_cosim.scenarios import BUNDLED_DIR, bundled_scenarios

from .errors import ScenarioError, closest, kind_of
from .scenario import Checker, find_scenario, read_document

__all__ = ["Axis", "SampledVariable", "Study", "load_study", "case_values", "case_count",
           "MAX_AXIS_VALUES", "MAX_SAMPLES", "MAX_CASES"]

#: The most values an axis (or the conditions) can have.
MAX_AXIS_VALUES = 100_000
#: The most random draws per grid point.
MAX_SAMPLES = 1_000_000
#: The most cases a study can have (grid points times draws).
MAX_CASES = 1_000_000
#: The largest seed of the draws: the largest TOML integer (a signed 64-bit number).
MAX_SEED = 2**63 - 1

TOP_KEYS = {
    "description": "a string",
    "scenario": 'the base scenario: a bundled name or a .toml path relative to the study, e.g. scenario = "paper"',
    "runs": 'the runs of the base scenario to run in each case, e.g. runs = ["pd_only", "fuzzy_observer"]',
    "stop": "the stop time [s] of every case, e.g. stop = 100.0",
    "step": "the communication step [s] of every case, e.g. step = 0.001",
    "torque": 'the torque output whose roughness is reported, e.g. torque = "controller.tau"',
    "axes": "an array of tables [[axes]] with name, variables, values or range, relative",
    "samples": "a table [samples] with count, seed and [[samples.variables]]",
    "conditions": "an array of tables [[conditions]] with name, values and scale: one axis named condition",
}
CONDITION_KEYS = {
    "name": 'the condition\'s name, e.g. name = "sigma0 x0.5"',
    "values": 'absolute values, e.g. values = { "plant.friction_model" = 2 }',
    "scale": 'factors of the base values, e.g. scale = { "plant.sigma0" = 0.5 }',
    "runs": ('values for single runs, over the condition\'s values, '
             'e.g. runs = { fuzzy_observer_eso = { "controller.velocity_source" = 3 } }'),
}
AXIS_KEYS = {
    "name": "a name for the axis, e.g. name = \"friction\"",
    "variables": 'the component.variables it sets together, e.g. variables = ["plant.sigma0"]',
    "values": "the values, e.g. values = [0.5, 1.0, 2.0]",
    "range": "range = { start = 0.5, stop = 2.0, num = 4 } (num values, both ends included)",
    "relative": "true: each value multiplies the base value of every variable (default false)",
}
RANGE_KEYS = {"start": "a number", "stop": "a number", "num": f"a whole number from 2 to {MAX_AXIS_VALUES}"}
SAMPLES_KEYS = {"count": f"the number of draws per grid point, 1 to {MAX_SAMPLES}, e.g. count = 20",
                "seed": f"the seed of the draws, 0 to {MAX_SEED}, e.g. seed = 1",
                "variables": "an array of tables [[samples.variables]]"}
SAMPLED_KEYS = {
    "variable": 'the component.variable, e.g. variable = "plant.sigma0"',
    "distribution": '"uniform" (low, high) or "normal" (mean, std)',
    "low": "a number", "high": "a number", "mean": "a number", "std": "a number >= 0",
    "relative": "true: the drawn value multiplies the base value (default false)",
}
DISTRIBUTIONS = ("uniform", "normal")


@dataclass
class Axis:
    """One axis: its values, applied to every variable of ``variables``."""

    name: str
    variables: list  # "component.variable" strings
    values: list
    relative: bool = False
    #: a condition axis: value (the condition's name) -> ``(absolute values, scale factors, run values)``,
    #: the first two ``{component.variable: number}``, the third ``{run: {component.variable: number}}``;
    #: ``variables`` lists every variable any condition sets
    conditions: dict = None


@dataclass
class SampledVariable:
    """One randomly drawn variable of the Monte Carlo samples."""

    variable: str
    distribution: str
    a: float  # low (uniform) or mean (normal)
    b: float  # high (uniform) or std (normal)
    relative: bool = False


@dataclass
class Study:
    """A study file after the checks that need no FMU."""

    name: str
    path: Path
    description: str
    scenario: Path
    runs: list = None
    stop: float = None
    step: float = None
    torque: str = "controller.tau"
    axes: list = field(default_factory=list)
    samples: list = field(default_factory=list)
    sample_count: int = 0
    seed: int = 0


#: The experiment's settings a case can change, as if they were variables of a component
#: "experiment": the communication step and the stop time [s].
EXPERIMENT_VARIABLES = ("experiment.step", "experiment.stop")


def _variable(check, value, key, scenario_components=None):
    text = check.string(value, key, "component.variable")
    component, dot, variable = text.partition(".")
    if not dot or not component or not variable:
        check.fail(key, f"expected component.variable, e.g. plant.sigma0; got {text!r}")
    if component == "experiment" and text not in EXPERIMENT_VARIABLES:
        check.fail(key, f"a case can set {' or '.join(EXPERIMENT_VARIABLES)} of the experiment; got {text!r}")
    return text


def load_study(source):
    """Read and check a study file; the base scenario's path is resolved (not loaded).

    Raises
    ------
    ScenarioError
        An unreadable file, an unknown key (the closest suggested), a value of
        the wrong type, an axis without values, a bad distribution.
    """
    path = Path(source)
    if not path.is_file():
        bundled = BUNDLED_DIR / "studies" / f"{source}.toml"
        if bundled.is_file():
            path = bundled
        else:
            raise ScenarioError(path, None, "no such study file; give the path of a study .toml file "
                                            "or the name of a bundled study (robustness)")
    check = Checker(path)
    _, document = read_document(path)
    check.table(document, None, TOP_KEYS, required=("scenario",))
    base = check.string(document["scenario"], "scenario", TOP_KEYS["scenario"])
    candidate = path.parent / base
    if candidate.is_file():
        scenario = candidate
    elif base in bundled_scenarios():
        scenario = BUNDLED_DIR / f"{base}.toml"
    else:
        scenario = find_scenario(candidate if base.endswith(".toml") else base)
    study = Study(name=path.stem, path=path, description=check.string(document.get("description", ""),
                                                                      "description", TOP_KEYS["description"]),
                  scenario=scenario)
    if "runs" in document:
        runs = document["runs"]
        if not isinstance(runs, list) or not runs:
            check.fail("runs", f"expected {TOP_KEYS['runs']}; got {kind_of(runs)}")
        study.runs = [check.string(r, f"runs[{i + 1}]", "a run name") for i, r in enumerate(runs)]
    for key in ("stop", "step"):
        if key in document:
            setattr(study, key, check.number(document[key], key, TOP_KEYS[key]))
    if "torque" in document:
        study.torque = _variable(check, document["torque"], "torque")
    places = []  # (variable, where): each place of the study that sets a variable, in the order written
    axes = document.get("axes", [])
    if not isinstance(axes, list):
        check.fail("axes", f"expected {TOP_KEYS['axes']}; got {kind_of(axes)}")
    for i, body in enumerate(axes):
        key = f"axes[{i + 1}]"
        check.table(body, key, AXIS_KEYS, required=("variables",))
        variables = body["variables"]
        if isinstance(variables, str):
            variables = [variables]
        if not isinstance(variables, list) or not variables:
            check.fail(f"{key}.variables", f"expected {AXIS_KEYS['variables']}; got {kind_of(variables)}")
        variables = [_variable(check, v, f"{key}.variables[{j + 1}]") for j, v in enumerate(variables)]
        places.extend((v, f"{key}.variables[{j + 1}]") for j, v in enumerate(variables))
        if ("values" in body) == ("range" in body):
            check.fail(key, "give either values = [...] or range = { start, stop, num }")
        if "values" in body:
            values = body["values"]
            if not isinstance(values, list) or not values:
                check.fail(f"{key}.values", f"expected {AXIS_KEYS['values']}; got {kind_of(values)}")
            if len(values) > MAX_AXIS_VALUES:
                check.fail(f"{key}.values", f"{len(values)} values; an axis has at most {MAX_AXIS_VALUES}")
            for j, value in enumerate(values):
                if isinstance(value, bool) or not isinstance(value, (int, float, str)):
                    check.fail(f"{key}.values[{j + 1}]", f"expected a number; got {kind_of(value)}")
        else:
            spec = check.table(body["range"], f"{key}.range", RANGE_KEYS, required=tuple(RANGE_KEYS))
            start = check.number(spec["start"], f"{key}.range.start", "a number")
            stop = check.number(spec["stop"], f"{key}.range.stop", "a number")
            num = check.integer(spec["num"], f"{key}.range.num", RANGE_KEYS["num"], 2, MAX_AXIS_VALUES)
            values = [start + (stop - start) * j / (num - 1) for j in range(num)]
        relative = body.get("relative", False)
        if not isinstance(relative, bool):
            check.fail(f"{key}.relative", f"expected true or false; got {kind_of(relative)}")
        if relative and any(isinstance(v, str) for v in values):
            check.fail(f"{key}.values", "a relative axis takes numbers only")
        name = check.string(body.get("name", ",".join(variables)), f"{key}.name", AXIS_KEYS["name"])
        study.axes.append(Axis(name, variables, list(values), relative))
    if "conditions" in document:
        conditions, where = _conditions(check, document["conditions"])
        study.axes.insert(0, conditions)
        places[:0] = where.items()
    names = [axis.name for axis in study.axes]
    if len(set(names)) != len(names):
        check.fail("axes", "two axes have the same name; give each its own name")
    if "samples" in document:
        samples = check.table(document["samples"], "samples", SAMPLES_KEYS, required=("count", "variables"))
        study.sample_count = check.integer(samples["count"], "samples.count", SAMPLES_KEYS["count"], 1, MAX_SAMPLES)
        study.seed = check.integer(samples.get("seed", 0), "samples.seed", SAMPLES_KEYS["seed"], 0, MAX_SEED)
        entries = samples["variables"]
        if not isinstance(entries, list) or not entries:
            check.fail("samples.variables", f"expected {SAMPLES_KEYS['variables']}; got {kind_of(entries)}")
        for i, body in enumerate(entries):
            key = f"samples.variables[{i + 1}]"
            check.table(body, key, SAMPLED_KEYS, required=("variable", "distribution"))
            distribution = check.string(body["distribution"], f"{key}.distribution", SAMPLED_KEYS["distribution"])
            if distribution not in DISTRIBUTIONS:
                check.fail(f"{key}.distribution", f"unknown distribution '{distribution}'"
                                                  f"{closest(distribution, DISTRIBUTIONS)}; expected uniform or normal")
            first, second = ("low", "high") if distribution == "uniform" else ("mean", "std")
            for name in (first, second):
                if name not in body:
                    check.fail(key, f"a {distribution} distribution needs {first} and {second}")
            a = check.number(body[first], f"{key}.{first}", "a number")
            b = check.number(body[second], f"{key}.{second}", "a number")
            if distribution == "uniform" and not b > a:
                check.fail(f"{key}.high", f"high = {b} must be > low = {a}")
            if distribution == "normal" and b < 0:
                check.fail(f"{key}.std", f"std = {b} must be >= 0")
            relative = body.get("relative", False)
            if not isinstance(relative, bool):
                check.fail(f"{key}.relative", f"expected true or false; got {kind_of(relative)}")
            if body.get("variable") in EXPERIMENT_VARIABLES:
                check.fail(f"{key}.variable", f"{body['variable']} cannot be drawn at random; give its values "
                                              f"in an axis or a condition")
            study.samples.append(SampledVariable(_variable(check, body["variable"], f"{key}.variable"),
                                                 distribution, a, b, relative))
            places.append((study.samples[-1].variable, f"{key}.variable"))
    _refuse_twice(check, places)
    count = case_count(study)
    if count > MAX_CASES:
        sizes = " x ".join([str(len(axis.values)) for axis in study.axes]
                           + ([f"{study.sample_count} draws"] if study.sample_count else []))
        check.fail("axes" if study.axes else "samples.count",
                   f"{count} cases ({sizes}); a study has at most {MAX_CASES}: split it into studies "
                   f"or give fewer values")
    return study


def case_count(study):
    """The number of cases of ``study``: its grid points times its draws per point."""
    count = max(1, study.sample_count)
    for axis in study.axes:
        count *= len(axis.values)
    return count


def _refuse_twice(check, places):
    """Refuse a variable set in two places of a study (one would silently override the other)."""
    seen = {}
    for variable, where in places:
        if variable in seen:
            check.fail(where, f"{variable} is set here and in {seen[variable]}; a variable takes its values "
                              f"from one place of a study: remove one of them")
        seen[variable] = where


def _conditions(check, entries):
    """The ``[[conditions]]`` as an axis named ``condition`` whose values are the conditions' names.

    Returns
    -------
    tuple
        The axis and ``{variable: where}``: the first place a condition sets each variable
        (the conditions are one place of the study: each is another value of one axis).
    """
    if not isinstance(entries, list) or not entries:
        check.fail("conditions", f"expected {TOP_KEYS['conditions']}; got {kind_of(entries)}")
    if len(entries) > MAX_AXIS_VALUES:
        check.fail("conditions", f"{len(entries)} conditions; a study has at most {MAX_AXIS_VALUES}")
    conditions, variables, places = {}, [], {}
    for i, body in enumerate(entries):
        key = f"conditions[{i + 1}]"
        check.table(body, key, CONDITION_KEYS, required=("name",))
        name = check.string(body["name"], f"{key}.name", CONDITION_KEYS["name"])
        if name in conditions:
            check.fail(f"{key}.name", f"'{name}' is the name of an earlier condition; give each its own")
        tables, own = [], {}  # own: variable -> where this condition sets it
        for part in ("values", "scale"):
            table = body.get(part, {})
            if not isinstance(table, dict):
                check.fail(f"{key}.{part}", f"expected {CONDITION_KEYS[part]}; got {kind_of(table)}")
            for variable, value in table.items():
                _variable(check, variable, f"{key}.{part}")
                if variable in own:
                    check.fail(f"{key}.{part}.{variable}", f"{variable} is set here and in {own[variable]}; "
                                                           f"a condition sets a variable once: remove one of them")
                own[variable] = f"{key}.{part}.{variable}"
                places.setdefault(variable, own[variable])
                if part == "scale" and (isinstance(value, bool) or not isinstance(value, (int, float))):
                    check.fail(f"{key}.scale.{variable}", f"expected a number (a factor); got {kind_of(value)}")
                if variable not in variables:
                    variables.append(variable)
            tables.append(dict(table))
        runs = body.get("runs", {})
        if not isinstance(runs, dict):
            check.fail(f"{key}.runs", f"expected {CONDITION_KEYS['runs']}; got {kind_of(runs)}")
        for run, table in runs.items():
            if not isinstance(table, dict):
                check.fail(f"{key}.runs.{run}", f"expected {CONDITION_KEYS['runs']}; got {kind_of(table)}")
            for variable in table:
                if _variable(check, variable, f"{key}.runs.{run}") in EXPERIMENT_VARIABLES:
                    check.fail(f"{key}.runs.{run}", f"{variable} is the same for every run of a case; "
                                                    f"set it in the condition's values")
                places.setdefault(variable, f"{key}.runs.{run}.{variable}")  # it wins over the condition's own
        tables.append({run: dict(table) for run, table in runs.items()})
        conditions[name] = tuple(tables)
    return Axis("condition", variables, list(conditions), False, conditions), places


def case_values(study, base_value):
    """The cases of a study, one at a time: ``(labels, settings, run_settings)`` each (a generator).

    ``labels`` maps each axis name (and each sampled variable) to its value as
    written (a relative factor stays a factor), plus ``"sample"`` (its index)
    when the study has samples; ``settings`` maps ``component.variable`` to the
    absolute value set in that case, ``run_settings`` maps a run's name to the
    values of that run only (a condition's ``runs``). ``base_value(name)`` gives the base
    scenario's value of a variable (needed for relative values).

    Grid points in the order of :func:`itertools.product` (the first axis
    slowest); with samples, ``count`` draws per grid point from one generator
    seeded with ``seed`` (uniform: ``random.uniform``, normal:
    ``random.gauss``), so the same study gives the same cases. The cases are
    made as they are asked for: a study of a million cases holds one at a time.
    """
    generator = random.Random(study.seed)
    grids = itertools.product(*[axis.values for axis in study.axes]) if study.axes else [()]
    for point in grids:
        for sample in range(study.sample_count or 1):
            labels, settings, run_settings = {}, {}, {}
            for axis, value in zip(study.axes, point):
                labels[axis.name] = value
                if axis.conditions is not None:
                    absolute, scale, runs = axis.conditions[value]
                    settings.update(absolute)
                    for run, values in runs.items():
                        run_settings.setdefault(run, {}).update(values)
                    settings.update({name: factor * base_value(name) for name, factor in scale.items()})
                    continue
                for name in axis.variables:
                    settings[name] = value * base_value(name) if axis.relative else value
            if study.sample_count:
                labels["sample"] = sample
                for entry in study.samples:
                    if entry.distribution == "uniform":
                        drawn = generator.uniform(entry.a, entry.b)
                    else:
                        drawn = generator.gauss(entry.a, entry.b)
                    labels[entry.variable] = drawn
                    settings[entry.variable] = drawn * base_value(entry.variable) if entry.relative else drawn
            yield labels, settings, run_settings
