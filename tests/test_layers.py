"""The project's modules import one way: no cycle, and no import of a layer above.

The layers, bottom to top (``docs/architecture.md#layers``): ``common``
(what the cores share), ``plant``, ``controller`` and ``signals`` (the physics,
the control laws and the table player), ``fmu_src`` (the slaves), ``build_fmus``, then the sub-packages of
``scenarios``: ``language`` (the scenario language), ``engine`` (FMU files, the
master, the C stepping loop), ``output`` (files, figures, SSP), ``workflows``
(run, identify, design, reference), and ``cli`` (the command line) beside
``api`` (the Python API). Every ``import`` statement counts, also one inside a
function, so that hiding a cycle in a function does not hide it from this test.
All of them are modules of the one package ``servo_cosim`` (the repository root,
``pyproject.toml``), imported by that name.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("common", "plant", "controller", "signals", "fmu_src", "scenarios")
#: The folders and modules of the package ``servo_cosim``, by the names a module would import bare.
TOP_LEVEL = PACKAGES + ("build_fmus",)

#: Module prefix -> layer (a module may import its own layer or a lower one).
LAYERS = {
    "servo_cosim.common": 0,
    "servo_cosim.plant": 1,
    "servo_cosim.controller": 1,
    "servo_cosim.signals": 1,
    "servo_cosim.fmu_src": 2,
    "servo_cosim.build_fmus": 3,
    "servo_cosim.scenarios": 4,  # the package itself: the bundled scenarios' folder
    "servo_cosim.scenarios.language": 4,
    "servo_cosim.scenarios.engine": 5,
    "servo_cosim.scenarios.output": 6,
    "servo_cosim.scenarios.workflows": 7,
    "servo_cosim.scenarios.cli": 8,
    "servo_cosim.scenarios.api": 8,  # the Python API, beside the command line
    "servo_cosim": 9,  # the root: the version and the API, imported on first use
}
#: Inside an FMU the slaves import the bundled support module by its own name.
ALIASES = {"core_slave": "servo_cosim.fmu_src.core_slave"}


def project_modules():
    """Dotted module name -> path, for every module of the package ``servo_cosim``."""
    modules = {"servo_cosim": ROOT / "__init__.py", "servo_cosim.build_fmus": ROOT / "build_fmus.py"}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = ["servo_cosim", *path.relative_to(ROOT).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


def imported_names(module, path):
    """Every dotted name an ``import`` statement of the module names, relative imports resolved.

    ``from package import name`` gives ``package.name`` (a module, when
    there is one of that name) and ``package``.
    """
    is_package = path.name == "__init__.py"
    names = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base[:len(base) - node.level + (1 if is_package else 0)]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module
            names += [(stem, f"{stem}.{alias.name}") for alias in node.names]
    return names


def import_graph(modules):
    """Module -> set of project modules it imports (the names resolved to the modules that exist)."""
    graph = {}
    for module, path in modules.items():
        targets = set()
        for entry in imported_names(module, path):
            stem, name = entry if isinstance(entry, tuple) else (entry, entry)
            head = name.split(".")[0]
            name = ALIASES.get(head, head) + name[len(head):]
            if name not in modules:  # `from module import function`: the module
                name = ALIASES.get(stem.split(".")[0], stem.split(".")[0]) + stem[len(stem.split(".")[0]):]
            while name and name not in modules:
                name = name.rpartition(".")[0]
            # a module's own packages are imported before it anyway: not an edge
            if name and name != module and not module.startswith(name + "."):
                targets.add(name)
        graph[module] = targets
    return graph


def find_cycle(graph):
    """One import cycle as a list of modules ``[a, b, ..., a]``, or None."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for target in sorted(graph.get(node, ())):
            if state.get(target) == "open":
                return stack[stack.index(target):] + [target]
            if target not in state:
                cycle = visit(target)
                if cycle:
                    return cycle
        state[node] = "done"
        stack.pop()
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def layer(module):
    """The layer of a module: that of its longest prefix in :data:`LAYERS`."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in LAYERS:
            return LAYERS[".".join(parts[:n])]
    raise KeyError(f"{module} is in no layer; add its package to LAYERS")


def upward_imports(graph):
    """``(importer, imported)`` pairs where a module imports a layer above its own."""
    return sorted((a, b) for a, targets in graph.items() for b in targets if layer(b) > layer(a))


@pytest.fixture(scope="module")
def graph():
    return import_graph(project_modules())


def test_the_graph_sees_the_imports_it_should(graph):
    # a guard against a graph that finds nothing (and so no cycle)
    assert "servo_cosim.scenarios.language.scenario" in graph["servo_cosim.scenarios.engine.master"] | graph["servo_cosim.scenarios.engine.fmus"]
    assert "servo_cosim.fmu_src.core_slave" in graph["servo_cosim.fmu_src.friction_joint_slave"]
    assert "servo_cosim.scenarios.engine.stepping" in graph["servo_cosim.scenarios.engine.master"]  # `from servo_cosim.scenarios.engine import stepping`
    assert "servo_cosim.controller.parameters" in graph["servo_cosim.controller.parameter_file"]  # a relative import


def test_no_import_cycle_among_the_projects_modules(graph):
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))


def test_no_module_imports_a_layer_above_its_own(graph):
    assert upward_imports(graph) == []


def test_build_fmus_imports_nothing_of_scenarios(graph):
    assert not [m for m in graph["servo_cosim.build_fmus"] if m.startswith("servo_cosim.scenarios")]


def bare_imports(modules):
    """``(module, name)`` where a module imports one of ``servo_cosim``'s folders by its bare name."""
    found = []
    for module, path in modules.items():
        for entry in imported_names(module, path):
            name = entry[0] if isinstance(entry, tuple) else entry
            if name and name.split(".")[0] in TOP_LEVEL:
                found.append((module, name))
    return found


def test_every_module_imports_the_package_by_its_one_name():
    # `import plant` would work from the source tree only, and load a second copy of it
    assert bare_imports(project_modules()) == []


def test_a_bare_import_is_found(tmp_path):
    (tmp_path / "m.py").write_text("from plant import FrictionJoint\nimport build_fmus\n")
    assert bare_imports({"servo_cosim.x": tmp_path / "m.py"}) == [("servo_cosim.x", "plant"),
                                                                   ("servo_cosim.x", "build_fmus")]


def test_the_checks_fail_on_a_cycle_and_on_an_upward_import():
    cyclic = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert find_cycle(cyclic) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
    assert upward_imports({"servo_cosim.scenarios.language.scenario": {"servo_cosim.scenarios.engine.master"},
                           "servo_cosim.scenarios.engine.master": {"servo_cosim.scenarios.language.scenario"}}) == \
        [("servo_cosim.scenarios.language.scenario", "servo_cosim.scenarios.engine.master")]
    assert upward_imports({"servo_cosim.build_fmus": {"servo_cosim.scenarios.output.results"}}) == \
        [("servo_cosim.build_fmus", "servo_cosim.scenarios.output.results")]


def test_a_module_outside_every_layer_is_named():
    with pytest.raises(KeyError, match="tools.x is in no layer"):
        layer("tools.x")


def test_the_install_takes_every_package_and_its_data():
    """pyproject's package list and package data cover every sub-package, bundled file and C source."""
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert config["package-dir"] == {"servo_cosim": "."}
    on_disk = {".".join(["servo_cosim", *path.parent.relative_to(ROOT).parts]) for package in PACKAGES
               for path in (ROOT / package).rglob("__init__.py")}
    assert set(config["packages"]) == on_disk | {"servo_cosim"}
    data = config["package-data"]
    for package, suffixes in (("servo_cosim.scenarios", (".toml", ".csv")), ("servo_cosim.scenarios.engine", (".c",)),
                              ("servo_cosim.fmu_src", (".c", ".h")),
                              ("servo_cosim.fmu_src.native_fmus", (".c", ".h"))):
        folder = ROOT.joinpath(*package.split(".")[1:])
        # The files of this package, not of a sub-package with an entry of its own.
        files = {p for p in folder.rglob("*") if p.suffix in suffixes and "__pycache__" not in p.parts
                 and not any((folder / q.parts[0] / "__init__.py").exists()
                             for q in [p.relative_to(folder).parent] if q.parts)}
        covered = {p for pattern in data[package] for p in folder.glob(pattern)}
        assert files and files <= covered, sorted(str(p) for p in files - covered)
