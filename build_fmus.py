"""Build every servo-cosim FMU into a folder (default ``dist/`` in the current directory).

Usage::

    python build_fmus.py [--fmu-dir DIR] [--params FILE] [NAME ...]

Each FMU is a pythonfmu slave from ``fmu_src/`` bundled with the core package
it wraps, the package ``common/`` the cores share, and ``fmu_src/core_slave.py``; its linux64 binary is our native
layer (``fmu_src/native/``, compiled with gcc), which finds a CPython on the
host at run time and forwards every FMI call to pythonfmu's binary, so C hosts
can load the FMU; nothing of the build machine is recorded. The controller
FMU's start values are a parameter file's set (default
``scenarios/bundled/parameters/identified_default.toml``, the paper's experiment),
written into its ``resources/start_values.json``.

pythonfmu writes no units, so after building, the SI unit of every Real
variable and the declared range of every parameter (taken from the same core
declarations the slave registers and ``validate()`` checks) are written into
``modelDescription.xml`` together with the ``UnitDefinitions`` in base units,
the start values exactly, and the outputs are declared free of direct
feedthrough. Each FMU gets its HTML page
(``documentation/index.html``, from ``fmu_src/documentation.py``), written
also to ``dist/documentation/<name>.html``. The co-simulation master's C
stepping loop is not an FMU: ``servo-cosim build`` and the runs compile it
(``scenarios/engine/stepping.py``); this module imports nothing of
``scenarios/``, which sits above it.

:func:`build_native` builds the native FMUs into ``dist/native/``: the same variables
(the model description by the same code, :func:`native_model_description`), C cores of
``fmu_src/native_fmus/<name>/`` with the FMI layer of ``fmu_src/native_fmus/common/``,
compiled for linux64 and win64 (``fmu_src/native_fmus/toolchains.py``); no Python inside.
"""
import argparse
import ast
import functools
import hashlib
import json
import shutil
import importlib.util
import os
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree

from servo_cosim.fmu_src import FMUS, PLAIN_FILE_MODE, default_fmu_dir, documentation
from servo_cosim.fmu_src.native_layer import (INNER_SUFFIX, PLATFORM, PYTHON_VARIABLE, TESTED_PYTHONS, NativeLayerError,
                                  add_native_layer, supported_python)
from servo_cosim.controller.parameter_file import load_parameter_file
from servo_cosim.fmu_src.namespace import SHARED_PACKAGES, isolate_python_code
from servo_cosim.fmu_src.native_layer import SOURCES as NATIVE_SOURCES
from servo_cosim.fmu_src.native_fmus import NATIVE_FOLDER, toolchains
from servo_cosim.fmu_src.native_fmus.toolchains import NativeToolchainError

ROOT = Path(__file__).resolve().parent  # the package servo_cosim
FMU_SRC = ROOT / "fmu_src"
SUPPORT = FMU_SRC / "core_slave.py"


# The parameter set the controller FMU carries as start values: the identified and designed set that
# the paper's experiment uses (``servo-cosim build --params FILE`` bakes another).
DEFAULT_PARAMETER_FILE = ROOT / "scenarios" / "bundled" / "parameters" / "identified_default.toml"
BAKED_FMUS = ("FuzzyFrictionController",)  # the FMUs whose parameters a parameter file sets
# Design-time modules of the bundled packages that the FMUs leave out (not imported at run time;
# parameter_file.py needs tomllib, CPython 3.11+, and would raise the FMUs' minimum version).
BUILD_ONLY = ("parameter_file.py",)

# unit -> exponents of the SI base units (kg, m, s, rad), for UnitDefinitions
BASE_UNITS = {
    "1": {},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/s": {"kg": 1, "m": 2, "s": -3},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "Hz": {"s": -1},
}


# The co-simulation capabilities of every FMU (the native FMUs need no execution tool).
MODEL_OPTIONS = {
    "needsExecutionTool": "true",
    "canHandleVariableCommunicationStepSize": "true",
    "canBeInstantiatedOnlyOncePerProcess": "false",
    # true: fmu_src/core_slave.py saves and restores the complete state
    # (parameters, inputs, the cores' integrator and observer state) as JSON
    "canGetAndSetFMUstate": "true",
    "canSerializeFMUstate": "true",
}


def sources_of(name):
    """Files whose change makes the FMU ``name`` stale.

    Parameters
    ----------
    name : str
        Model identifier, a key of ``FMUS``.

    Returns
    -------
    list of pathlib.Path
    """
    script, package = FMUS[name]
    files = [FMU_SRC / script, SUPPORT, Path(__file__).resolve(), *NATIVE_SOURCES, Path(documentation.__file__),
             FMU_SRC / "namespace.py"]
    for bundled in (package,) + SHARED_PACKAGES:
        files += sorted((ROOT / bundled).rglob("*.py"))
    if name in BAKED_FMUS:
        files.append(DEFAULT_PARAMETER_FILE)
    return files


def is_stale(name, dest=None):
    """True when ``dest/<name>.fmu`` or its page is missing, or older than one of its sources.

    ``dest`` defaults to :func:`~servo_cosim.fmu_src.default_fmu_dir` (``dist/`` here).
    """
    dest = Path(dest) if dest is not None else default_fmu_dir()
    fmu = dest / f"{name}.fmu"
    if not fmu.exists() or not page_path(name, dest).exists():
        return True
    built = fmu.stat().st_mtime
    return any(source.stat().st_mtime > built for source in sources_of(name))


@functools.lru_cache(maxsize=None)
def slave_class(name):
    """Import the slave class of FMU ``name`` (to read its variable declarations).

    The module is loaded under a private name: pythonfmu's runtime replaces the
    ``sys.modules`` entry of a slave module when an FMU is instantiated in this
    process, so importing it by its plain name is not reliable.
    """
    script, _ = FMUS[name]
    sys.path.insert(0, str(FMU_SRC))  # for the slave's own ``import core_slave``
    try:
        spec = importlib.util.spec_from_file_location(f"_servo_cosim_{Path(script).stem}", FMU_SRC / script)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(FMU_SRC))
    return getattr(module, name)


def variables_of(name):
    """FMI variables of FMU ``name``, in value-reference order (see ``core_slave.variable_specs``)."""
    cls = slave_class(name)
    from core_slave import variable_specs  # importable now: slave_class put fmu_src/ on the path

    return variable_specs(cls.core_class, cls.parameters_class)


def fmi_unit(spec):
    """The unit ``modelDescription.xml`` gets for ``spec``: Real variables only, ``""`` for none."""
    return spec.unit if spec.type_name == "Real" else ""


def start_value(core, spec):
    """Start value of ``spec`` in a freshly built ``core`` (as pythonfmu reads it at build time)."""
    if spec.causality == "input":
        return spec.start
    value = getattr(core if spec.causality == "output" else core.parameters, spec.attribute)
    return value if spec.index is None else value[spec.index]


def start_values(name, params=None):
    """The parameter set baked into FMU ``name`` as start values.

    Parameters
    ----------
    name : str
        Model identifier, a key of ``FMUS``.
    params : str or pathlib.Path, optional
        Parameter file (``[controller]`` table, as ``servo-cosim identify`` and
        ``design`` write); default ``DEFAULT_PARAMETER_FILE``.

    Returns
    -------
    dict or None
        ``{"source": file name, "sha256": hex digest, "values": {FMI name: value}}``,
        or None for an FMU that takes no parameter file (its start values are its
        core's defaults).

    Raises
    ------
    ValueError
        The file is unreadable, names a variable the FMU does not have, or
        sets a value that the core's ``validate()`` refuses.
    """
    if name not in BAKED_FMUS:
        return None
    path = Path(params) if params else DEFAULT_PARAMETER_FILE
    values = load_parameter_file(path)
    specs = {spec.name: spec for spec in variables_of(name) if spec.causality == "parameter"}
    for key, value in values.items():
        spec = specs.get(key)
        if spec is None:
            raise ValueError(f"{path}: [controller] {key} is not a parameter of {name}")
        if spec.type_name == "Integer" and value != int(value):
            raise ValueError(f"{path}: [controller] {key} = {value!r}: {name}.{key} is an Integer")
    values = {key: int(value) if specs[key].type_name == "Integer" else float(value)
              for key, value in values.items()}
    cls = slave_class(name)
    parameters = cls.parameters_class()
    _apply(values, name, parameters)
    try:
        parameters.validate()
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None
    return {"source": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "values": values}


def _apply(values, name, parameters):
    """Write ``{FMI name: value}`` into a parameters object of FMU ``name``."""
    from core_slave import apply_start_values  # importable now: slave_class put fmu_src/ on the path

    with tempfile.TemporaryDirectory(prefix="start_values_") as folder:
        _write_start_values(folder, {"values": values})
        cls = slave_class(name)
        apply_start_values(parameters, cls.core_class, cls.parameters_class, folder)


def _write_start_values(folder, baked):
    from core_slave import START_VALUES_FILE

    path = Path(folder) / START_VALUES_FILE
    path.write_text(json.dumps(baked, indent=1) + "\n", encoding="utf-8")
    return path


def page_path(name, dest=None):
    """Where the documentation page of FMU ``name`` is written next to the FMUs (``dest``, default ``dist/``)."""
    return (Path(dest) if dest is not None else default_fmu_dir()) / "documentation" / f"{name}.html"


def documentation_page(name, baked=None):
    """The HTML page of FMU ``name`` (see ``fmu_src/documentation.py``), from its declarations.

    ``baked`` is the parameter set baked in (:func:`start_values`), None for none.
    """
    import pythonfmu

    cls = slave_class(name)
    core = cls.core_class(start_parameters(name, baked))  # what the slave builds, so its start values
    variables = [(spec, fmi_unit(spec), start_value(core, spec)) for spec in variables_of(name)]
    script, _ = FMUS[name]
    slave_doc = ast.get_docstring(ast.parse((FMU_SRC / script).read_text(encoding="utf-8")))
    origin = (baked["source"], baked["sha256"], len(baked["values"])) if baked else None
    return documentation.render_page(name, cls, slave_doc, variables, supported_python(), TESTED_PYTHONS,
                                     PYTHON_VARIABLE, pythonfmu.__version__, INNER_SUFFIX, PLATFORM,
                                     start_values=origin)


def start_parameters(name, baked=None):
    """The parameters object FMU ``name`` starts with: its core's defaults, ``baked`` applied.

    ``baked`` is a :func:`start_values` result (None: the defaults alone).
    """
    parameters = slave_class(name).parameters_class()
    if baked:
        _apply(baked["values"], name, parameters)
    return parameters


def start_values_by_name(name, baked=None):
    """``{FMI name: start value}`` of FMU ``name`` with the parameter set ``baked`` applied."""
    core = slave_class(name).core_class(start_parameters(name, baked))
    return {spec.name: start_value(core, spec) for spec in variables_of(name)}


def native_header(name, params=None):
    """The C header of native FMU ``name``'s variables (``<name>_variables.h``).

    Generated from the same declarations and start values as the pythonfmu FMU
    (see ``fmu_src/native_fmus/variables.py``); ``params`` as for :func:`start_values`.
    """
    from servo_cosim.fmu_src.native_fmus.variables import variables_header

    baked = start_values(name, params)
    return variables_header(name, variables_of(name), start_values_by_name(name, baked))


def annotate_model_description(fmu_path, name, baked=None):
    """Write units, ranges, exact start values and output dependencies into the FMU's model description.

    Adds ``unit`` to every Real variable and the ``UnitDefinitions`` in base
    units; writes every Real start value as the shortest text that reads back
    to the same double (pythonfmu writes 16 significant digits, which can be
    one unit in the last place off: the start values would then differ from
    what the FMU holds); writes ``min`` and ``max`` of every parameter whose
    field declares a range (the one its ``validate()`` enforces); and declares that no output depends directly on an input
    (``dependencies=""``): outputs change only in doStep, so a host sees no
    algebraic loop when it closes the plant-controller loop.

    Parameters
    ----------
    fmu_path : pathlib.Path
        The FMU archive, rewritten in place.
    name : str
        Model identifier, a key of ``FMUS``.
    """
    with zipfile.ZipFile(fmu_path) as archive:
        members = {info.filename: archive.read(info.filename) for info in archive.infolist()}
    root = ElementTree.fromstring(members["modelDescription.xml"])
    annotate(root, name, baked)
    members["modelDescription.xml"] = ElementTree.tostring(root, encoding="UTF-8", xml_declaration=True)
    with zipfile.ZipFile(fmu_path, "w", zipfile.ZIP_DEFLATED) as archive:
        for member, data in members.items():
            archive.writestr(member, data)


def annotate(root, name, baked=None):
    """Units, ranges, exact start values and output dependencies in a model description's tree ``root``.

    What :func:`annotate_model_description` writes, for the pythonfmu FMU and the native FMU alike.
    """
    unit_of = {spec.name: fmi_unit(spec) for spec in variables_of(name) if fmi_unit(spec)}
    spec_of = {spec.name: spec for spec in variables_of(name)}
    start_of = start_values_by_name(name, baked)
    used = set()
    for variable in root.iter("ScalarVariable"):
        unit = unit_of.get(variable.get("name"))
        real = variable.find("Real")
        if real is not None and real.get("start") is not None:
            real.set("start", repr(float(start_of[variable.get("name")])))
        _write_range(variable, spec_of.get(variable.get("name")))
        if unit is not None and real is not None:
            if unit not in BASE_UNITS:
                raise ValueError(f"{name}: variable {variable.get('name')} has unit {unit!r}, "
                                 f"which build_fmus.BASE_UNITS does not define; add it there")
            real.set("unit", unit)
            used.add(unit)
    definitions = ElementTree.Element("UnitDefinitions")
    for unit in sorted(used):
        element = ElementTree.SubElement(definitions, "Unit", name=unit)
        ElementTree.SubElement(element, "BaseUnit", {k: str(v) for k, v in BASE_UNITS[unit].items()})
    # the schema orders CoSimulation, then UnitDefinitions, then the rest
    position = list(root).index(root.find("CoSimulation")) + 1
    root.insert(position, definitions)
    for unknown in root.find("ModelStructure").find("Outputs"):
        unknown.set("dependencies", "")
    ElementTree.indent(root)


def _write_range(variable, spec):
    """``min`` and ``max`` of a ScalarVariable element from its declared range (Real or Integer)."""
    element = variable[0] if len(variable) else None
    if spec is None or element is None or element.tag not in ("Real", "Integer"):
        return
    text = (lambda x: repr(float(x))) if element.tag == "Real" else (lambda x: str(int(x)))
    if spec.minimum is not None:
        element.set("min", text(spec.minimum))
    if spec.maximum is not None:
        element.set("max", text(spec.maximum))


def build(names=None, dest=None, params=None):
    """Build the named FMUs (all by default) into ``dest``.

    Parameters
    ----------
    names : iterable of str, optional
        Model identifiers; default every FMU in ``FMUS``.
    dest : str or pathlib.Path, optional
        Output folder, created when missing; default ``dist/`` in the current directory
        (:func:`~servo_cosim.fmu_src.default_fmu_dir`).
    params : str or pathlib.Path, optional
        Parameter file whose values become the controller FMU's start values
        (default ``DEFAULT_PARAMETER_FILE``; see :func:`start_values`).

    Returns
    -------
    list of pathlib.Path
        The FMUs written.
    """
    from pythonfmu import FmuBuilder

    dest = Path(dest) if dest is not None else default_fmu_dir()
    dest.mkdir(parents=True, exist_ok=True)
    names = list(FMUS) if names is None else list(names)
    unknown = [n for n in names if n not in FMUS]
    if unknown:
        raise ValueError(f"unknown FMU {', '.join(unknown)}; choose from {', '.join(FMUS)}")
    if str(FMU_SRC) not in sys.path:
        sys.path.insert(0, str(FMU_SRC))  # the slave scripts import ``core_slave`` by its own name
    built = []
    for name in names:
        script, package = FMUS[name]
        baked = start_values(name, params)
        with tempfile.TemporaryDirectory(prefix=".build_", dir=dest) as staging:
            bundle = [Path(shutil.copytree(ROOT / bundled, Path(staging) / "bundle" / bundled,
                                           ignore=shutil.ignore_patterns("__pycache__", *BUILD_ONLY)))
                      for bundled in (package,) + SHARED_PACKAGES] + [SUPPORT]
            if baked:
                bundle.append(_write_start_values(Path(staging) / "bundle", baked))
            page = documentation_page(name, baked)
            pages = Path(staging) / "documentation"  # pythonfmu copies it into the FMU's documentation/
            pages.mkdir()
            (pages / Path(documentation.PAGE).name).write_text(page, encoding="utf-8")
            fmu = FmuBuilder.build_FMU(
                FMU_SRC / script, dest=staging,
                project_files=bundle, documentation_folder=pages, **MODEL_OPTIONS)
            annotate_model_description(Path(fmu), name, baked)
            isolate_python_code(Path(fmu), name, script, package)  # its own package names (fmu_src/namespace.py)
            # after the annotation, which rewrites the archive (and would drop the
            # binary's file mode): our native layer becomes the linux64 binary
            add_native_layer(Path(fmu), name)
            target = dest / f"{name}.fmu"
            os.chmod(fmu, PLAIN_FILE_MODE)  # the re-zips go through mkstemp, which makes files private
            Path(fmu).replace(target)  # whole-file rename: no half-written FMU in dest
            page_path(name, dest).parent.mkdir(exist_ok=True)
            (pages / Path(documentation.PAGE).name).replace(page_path(name, dest))
        built.append(target)
    return built


# ==================================================================================================
# The native FMUs: the same variables in C, no Python (fmu_src/native_fmus/)
# ==================================================================================================
NATIVE_GENERATOR = "servo-cosim native FMU build"  # generationTool of their modelDescription.xml


def native_fmu_dir(dest=None):
    """Where the native FMUs are built and found: ``<FMU folder>/native`` (default ``dist/native``)."""
    return (Path(dest) if dest is not None else default_fmu_dir()) / NATIVE_FOLDER


def has_native_core(name):
    """Does FMU ``name`` have a C core (``fmu_src/native_fmus/<name>/*.c``)?"""
    return bool(toolchains.model_sources(name))


def native_sources_of(name):
    """Files whose change makes the native FMU ``name`` stale: its C files and the declarations."""
    return [*toolchains.source_files(name), *(f for f in sources_of(name) if f not in NATIVE_SOURCES)]


def is_native_stale(name, dest):
    """True when the native FMU ``dest/<name>.fmu`` is missing or older than one of its sources."""
    fmu = Path(dest) / f"{name}.fmu"
    if not fmu.exists():
        return True
    built = fmu.stat().st_mtime
    return any(source.stat().st_mtime > built for source in native_sources_of(name))


def native_model_description(name, baked, guid, platforms):
    """The native FMU's ``modelDescription.xml``: the pythonfmu FMU's variables, its own GUID, no Python.

    The same code path as the pythonfmu FMU's (the slave's ``to_xml``, then :func:`annotate`), so
    the variables, value references, units, ranges and start values are the same; the
    capabilities differ only in ``needsExecutionTool="false"``.

    Returns
    -------
    bytes
    """
    cls = slave_class(name)
    with tempfile.TemporaryDirectory(prefix="native_description_") as folder:
        if baked:
            _write_start_values(folder, baked)
        slave = cls(instance_name="modelDescription", resources=folder)
        root = slave.to_xml({**MODEL_OPTIONS, "needsExecutionTool": "false"})
    root.set("guid", guid)
    root.set("generationTool", NATIVE_GENERATOR)
    root.set("description", f"{root.get('description')} (native C, no Python)")
    annotate(root, name, baked)
    sources = ElementTree.Element("SourceFiles")
    for file in [*_native_sources(name), Path(f"{name}_glue.c")]:
        if file.suffix == ".c":
            ElementTree.SubElement(sources, "File", name=file.name)
    co_simulation = root.find("CoSimulation")
    co_simulation.append(sources)
    ElementTree.indent(root)
    return ElementTree.tostring(root, encoding="UTF-8", xml_declaration=True)


def _native_sources(name):
    """The C files and headers shipped in ``sources/`` (all in one folder, as FMI 2.0 lays them out)."""
    sources, headers = toolchains.c_files(toolchains.NATIVE_FMUS / name)
    return [*sources, *headers]


def build_native(names=None, dest=None, params=None, platforms=None):
    """Build the native FMUs (all with a C core by default) into ``dest`` (default ``dist/native``).

    Each ``<name>.fmu`` holds ``binaries/<platform>/<name>.so|.dll`` compiled from the C core,
    the FMI layer (``fmu_src/native_fmus/common``) and a generated glue file, with the
    variables header of :func:`native_header` (the parameter file ``params`` baked in as for
    :func:`build`); ``modelDescription.xml`` (:func:`native_model_description`),
    ``documentation/index.html`` and the C files in ``sources/``.

    Parameters
    ----------
    names : iterable of str, optional
    dest : str or pathlib.Path, optional
        Output folder, created when missing; default :func:`native_fmu_dir`.
    params : str or pathlib.Path, optional
        Parameter file baked into the controller (see :func:`start_values`).
    platforms : iterable of str, optional
        FMI platforms (``toolchains.PLATFORMS``: linux64 and win64 by default).

    Returns
    -------
    list of pathlib.Path

    Raises
    ------
    ValueError
        An unknown FMU or platform, an FMU without a C core, a bad parameter file.
    NativeToolchainError
        A compiler is missing or failed: nothing is written.
    """
    dest = Path(dest) if dest is not None else native_fmu_dir()
    names = [n for n in FMUS if has_native_core(n)] if names is None else list(names)
    unknown = [n for n in names if n not in FMUS]
    if unknown:
        raise ValueError(f"unknown FMU {', '.join(unknown)}; choose from {', '.join(FMUS)}")
    missing = [n for n in names if not has_native_core(n)]
    if missing or not names:
        raise ValueError(f"no native C core for {', '.join(missing) or 'any FMU'} yet "
                         f"(fmu_src/native_fmus/<model>/*.c); build the pythonfmu FMUs with `servo-cosim build`")
    platforms = list(toolchains.PLATFORMS if platforms is None else platforms)
    wrong = [p for p in platforms if p not in toolchains.TOOLCHAINS]
    if wrong or not platforms:
        raise ValueError(f"unknown platform {', '.join(wrong) or '(none given)'}; choose from "
                         f"{', '.join(toolchains.TOOLCHAINS)}")
    for platform in platforms:  # every compiler before anything is built: no half build
        toolchains.TOOLCHAINS[platform].command()
    dest.mkdir(parents=True, exist_ok=True)
    built = []
    for name in names:
        baked = start_values(name, params)
        header = native_header(name, params)
        code = hashlib.sha256(header.encode() + "".join(sorted(platforms)).encode()
                              + b"".join(f.read_bytes() for f in _native_sources(name)))
        guid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"servo-cosim-native:{name}:{code.hexdigest()}"))
        with tempfile.TemporaryDirectory(prefix=".build_native_", dir=dest) as staging:
            generated = Path(staging)
            (generated / f"{name}_variables.h").write_text(header, encoding="utf-8")
            (generated / f"{name}_glue.c").write_text(toolchains.glue_source(name, guid), encoding="utf-8")
            members = {"modelDescription.xml": native_model_description(name, baked, guid, platforms),
                       "documentation/index.html": native_documentation_page(name, baked, platforms).encode()}
            for platform in platforms:
                toolchain = toolchains.TOOLCHAINS[platform]
                binary = generated / f"{name}{toolchain.extension}"
                toolchains.compile_binary(platform, name, generated, binary)
                members[f"binaries/{platform}/{binary.name}"] = binary.read_bytes()
            for file in [*_native_sources(name), generated / f"{name}_variables.h", generated / f"{name}_glue.c"]:
                members[f"sources/{file.name}"] = file.read_bytes()
            fmu = generated / f"{name}.fmu"
            with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
                archive.writestr(zipfile.ZipInfo("resources/"), b"")  # nothing to read; hosts expect the folder
                for member, data in members.items():
                    archive.writestr(member, data)
            os.chmod(fmu, PLAIN_FILE_MODE)
            target = dest / f"{name}.fmu"
            fmu.replace(target)  # whole-file rename: no half-written FMU in dest
        built.append(target)
    return built


def native_documentation_page(name, baked, platforms):
    """The HTML page of the native FMU ``name`` (see ``fmu_src/documentation.py``)."""
    cls = slave_class(name)
    core = cls.core_class(start_parameters(name, baked))
    variables = [(spec, fmi_unit(spec), start_value(core, spec)) for spec in variables_of(name)]
    origin = (baked["source"], baked["sha256"], len(baked["values"])) if baked else None
    return documentation.render_native_page(name, cls, variables, platforms, start_values=origin)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"FMUs to build (default all: {', '.join(FMUS)})")
    parser.add_argument("--fmu-dir", help="output folder (default dist/ in the current directory)")
    parser.add_argument("--params", metavar="FILE", help="parameter file baked into the controller FMU as "
                        "start values (default scenarios/bundled/parameters/identified_default.toml)")
    args = parser.parse_args(argv)
    try:
        for path in build(args.names or None, args.fmu_dir, args.params):
            print(f"built {path}")
    except (ValueError, NativeLayerError) as error:
        parser.error(str(error))


if __name__ == "__main__":
    main()
