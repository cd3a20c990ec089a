"""Load a scenario file (TOML) and check everything that needs no FMU.

The file format, key by key, is docs/scenarios.md. :func:`load` checks the
structure, the types, that numbers are finite, ``start < stop``,
``0 < step <= stop - start`` on the step grid, the names of components and
runs, one source per input and the parameter files; the binding to the
FMUs (:mod:`servo_cosim.scenarios.language.bind`) then checks every variable against the
model descriptions. Both run before any FMU is instantiated and raise
:class:`~servo_cosim.scenarios.language.errors.ScenarioError`, one line naming the file, the
key and the expected form.
"""
from dataclasses import dataclass, field
import math
from pathlib import Path
import re
import tomllib

from servo_cosim.controller.parameter_file import CONTROLLER_TABLE, load_parameter_file, read_parameter_file
from servo_cosim.fmu_src import TABLE_FMUS
from servo_cosim.signals import TableError, table_of

from servo_cosim.fmu_src import FMUS
from servo_cosim.scenarios import BUNDLED_DIR, bundled_scenarios
from servo_cosim.scenarios.language.clock import CLOCKS, whole_nanoseconds
from servo_cosim.scenarios.language.errors import ScenarioError, closest, kind_of

__all__ = [
    "ORDERINGS",
    "MAX_STEPS",
    "VariableRef",
    "Component",
    "Connection",
    "Experiment",
    "MetricsSpec",
    "Run",
    "Scenario",
    "CheckSpec",
    "Checker",
    "find_scenario",
    "load",
    "use_native",
]

ORDERINGS = ("gauss-seidel", "jacobi")
#: The most communication steps a run may have, and so the largest decimation: a billion steps, whose
#: full-rate metric signals alone would take 32 GB (a larger count is a typing slip, not an experiment).
MAX_STEPS = 10**9

TOP_KEYS = {
    "description": 'a one-line string, e.g. description = "step response"',
    "principal_run": 'the name of one of the [[runs]], e.g. principal_run = "fuzzy_observer"',
    "experiment": "a table [experiment] with start, stop, step, ordering, clock",
    "components": "tables [components.NAME] with fmu and parameters",
    "connections": 'an array of tables [[connections]] with from = "comp.output", to = "comp.input"',
    "record": "a table [record] with variables and decimation",
    "metrics": "a table [metrics] (see docs/scenarios.md#metrics)",
    "runs": 'an array of tables [[runs]] with name, description, parameters',
    "check": "a table [check] with run, stop, decimation, reference, rtol, atol, tolerances "
             "(docs/scenarios.md#check)",
}
CHECK_KEYS = {
    "run": 'run = "fuzzy_observer", the run compared with the reference (default: principal_run)',
    "stop": "stop = 2.0, the stop time in s of the compared window (default: experiment.stop)",
    "decimation": "decimation = 10, every N-th step is compared (1 <= N <= 1000000000; default: record.decimation)",
    "reference": 'reference = "my_ref.csv", relative to the scenario file (default: <name>_ref.csv beside it)',
    "rtol": "rtol = 1e-6, relative tolerance of every variable",
    "atol": "atol = 1e-9, absolute tolerance of every variable (in its unit)",
    "tolerances": 'tolerances = { "plant.q" = { atol = 1e-8 } }, per variable, overriding rtol and atol',
}
#: Default tolerances of ``servo-cosim check``: |run - reference| <= atol + rtol |reference|.
CHECK_RTOL, CHECK_ATOL = 1e-6, 1e-9
EXPERIMENT_KEYS = {
    "start": "start time in s, e.g. start = 0.0",
    "stop": "stop time in s, e.g. stop = 10.0",
    "step": "communication step in s, e.g. step = 0.001",
    "ordering": 'ordering = "gauss-seidel" or ordering = "jacobi"',
    "clock": ('clock = "seconds" (default: t_k = start + k step) or clock = "nanoseconds" '
              "(libcosim's integer-nanosecond time base)"),
}
COMPONENT_KEYS = {
    "fmu": 'fmu = "FrictionJoint" (a servo-cosim FMU) or fmu = "path/to/model.fmu"',
    "table": ('table = "load.csv", the table file a fmu = "TableSource" plays, relative to the scenario '
              "file's folder (docs/scenarios.md#table-sources)"),
    "parameters": "a table of parameter values, e.g. parameters = { J = 0.001 }",
    "native": ('native = true, the native build of this servo-cosim FMU (C, no Python; '
               'dist/native/<FMU>.fmu, see docs/native.md); default false'),
    "parameters_file": ('parameters_file = "tuned.toml", a file written by `servo-cosim identify` or '
                        '`design`, relative to the scenario file\'s folder; "bundled:parameters/'
                        'identified_default.toml" for a file of the bundled scenarios\' folder'),
}
CONNECTION_KEYS = {
    "from": 'from = "component.output"',
    "to": 'to = "component.input"',
    "delay": "delay = N, a whole number of communication steps >= 0",
}
RECORD_KEYS = {
    "variables": 'variables = ["component.variable", ...]',
    "decimation": "decimation = N, keep every N-th step (1 <= N <= 1000000000)",
}
METRICS_KEYS = {
    "reference": 'reference = "reference.q_ref" (reference position output)',
    "position": 'position = "plant.q" (true position output)',
    "reference_velocity": 'reference_velocity = "reference.qd_ref"',
    "transient": "transient = 1.0, start-up time in s excluded from max and reversal errors",
    "reversal_velocity": "reversal_velocity = 0.02, |qd_ref| in rad/s below which a sample is in a reversal window",
    "baseline": 'baseline = "pd_only", the run the improvement ratios refer to',
    "mode": 'mode = "controller.mode", the parameter reported as each run\'s mode',
    "diverged_error": ("diverged_error = 1.0, the tracking error in rad beyond which a run is reported "
                       "diverged (default: the larger of 1 rad and 10 times the largest |reference|)"),
}
RUN_KEYS = {
    "name": 'name = "pd_only" (letters, digits, _ and -)',
    "description": 'description = "one line"',
    "parameters": "parameters = { component.variable = value, ... }",
}

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")


@dataclass(frozen=True)
class VariableRef:
    """``component.variable`` as written in a scenario file."""

    component: str
    variable: str

    def __str__(self):
        return f"{self.component}.{self.variable}"


@dataclass
class Component:
    """One FMU instance: its name, the FMU as written and its parameter values.

    ``origins`` maps a parameter that came from the ``parameters_file`` (and
    not the ``parameters`` table, which wins) to where it is written, for
    messages.
    """

    name: str
    fmu: str
    parameters: dict = field(default_factory=dict)
    origins: dict = field(default_factory=dict)
    sample_period: float = None  # [s], the [design] sample_period of its parameters_file (None: none)
    table: Path = None  # the table file of a TableSource (None: none)
    table_text: str = None  # its text, checked (what the TableSource FMU is built from)
    native: bool = False  # the native build of a servo-cosim FMU (dist/native/), not the pythonfmu one


@dataclass
class Connection:
    """Output ``source`` feeds input ``target``, ``delay`` communication steps late."""

    source: VariableRef
    target: VariableRef
    delay: int = 0
    key: str = ""  # where it is written, for messages


@dataclass
class Experiment:
    """Fixed-step experiment: times in s, ``ordering`` one of :data:`ORDERINGS`, ``clock`` of :data:`CLOCKS`."""

    start: float
    stop: float
    step: float
    ordering: str = "gauss-seidel"
    clock: str = "seconds"

    @property
    def n_steps(self):
        """Number of communication steps from start to stop."""
        return int(round((self.stop - self.start) / self.step))

    def time(self, k):
        """Communication point ``k`` [s] (computed, not accumulated: no drift)."""
        return self.start + k * self.step


@dataclass
class MetricsSpec:
    """What docs/method.md#metrics measures and on which variables (docs/scenarios.md#metrics)."""

    reference: VariableRef
    position: VariableRef
    reference_velocity: VariableRef
    transient: float = 1.0
    reversal_velocity: float = 0.02
    baseline: str = None
    mode: VariableRef = None
    diverged_error: float = None  # [rad]; None: max(1 rad, 10 max |reference|)


@dataclass
class Run:
    """One run of a scenario: a name and parameter overrides ``{component: {variable: value}}``."""

    name: str
    description: str = ""
    parameters: dict = field(default_factory=dict)


@dataclass
class CheckSpec:
    """The ``[check]`` table: which run over which window is compared with which reference, how closely.

    ``tolerances`` maps ``"component.variable"`` to ``(rtol, atol)``; the
    others get ``(rtol, atol)``. ``reference`` is a path (None: ``<name>_ref.csv``
    beside the scenario).
    """

    run: str
    stop: float = None
    decimation: int = None
    reference: Path = None
    rtol: float = CHECK_RTOL
    atol: float = CHECK_ATOL
    tolerances: dict = field(default_factory=dict)

    def tolerance(self, variable):
        """``(rtol, atol)`` of a recorded variable."""
        return self.tolerances.get(variable, (self.rtol, self.atol))


@dataclass
class Scenario:
    """A scenario file after the checks that need no FMU (see :func:`load`)."""

    name: str
    path: Path
    description: str
    experiment: Experiment
    components: dict  # name -> Component, in declared order
    connections: list
    record: list  # of VariableRef; empty means every output
    decimation: int
    metrics: MetricsSpec
    runs: list
    principal_run: str
    check: CheckSpec = None
    text: str = ""  # the file's text, as read (for the provenance in summary.json)
    settings: dict = field(default_factory=dict)  # ``--set`` values {component: {variable: value}}

    def run(self, name):
        """The :class:`Run` called ``name`` (a dictionary lookup: callers loop over thousands of runs)."""
        index = self.__dict__.get("_run_index")
        if index is None or len(index) != len(self.runs):
            index = self.__dict__["_run_index"] = {run.name: run for run in self.runs}
        return index[name]


class Checker:
    """Type and key checks that raise :class:`ScenarioError` for one file."""

    def __init__(self, path):
        self.path = path

    def fail(self, key, message):
        raise ScenarioError(self.path, key, message)

    def table(self, value, key, allowed, required=()):
        """``value`` must be a table whose keys are all in ``allowed`` (dict key -> form)."""
        where = key or "top level"
        if not isinstance(value, dict):
            self.fail(key, f"expected {allowed.get(key, 'a table')}; got {kind_of(value)}")
        for name in value:
            if name not in allowed:
                dotted = f"{key}.{name}" if key else name
                self.fail(dotted, f"unknown key '{name}' in {where}{closest(name, allowed)}; "
                                  f"allowed keys: {', '.join(allowed)}")
        for name in required:
            if name not in value:
                dotted = f"{key}.{name}" if key else name
                self.fail(dotted, f"missing; expected {allowed[name]}")
        return value

    def number(self, value, key, form):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"expected {form}; got {value!r} ({kind_of(value)})")
        if not math.isfinite(value):
            self.fail(key, f"expected {form}; got {value!r}, which is not a finite number")
        return float(value)

    def integer(self, value, key, form, minimum, maximum=None):
        if (isinstance(value, bool) or not isinstance(value, int) or value < minimum
                or (maximum is not None and value > maximum)):
            self.fail(key, f"expected {form}; got {value!r} ({kind_of(value)})")
        return value

    def string(self, value, key, form):
        if not isinstance(value, str):
            self.fail(key, f"expected {form}; got {value!r} ({kind_of(value)})")
        return value

    def name(self, value, key, form):
        self.string(value, key, form)
        if not _NAME.match(value):
            self.fail(key, f"'{value}' is not a valid name; use letters, digits, _ and - (expected {form})")
        return value

    def ref(self, value, key, form, components):
        """A ``"component.variable"`` string whose component exists (the variable is checked by bind)."""
        self.string(value, key, form)
        component, dot, variable = value.partition(".")
        if not dot or not component or not variable:
            self.fail(key, f"'{value}' is not of the form component.variable; expected {form}")
        if component not in components:
            self.fail(key, f"unknown component '{component}'{closest(component, components)}; "
                           f"components: {', '.join(components)}")
        return VariableRef(component, variable)


# -- loading ---------------------------------------------------------------------------------------

def find_scenario(source):
    """Path of a scenario given as a bundled name or a file path.

    Parameters
    ----------
    source : str or pathlib.Path
        ``"paper"`` (a bundled scenario) or a path to a ``.toml`` file.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    ScenarioError
        Neither a file nor a bundled name; the message lists the bundled ones.
    """
    path = Path(source)
    if path.is_file():
        return path
    if path.is_dir():
        raise ScenarioError(path, None, "is a folder; give a scenario .toml file or a bundled scenario name")
    names = bundled_scenarios()
    if str(source) in names:
        return BUNDLED_DIR / f"{source}.toml"
    if path.suffix == ".toml" or len(path.parts) > 1:
        raise ScenarioError(path, None, "no such scenario file (`servo-cosim list` shows the bundled ones)")
    raise ScenarioError(None, None, f"unknown scenario '{source}'{closest(str(source), names)}; "
                                    f"bundled scenarios: {', '.join(names)}; or give the path of a .toml file")


def read_document(path):
    """``(text, document)`` of a TOML file; ScenarioError naming it when unreadable, not UTF-8 or not TOML."""
    try:
        text = path.read_text(encoding="utf-8")
        return text, tomllib.loads(text)
    except OSError as error:
        raise ScenarioError(path, None, f"cannot read the file: {error.strerror}") from None
    except UnicodeDecodeError:
        raise ScenarioError(path, None, "not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(path, None, f"TOML syntax error: {error}") from None
    except RecursionError:
        raise ScenarioError(path, None, "TOML nested too deeply for the parser (arrays or inline tables "
                                        "inside each other); a scenario needs a few levels only") from None
    except Exception as error:  # any other failure of the parser is still a problem of this file
        raise ScenarioError(path, None, f"the TOML parser failed on this file ({type(error).__name__}: "
                                        f"{error})") from None


def load(source, *, stop=None, step=None, ordering=None, clock=None, native=False):
    """Read and check a scenario file (everything that needs no FMU).

    Parameters
    ----------
    source : str or pathlib.Path
        A bundled scenario name (``"paper"``) or a path to a TOML file.
    stop, step : float, optional
        Override the experiment's stop time and communication step [s].
    ordering : str, optional
        Override the ordering, one of :data:`ORDERINGS`.
    clock : str, optional
        Override the clock, one of :data:`CLOCKS`.
    native : bool
        Every servo-cosim FMU in its native build (:func:`use_native`), whatever the file says.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        On an unreadable file, a TOML syntax error, an unknown key, a value
        of the wrong type, an unknown component or run.
    """
    path = find_scenario(source)
    check = Checker(path)
    text, document = read_document(path)
    check.table(document, None, TOP_KEYS, required=("experiment", "components"))

    description = check.string(document.get("description", ""), "description", TOP_KEYS["description"])
    experiment = _experiment(check, document["experiment"], stop, step, ordering, clock)
    components = _components(check, document["components"])
    connections = _connections(check, document.get("connections", []), components)
    for connection in connections:
        if connection.delay > experiment.n_steps:  # its target would never see its source
            check.fail(f"{connection.key}.delay", f"expected {CONNECTION_KEYS['delay']}; got {connection.delay!r}, "
                                                  f"more than the run's {experiment.n_steps} steps")

    record_table = check.table(document.get("record", {}), "record", RECORD_KEYS)
    variables = record_table.get("variables", [])
    if not isinstance(variables, list):
        check.fail("record.variables", f"expected {RECORD_KEYS['variables']}; got {kind_of(variables)}")
    record = [check.ref(v, f"record.variables[{i + 1}]", "component.variable", components)
              for i, v in enumerate(variables)]
    if len(set(record)) != len(record):
        duplicate = next(str(v) for v in record if record.count(v) > 1)
        check.fail("record.variables", f"'{duplicate}' is listed twice")
    decimation = check.integer(record_table.get("decimation", 1), "record.decimation",
                               RECORD_KEYS["decimation"], 1, MAX_STEPS)

    runs = _runs(check, document.get("runs"), components)
    run_names = [run.name for run in runs]
    metrics = _metrics(check, document.get("metrics"), components, run_names)
    principal = document.get("principal_run", run_names[0])
    check.string(principal, "principal_run", TOP_KEYS["principal_run"])
    if principal not in run_names:
        check.fail("principal_run", f"no run named '{principal}'{closest(principal, run_names)}; "
                                    f"runs: {', '.join(run_names)}")
    checks = _check(check, document.get("check", {}), components, run_names, principal, experiment, path)
    scenario = Scenario(name=path.stem, path=path, description=description, experiment=experiment,
                        components=components, connections=connections, record=record,
                        decimation=decimation, metrics=metrics, runs=runs, principal_run=principal,
                        check=checks, text=text)
    return use_native(scenario) if native else scenario


def _check(check, table, components, run_names, principal, experiment, path):
    check.table(table, "check", CHECK_KEYS)
    run = check.string(table.get("run", principal), "check.run", CHECK_KEYS["run"])
    if run not in run_names:
        check.fail("check.run", f"no run named '{run}'{closest(run, run_names)}; runs: {', '.join(run_names)}")
    stop = None
    if "stop" in table:
        stop = check.number(table["stop"], "check.stop", CHECK_KEYS["stop"])
        if not experiment.start < stop:
            check.fail("check.stop", f"must be greater than experiment.start = {experiment.start!r} s; got {stop!r}")
    decimation = None
    if "decimation" in table:
        decimation = check.integer(table["decimation"], "check.decimation", CHECK_KEYS["decimation"], 1, MAX_STEPS)
    reference = None
    if "reference" in table:
        reference = path.parent / check.string(table["reference"], "check.reference", CHECK_KEYS["reference"])

    def tolerance(value, key, form):
        value = check.number(value, key, form)
        if value < 0.0:
            check.fail(key, f"must be >= 0; got {value!r}")
        return value
    rtol = tolerance(table.get("rtol", CHECK_RTOL), "check.rtol", CHECK_KEYS["rtol"])
    atol = tolerance(table.get("atol", CHECK_ATOL), "check.atol", CHECK_KEYS["atol"])
    per_variable = {}
    entries = table.get("tolerances", {})
    if not isinstance(entries, dict):
        check.fail("check.tolerances", f"expected {CHECK_KEYS['tolerances']}; got {kind_of(entries)}")
    for name, body in entries.items():
        key = f"check.tolerances.{name}"
        ref = check.ref(name, key, "component.variable", components)
        check.table(body, key, {"rtol": CHECK_KEYS["rtol"], "atol": CHECK_KEYS["atol"]})
        per_variable[str(ref)] = (tolerance(body.get("rtol", rtol), f"{key}.rtol", CHECK_KEYS["rtol"]),
                                  tolerance(body.get("atol", atol), f"{key}.atol", CHECK_KEYS["atol"]))
    return CheckSpec(run=run, stop=stop, decimation=decimation, reference=reference, rtol=rtol, atol=atol,
                     tolerances=per_variable)


def _experiment(check, table, stop, step, ordering, clock):
    check.table(table, "experiment", EXPERIMENT_KEYS, required=("stop", "step"))
    # a value given on the command line is named as such in messages
    stop_key = "experiment.stop" if stop is None else "experiment.stop (--stop-time)"
    step_key = "experiment.step" if step is None else "experiment.step (--step)"
    start = check.number(table.get("start", 0.0), "experiment.start", EXPERIMENT_KEYS["start"])
    stop = check.number(table["stop"] if stop is None else stop, stop_key, EXPERIMENT_KEYS["stop"])
    step = check.number(table["step"] if step is None else step, step_key, EXPERIMENT_KEYS["step"])
    ordering = check.string(table.get("ordering", "gauss-seidel") if ordering is None else ordering,
                            "experiment.ordering", EXPERIMENT_KEYS["ordering"])
    if ordering not in ORDERINGS:
        check.fail("experiment.ordering", f"unknown ordering '{ordering}'{closest(ordering, ORDERINGS)}; "
                                          f"expected {EXPERIMENT_KEYS['ordering']}")
    clock_key = "experiment.clock" if clock is None else "experiment.clock (--clock)"
    clock = check.string(table.get("clock", "seconds") if clock is None else clock, clock_key,
                         EXPERIMENT_KEYS["clock"])
    if clock not in CLOCKS:
        check.fail(clock_key, f"unknown clock '{clock}'{closest(clock, CLOCKS)}; expected {EXPERIMENT_KEYS['clock']}")
    if not step > 0.0:
        check.fail(step_key, f"must be > 0 s; got {step!r}")
    if not stop > start:
        check.fail(stop_key, f"must be greater than start = {start!r} s; got {stop!r}")
    if step > stop - start:
        check.fail(step_key, f"{step!r} s is longer than the run (stop - start = {stop - start!r} s); "
                             f"choose a step that divides it")
    n = (stop - start) / step
    if not n <= MAX_STEPS:  # inf included (stop - start beyond the largest float)
        check.fail(stop_key, f"(stop - start) / step = {n:.3g} steps, more than the {MAX_STEPS} a run may have; "
                   f"shorten the run or lengthen the step")
    if abs(n - round(n)) > 1e-9 * max(1.0, n):
        check.fail(stop_key, f"stop - start = {stop - start!r} s is not a whole number of steps of {step!r} s")
    if clock == "nanoseconds":
        for key, value in (("experiment.start", start), (step_key, step), (stop_key, stop)):
            try:
                whole_nanoseconds(value)
            except ValueError as error:
                check.fail(key, str(error))
    return Experiment(start, stop, step, ordering, clock)


def _components(check, table):
    if not isinstance(table, dict) or not table:
        check.fail("components", f"expected {TOP_KEYS['components']}, at least one")
    components = {}
    for name, body in table.items():
        key = f"components.{name}"
        check.name(name, key, "a component name")
        check.table(body, key, COMPONENT_KEYS, required=("fmu",))
        fmu = check.string(body["fmu"], f"{key}.fmu", COMPONENT_KEYS["fmu"])
        parameters, origins, sample_period = {}, {}, None
        if "parameters_file" in body:
            # the file's values first; the explicit parameters table wins over them
            parameters, origins, sample_period = _parameter_file(check, body["parameters_file"],
                                                                 f"{key}.parameters_file")
        explicit = _values(check, body.get("parameters", {}), f"{key}.parameters")
        parameters.update(explicit)
        origins = {k: v for k, v in origins.items() if k not in explicit}
        table_path, table_text = _table(check, body, fmu, key)
        native = body.get("native", False)
        if not isinstance(native, bool):
            check.fail(f"{key}.native", f"expected {COMPONENT_KEYS['native']}; got {native!r} ({kind_of(native)})")
        if native and fmu not in FMUS:
            check.fail(f"{key}.native", f"native = true names the native build of a servo-cosim FMU "
                                        f"({', '.join(FMUS)}); fmu = {fmu!r} is not one")
        components[name] = Component(name, fmu, parameters, origins, sample_period, table_path, table_text, native)
    return components


def _table(check, body, fmu, key):
    """``(path, text)`` of a component's checked table file; ``(None, None)`` for an FMU that plays none."""
    if fmu not in TABLE_FMUS:
        if "table" in body:
            check.fail(f"{key}.table", f"fmu = \"{fmu}\" plays no table; a table file is for "
                                       f"fmu = \"{next(iter(TABLE_FMUS))}\"")
        return None, None
    if "table" not in body:
        check.fail(f"{key}.table", f"missing; fmu = \"{fmu}\" plays a table: expected {COMPONENT_KEYS['table']}")
    written = check.string(body["table"], f"{key}.table", COMPONENT_KEYS["table"])
    base = Path(check.path).parent if check.path is not None else Path.cwd()
    path = base / written
    if not path.is_file():
        check.fail(f"{key}.table", f"no such table file: {path} (a relative path starts at the scenario file's folder)")
    try:
        text = path.read_bytes().decode("utf-8-sig")  # a spreadsheet's byte-order mark is no part of the header
        table_of(text)
    except UnicodeDecodeError as error:
        check.fail(f"{key}.table", f"{path}: not UTF-8 text ({error.reason} at byte {error.start}); save it as UTF-8 CSV")
    except TableError as error:
        check.fail(f"{key}.table", f"{path}: {error}")
    return path, text


def use_native(scenario):
    """Every servo-cosim FMU of ``scenario`` in its native build (``--native``); returns the scenario."""
    for component in scenario.components.values():
        if component.fmu in FMUS:
            component.native = True
    return scenario


#: Prefix of a ``parameters_file`` in the bundled scenarios' folder, e.g. ``"bundled:parameters/identified_default.toml"``.
BUNDLED_PREFIX = "bundled:"


def resolve_parameter_file(written, scenario_path):
    """The file a ``parameters_file`` value names, and the folder it was looked for in.

    A relative path starts at the scenario file's folder, and only there (the
    current folder when the scenario has no file); ``bundled:PATH`` names a
    file of the bundled scenarios' folder.

    Returns
    -------
    tuple of pathlib.Path
        ``(path, base folder)``; the path need not exist.
    """
    if written.startswith(BUNDLED_PREFIX):
        return BUNDLED_DIR / written[len(BUNDLED_PREFIX):], BUNDLED_DIR
    base = Path(scenario_path).parent if scenario_path is not None else Path.cwd()
    return base / written, base


def _parameter_file(check, written, key):
    """Values of an identified/designed parameter file, by FMI name (arrays expanded), and their origins."""
    written = check.string(written, key, COMPONENT_KEYS["parameters_file"])
    path, base = resolve_parameter_file(written, check.path)
    if not path.is_file():
        hint = (f"; the bundled file of that name is parameters_file = \"{BUNDLED_PREFIX}{written}\""
                if not written.startswith(BUNDLED_PREFIX) and (BUNDLED_DIR / written).is_file() else "")
        check.fail(key, f"no such parameter file: {path} (looked in {base} only: a relative path starts at "
                        f"the scenario file's folder, {BUNDLED_PREFIX}PATH at the bundled scenarios' folder{hint})")
    try:
        values = load_parameter_file(path)
        design = read_parameter_file(path).get("design", {})
    except ValueError as error:
        check.fail(key, str(error))
    sample_period = design.get("sample_period") if isinstance(design, dict) else None
    sample_period = float(sample_period) if isinstance(sample_period, (int, float)) else None
    return values, {name: f"{key}: {path} [{CONTROLLER_TABLE}] {name}" for name in values}, sample_period


def _values(check, table, key):
    """A table ``{variable: value}``; values are checked against the FMU by :func:`bind`."""
    if not isinstance(table, dict):
        check.fail(key, f"expected a table of values, e.g. {{ J = 0.001 }}; got {kind_of(table)}")
    for name, value in table.items():
        if isinstance(value, dict):
            check.fail(f"{key}.{name}", f"expected a value (number, integer, boolean, string or array); "
                                        f"got a table (a dotted key such as '{name}.x' ? quote names "
                                        f"that contain dots)")
    return dict(table)


def _connections(check, entries, components):
    if not isinstance(entries, list):
        check.fail("connections", f"expected {TOP_KEYS['connections']}; got {kind_of(entries)}")
    connections, targets = [], {}
    for i, body in enumerate(entries):
        key = f"connections[{i + 1}]"
        check.table(body, key, CONNECTION_KEYS, required=("from", "to"))
        source = check.ref(body["from"], f"{key}.from", CONNECTION_KEYS["from"], components)
        target = check.ref(body["to"], f"{key}.to", CONNECTION_KEYS["to"], components)
        delay = check.integer(body.get("delay", 0), f"{key}.delay", CONNECTION_KEYS["delay"], 0)
        if target in targets:
            check.fail(f"{key}.to", f"input '{target}' already has a source ('{targets[target]}' in "
                                    f"an earlier connection); an input takes exactly one source")
        targets[target] = source
        connections.append(Connection(source, target, delay, key))
    return connections


def _runs(check, entries, components):
    if entries is None:
        return [Run("default")]
    if not isinstance(entries, list) or not entries:
        check.fail("runs", f"expected {TOP_KEYS['runs']}, at least one")
    runs, seen = [], set()
    for i, body in enumerate(entries):
        key = f"runs[{i + 1}]"
        check.table(body, key, RUN_KEYS, required=("name",))
        name = check.name(body["name"], f"{key}.name", RUN_KEYS["name"])
        if name in seen:  # a set: checking stays linear in the number of runs
            check.fail(f"{key}.name", f"a run named '{name}' already exists; run names must be unique")
        description = check.string(body.get("description", ""), f"{key}.description", RUN_KEYS["description"])
        overrides = body.get("parameters", {})
        if not isinstance(overrides, dict):
            check.fail(f"{key}.parameters", f"expected {RUN_KEYS['parameters']}; got {kind_of(overrides)}")
        parameters = {}
        for component, values in overrides.items():
            where = f"{key}.parameters.{component}"
            if component not in components:
                check.fail(where, f"unknown component '{component}'{closest(component, components)}; "
                                  f"components: {', '.join(components)} (run parameters are written "
                                  f"component.variable = value)")
            if not isinstance(values, dict):
                check.fail(where, f"expected a table of values, e.g. parameters = {{ {component}.x = 1 }}; "
                                  f"got {kind_of(values)}")
            parameters[component] = _values(check, values, where)
        runs.append(Run(name, description, parameters))
        seen.add(name)
    return runs


def _metrics(check, table, components, run_names):
    if table is None:
        return None
    check.table(table, "metrics", METRICS_KEYS, required=("reference", "position", "reference_velocity"))
    refs = {name: check.ref(table[name], f"metrics.{name}", METRICS_KEYS[name], components)
            for name in ("reference", "position", "reference_velocity")}
    transient = check.number(table.get("transient", 1.0), "metrics.transient", METRICS_KEYS["transient"])
    reversal = check.number(table.get("reversal_velocity", 0.02), "metrics.reversal_velocity",
                            METRICS_KEYS["reversal_velocity"])
    if transient < 0.0:
        check.fail("metrics.transient", f"must be >= 0 s; got {transient!r}")
    if not reversal > 0.0:
        check.fail("metrics.reversal_velocity", f"must be > 0 rad/s; got {reversal!r}")
    baseline = table.get("baseline", run_names[0])
    check.string(baseline, "metrics.baseline", METRICS_KEYS["baseline"])
    if baseline not in run_names:
        check.fail("metrics.baseline", f"no run named '{baseline}'{closest(baseline, run_names)}; "
                                       f"runs: {', '.join(run_names)}")
    mode = table.get("mode")
    if mode is not None:
        mode = check.ref(mode, "metrics.mode", METRICS_KEYS["mode"], components)
    diverged = None
    if "diverged_error" in table:
        diverged = check.number(table["diverged_error"], "metrics.diverged_error", METRICS_KEYS["diverged_error"])
        if not diverged > 0.0:
            check.fail("metrics.diverged_error", f"must be > 0 rad; got {diverged!r}")
    return MetricsSpec(transient=transient, reversal_velocity=reversal, baseline=baseline, mode=mode,
                       diverged_error=diverged, **refs)
