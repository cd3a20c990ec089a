"""Export the FMUs as FMI Cross-Check folders: each FMU with an input signal, the outputs it gives, the options.

One folder per FMU, in the layout of the FMI Cross-Check repository::

    fmus/2.0/cs/<platform>/servo-cosim/<version>/<Model>/
        <Model>.fmu        the FMU, byte for byte as the master runs it
        <Model>_in.csv     the input signals (none for the reference: no inputs)
        <Model>_ref.csv    the outputs the FMU gives for them
        <Model>_ref.opt    StartTime, StopTime, StepSize, RelTol
        ReadMe.md          what the experiment shows, what the host needs

The experiments:

* ``FrictionJoint`` at its start values: a sine of the motor torque whose
  amplitude is 1.5 times the larger break-away level of the FMU (``Fs_pos``,
  ``Fs_neg``), so that the joint sticks, breaks away forward, sticks at the
  reversal and breaks away backward.
* ``FuzzyFrictionController`` at its start values (the identified parameter
  set, fuzzy observer mode): the inputs it received in the first seconds of the
  bundled ``paper`` scenario's ``fuzzy_observer`` run, recorded at every
  communication step by the servo-cosim master.
* ``ReferenceTrajectory`` at its start values (the paper's trajectory): no inputs.

The reference outputs are computed by the FMU through fmpy's ``simulate_fmu``
with the input table and the options, not by the servo-cosim master: the
folder holds what another FMI importer sees. :func:`reproduce` runs that
check again on a written folder.
"""
from dataclasses import dataclass, field
from importlib import metadata
import math
from pathlib import Path
import shutil
import zipfile

import numpy as np
from fmpy import platform as fmpy_platform, read_model_description, simulate_fmu, supported_platforms

from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.engine.master import simulate
from servo_cosim.scenarios.output.results import atomic_write
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.language.scenario import VariableRef, load

__all__ = ["TOOL", "MAX_CSV_BYTES", "CrossCheckFolder", "Experiment", "folder_of", "experiments", "export_cross_check",
           "read_table", "reproduce"]

#: The exporting tool's name in the folder layout.
TOOL = "servo-cosim"
#: The cross-check rules' size limit of one CSV file [bytes].
MAX_CSV_BYTES = 1_000_000
#: Torque amplitude of the plant's experiment, as a multiple of its larger break-away level.
BREAKAWAY_MULTIPLE = 1.5
#: The plant's experiment: one torque sine period [s]; the controller's recorded window [s]; the reference's span [s].
PLANT_PERIOD, CONTROLLER_WINDOW, REFERENCE_SPAN = 3.0, 2.0, 20.0
#: Output step of the reference's folder [s] (an analytic signal: every 10th communication step of the paper run).
REFERENCE_STEP = 0.01
#: The scenario and run whose recorded controller inputs make the controller's experiment.
SOURCE_SCENARIO, SOURCE_RUN = "paper", "fuzzy_observer"


@dataclass
class CrossCheckFolder:
    """One written folder.

    Attributes
    ----------
    model : str
        Model identifier (``FrictionJoint``...).
    path : pathlib.Path
        The folder.
    inputs, outputs : list of str
        The input columns of ``_in.csv`` (empty: no file) and the columns of ``_ref.csv``.
    options : dict
        ``StartTime``, ``StopTime``, ``StepSize``, ``RelTol``.
    notes : list of str
        Facts about the experiment found while making it (the readme repeats them).
    """

    model: str
    path: Path
    inputs: list
    outputs: list
    options: dict
    notes: list = field(default_factory=list)


def folder_of(out, model, platform=fmpy_platform):
    """``out/fmus/2.0/cs/<platform>/servo-cosim/<version>/<model>`` (default: this platform)."""
    return Path(out) / "fmus" / "2.0" / "cs" / platform / TOOL / metadata.version(TOOL) / model


def _start(md, name):
    variable = next(v for v in md.modelVariables if v.name == name)
    return float(variable.start)


def _outputs(md):
    return [v.name for v in md.modelVariables if v.causality == "output"]


def _grid(start, stop, step):
    n = round((stop - start) / step)
    return start + step * np.arange(n + 1)


@dataclass
class Experiment:
    """What one folder's FMU is run with.

    Attributes
    ----------
    fmu : pathlib.Path
    table : numpy structured array or None
        ``time`` then one column per input; None: the FMU has no inputs.
    options : dict
        ``StartTime``, ``StopTime``, ``StepSize``, ``RelTol``.
    notes : list of str
    expected : (str, numpy.ndarray) or None
        An output and the values the servo-cosim master computed for it at the
        same communication points (the controller's torque in the closed loop).
    """

    fmu: Path
    table: object
    options: dict
    notes: list
    expected: tuple = None


def experiments(echo=None, fmu_dir=None, native=False):
    """The three experiments: model -> :class:`Experiment`.

    The FMUs are those of the bundled ``paper`` scenario (``dist/``, built when stale, or
    those of ``fmu_dir``, used as they are; with ``native`` their native builds in ``native/``).
    """
    scenario = load(SOURCE_SCENARIO, stop=CONTROLLER_WINDOW, native=native)
    by_model = {}
    system = load_system(scenario, fmu_dir=fmu_dir, echo=echo)
    for name, component in system.components.items():
        by_model[component.model_identifier] = (name, component)
    descriptions = {model: read_model_description(str(c.fmu_path), validate=False)
                    for model, (_, c) in by_model.items()}
    plant_md = descriptions["FrictionJoint"]
    rel_tol = _start(plant_md, "rel_tol")
    h = scenario.experiment.step
    result = {}

    # the plant: a torque sine crossing the break-away level forward and backward
    amplitude = BREAKAWAY_MULTIPLE * max(_start(plant_md, "Fs_pos"), _start(plant_md, "Fs_neg"))
    t = _grid(0.0, PLANT_PERIOD, h)
    torque = np.zeros(len(t), dtype=[("time", float), ("tau", float), ("tau_load", float)])  # no load torque
    torque["time"], torque["tau"] = t, amplitude * np.sin(2 * math.pi * t / PLANT_PERIOD)
    note = (f"tau(t) = {amplitude:g} N.m * sin(2 pi t / {PLANT_PERIOD:g} s): {BREAKAWAY_MULTIPLE:g} times the "
            f"larger break-away level (Fs_pos = {_start(plant_md, 'Fs_pos'):g}, "
            f"Fs_neg = {_start(plant_md, 'Fs_neg'):g} N.m); tau_load = 0")
    result["FrictionJoint"] = Experiment(by_model["FrictionJoint"][1].fmu_path, torque,
                                         _options(0.0, PLANT_PERIOD, h, rel_tol), [note])

    # the controller: the inputs it received in the paper run, every communication step
    controller_name, controller = by_model["FuzzyFrictionController"]
    feeds = [c for c in scenario.connections if c.target.component == controller_name]
    scenario.record = [c.source for c in feeds] + [VariableRef(controller_name, "tau")]
    scenario.decimation = 1
    recorded = simulate(system, SOURCE_RUN)
    if recorded.status != "ok":
        raise ScenarioError(scenario.path, None, f"the run that records the controller's inputs failed: "
                                                 f"{recorded.message}")
    table = np.zeros(len(recorded.data), dtype=[("time", float)] + [(c.target.variable, float) for c in feeds])
    table["time"] = recorded.data[:, 0]
    for i, connection in enumerate(feeds, start=1):
        table[connection.target.variable] = recorded.data[:, i]
    md = descriptions["FuzzyFrictionController"]
    differing = []
    for variable, value in system.values[SOURCE_RUN][controller_name]:
        start = next(v.start for v in md.modelVariables if v.name == variable.name)
        held = start in ("true", "1") if isinstance(value, bool) else None if start is None else type(value)(start)
        if held != value:
            differing.append(f"{variable.name} = {value!r} (start {start})")
    notes = [f"inputs recorded from the servo-cosim run '{SOURCE_SCENARIO}' / '{SOURCE_RUN}' "
             f"({scenario.experiment.ordering} ordering: the controller samples the reference and the plant "
             f"at t_k and holds tau over [t_k, t_k+1])"]
    notes.append("the FMU's start values are the values that run sets" if not differing else
                 "that run sets other values than the FMU's start values: " + "; ".join(differing))
    result["FuzzyFrictionController"] = Experiment(controller.fmu_path, table,
                                                   _options(0.0, CONTROLLER_WINDOW, h, rel_tol), notes,
                                                   expected=("tau", recorded.data[:, -1]))

    # the reference: no inputs
    result["ReferenceTrajectory"] = Experiment(by_model["ReferenceTrajectory"][1].fmu_path, None,
                                               _options(0.0, REFERENCE_SPAN, REFERENCE_STEP, rel_tol), [])
    return result


def _options(start, stop, step, rel_tol):
    return {"StartTime": start, "StopTime": stop, "StepSize": step, "RelTol": rel_tol}


def _run(fmu, table, options, outputs):
    """The FMU's outputs through fmpy's ``simulate_fmu``, as a structured array with ``time`` first."""
    result = simulate_fmu(str(fmu), start_time=options["StartTime"], stop_time=options["StopTime"],
                          step_size=options["StepSize"], output_interval=options["StepSize"],
                          relative_tolerance=options["RelTol"], input=table, output=outputs, fmi_type="CoSimulation")
    return result


def _csv(table):
    names = table.dtype.names
    lines = [",".join(names)]
    lines += [",".join(repr(float(row[n])) for n in names) for row in table]
    return "\n".join(lines) + "\n"


def _python_needed(fmu):
    """The CPython versions the FMU states it runs on (``resources/python_version.txt``, e.g. ``3.10``);
    None for a native FMU, which runs no Python."""
    with zipfile.ZipFile(fmu) as archive:
        if "resources/python_version.txt" not in archive.namelist():
            return None
        return archive.read("resources/python_version.txt").decode().strip().rstrip("+")


def read_table(path):
    """A cross-check CSV as a structured array (the cross-check rules' reader, fmpy's)."""
    return np.genfromtxt(path, delimiter=",", names=True, deletechars="")


def _readme(model, md, inputs, outputs, options, notes, python):
    what = {
        "FrictionJoint": "A servo joint with LuGre friction (the FMU's start values). The motor torque is a sine "
                         "whose amplitude exceeds the break-away level: the joint sticks (q barely moves, the "
                         "bristle deflection carries the torque), breaks away forward, sticks again as the torque "
                         "reverses and breaks away backward, with the asymmetric levels of the two directions.",
        "FuzzyFrictionController": "The PD tracking controller with the Takagi-Sugeno fuzzy friction observer "
                                   "(mode 3, the identified parameter set as start values), driven open loop by "
                                   "the reference and joint signals it received inside the closed loop.",
        "ReferenceTrajectory": "The reference trajectory q_d(t) = A sin(2 pi f t) sin(2 pi f t / r) with its "
                               "analytic derivatives (the FMU's start values), no inputs.",
    }[model]
    lines = [f"# {model}", "", f"{md.description or model}", "", "## The experiment", "", what, ""]
    lines += [f"- {note}" for note in notes]
    lines += [f"- inputs (`{model}_in.csv`): {', '.join(inputs)}" if inputs else "- no inputs",
              f"- outputs (`{model}_ref.csv`): {', '.join(outputs)}",
              f"- {options['StartTime']:g} to {options['StopTime']:g} s, communication step "
              f"{options['StepSize']:g} s; the inputs are given at every communication point",
              "- the reference outputs were computed by this FMU through fmpy's `simulate_fmu` "
              "(co-simulation; fmpy interpolates the input table linearly, which at the communication "
              "points gives the tabulated values up to round-off)", "",
              "## What the host needs", ""]
    if python is None:
        lines += ["Nothing but the platform's C runtime: the FMU is servo-cosim's native build, C code that "
                  "computes what the Python core computes, with no Python.", ""]
    else:
        lines += [f"The FMU runs Python code (pythonfmu): the host needs CPython {python} (newer is fine) with "
                  f"its shared library (`libpython3.x.so`) on {fmpy_platform}, the platform of the binary. The "
                  f"Python code inside the FMU uses the standard library only. Several of these FMUs share the "
                  f"host's one interpreter; each carries its own module names.", ""]
    return "\n".join(lines)


def export_cross_check(out, echo=None, fmu_dir=None, native=False):
    """Write one cross-check folder per FMU and platform of its binaries under ``out``; return the folders.

    ``fmu_dir``: the folder of ready-built FMUs (default ``dist/``, built when stale);
    ``native``: their native builds (``native/`` there), with a folder for win64 too.

    Raises
    ------
    ScenarioError
        ``out`` cannot be written; a CSV would exceed the rules' 1 MB.
    """
    folders = []
    for model, experiment in experiments(echo, fmu_dir, native).items():
        fmu, table, options, notes = experiment.fmu, experiment.table, experiment.options, experiment.notes
        md = read_model_description(str(fmu), validate=False)
        outputs = _outputs(md)
        reference = _run(fmu, table, options, outputs)
        if experiment.expected is not None:
            name, values = experiment.expected
            deviation = float(np.max(np.abs(reference[name] - values)))
            notes.append(f"{name} here and {name} of the servo-cosim master's closed-loop run differ by at most "
                         f"{deviation:.3g} at the {len(values)} communication points")
        for platform in supported_platforms(str(fmu)):
            path = folder_of(out, model, platform)
            here = notes if platform == fmpy_platform else notes + [
                f"the reference outputs were computed with the FMU's {fmpy_platform} binary; its {platform} "
                f"binary is built from the same C code (servo-cosim's tests run it under Wine against the "
                f"{fmpy_platform} binary, bit for bit)"]
            files = {f"{model}_ref.csv": _csv(reference),
                     f"{model}_ref.opt": "".join(f"{k},{v!r}\n" for k, v in options.items()),
                     "ReadMe.md": _readme(model, md, list(table.dtype.names[1:]) if table is not None else [],
                                          outputs, options, here, _python_needed(fmu))}
            if table is not None:
                files[f"{model}_in.csv"] = _csv(table)
            _write_folder(path, model, fmu, files)
            folders.append(CrossCheckFolder(model, path, list(table.dtype.names[1:]) if table is not None else [],
                                            outputs, options, here))
    return folders


def _write_folder(path, model, fmu, files):
    """The FMU and the ``files`` (name -> text) into the folder ``path``, each file whole."""
    for name, text in files.items():
        if name.endswith(".csv") and len(text.encode()) > MAX_CSV_BYTES:
            raise ScenarioError(None, "--out", f"{name} would be {len(text.encode())} bytes, over the "
                                               f"cross-check rules' {MAX_CSV_BYTES} bytes")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with atomic_write(path / f"{model}.fmu", binary=True) as stream, open(fmu, "rb") as source:
            shutil.copyfileobj(source, stream)
        for name, text in files.items():
            with atomic_write(path / name) as stream:
                stream.write(text)
    except OSError as error:
        raise ScenarioError(None, "--out", f"cannot write '{path}': {error.strerror or error}") from None


def reproduce(folder):
    """Simulate a written folder's FMU with its ``_in.csv`` and options and compare with its ``_ref.csv``.

    Returns
    -------
    (str or None, float)
        fmpy's ``validate_result`` verdict (None: passed) and the largest absolute
        deviation over every output and sample.
    """
    from fmpy.cross_check import validate_result
    from fmpy.util import read_ref_opt_file

    folder = Path(folder)
    model = folder.name
    options = read_ref_opt_file(str(folder / f"{model}_ref.opt"))
    inputs = folder / f"{model}_in.csv"
    table = read_table(inputs) if inputs.exists() else None
    reference = read_table(folder / f"{model}_ref.csv")
    result = _run(folder / f"{model}.fmu", table, options, list(reference.dtype.names[1:]))
    verdict = validate_result(result, reference, options["StartTime"], options["StopTime"])
    deviation = max(float(np.max(np.abs(result[n] - reference[n]))) for n in reference.dtype.names[1:])
    return verdict, deviation
