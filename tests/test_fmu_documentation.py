"""The FMUs' HTML pages: present, complete, faithful to modelDescription.xml, and escaped.

The FMUs are built into a temporary folder (``dist/`` is left alone), so the
page written next to them (``<dest>/documentation/<name>.html``) is checked
too. The page is parsed, not searched for strings: a variable, a unit or a
description that goes missing from it, or differs from the model
description, fails the comparison.
"""
import hashlib
import subprocess
import sys
import textwrap
import zipfile
from dataclasses import dataclass
from html.parser import HTMLParser
from xml.etree import ElementTree

import pytest

from servo_cosim import build_fmus
from servo_cosim.fmu_src import documentation, native_layer
from servo_cosim.fmu_src.core_slave import VariableSpec

NAMES = list(build_fmus.FMUS)


class Page(HTMLParser):
    """The parts of a page the tests read: table rows by table id, text by element id."""

    def __init__(self, text):
        super().__init__(convert_charrefs=True)
        self.tables = {}  # table id -> list of rows (lists of cell texts)
        self.text = {}  # element id -> its text
        self._table = None
        self._row = self._cell = None
        self._open = []  # (tag, id) of the open elements
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "table":
            self._table = self.tables.setdefault(attrs.get("id"), [])
        elif tag == "tr" and self._table is not None:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []
        self._open.append((tag, attrs.get("id")))
        if attrs.get("id"):
            self.text.setdefault(attrs["id"], "")

    def handle_endtag(self, tag):
        while self._open:
            open_tag, _ = self._open.pop()
            if open_tag == tag:
                break
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self._table.append(self._row)
            self._row = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        for _, element_id in self._open:
            if element_id:
                self.text[element_id] += data

    def variables(self):
        """{name: (causality, type, unit, start, description)} of the variables table."""
        header, *rows = self.tables["variables"]
        assert header == ["name", "causality", "type", "unit", "start", "min", "max", "description"]
        return {name: (causality, type_name, unit, float(start) if start else None, description)
                for name, causality, type_name, unit, start, _, _, description in rows}

    def ranges(self):
        """{name: (min text, max text)} of the variables table."""
        header, *rows = self.tables["variables"]
        return {row[0]: (row[5], row[6]) for row in rows}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The folder the three FMUs were built into."""
    dest = tmp_path_factory.mktemp("documented_fmus")
    build_fmus.build(dest=dest)
    return dest


def read_member(fmu, member):
    with zipfile.ZipFile(fmu) as archive:
        return archive.read(member)


def model_variables(fmu):
    """{name: (causality, type, unit, start, description)} from the FMU's modelDescription.xml."""
    root = ElementTree.fromstring(read_member(fmu, "modelDescription.xml"))
    out = {}
    for variable in root.find("ModelVariables"):
        typed = next(child for child in variable if child.tag in ("Real", "Integer", "Boolean", "String"))
        start = typed.get("start")
        out[variable.get("name")] = (variable.get("causality"), typed.tag, typed.get("unit") or "",
                                     float(start) if start is not None else None,
                                     variable.get("description") or "")
    return out


@pytest.mark.parametrize("name", NAMES)
def test_page_is_inside_the_fmu_and_next_to_it(built, name):
    inside = read_member(built / f"{name}.fmu", documentation.PAGE)
    beside = build_fmus.page_path(name, built)
    assert beside == built / "documentation" / f"{name}.html"
    assert beside.read_bytes() == inside
    assert inside.decode("utf-8").startswith("<!DOCTYPE html>")


@pytest.mark.parametrize("name", NAMES)
def test_page_lists_every_variable_as_the_model_description_does(built, name):
    fmu = built / f"{name}.fmu"
    listed = Page(read_member(fmu, documentation.PAGE).decode("utf-8")).variables()
    declared = model_variables(fmu)
    assert len(declared) == len(build_fmus.variables_of(name))
    assert set(listed) == set(declared)
    for variable, (causality, type_name, unit, start, description) in declared.items():
        assert listed[variable][:3] == (causality, type_name, unit), variable
        assert listed[variable][4] == description, variable
        # both the exact value (build_fmus rewrites pythonfmu's 16 significant digits)
        assert listed[variable][3] == start, variable


@pytest.mark.parametrize("name", NAMES)
def test_page_lists_every_port_as_the_model_description_does(built, name):
    fmu = built / f"{name}.fmu"
    header, *rows = Page(read_member(fmu, documentation.PAGE).decode("utf-8")).tables["ports"]
    assert header == ["port", "causality", "unit", "description"]
    declared = [(variable, causality, unit, description)
                for variable, (causality, _, unit, _, description) in model_variables(fmu).items()
                if causality in ("input", "output")]
    assert [tuple(row) for row in rows] == declared  # every port, in value-reference order
    core = build_fmus.slave_class(name).core_class
    assert [row[0] for row in rows] == [port[0] for port in core.INPUTS + core.OUTPUTS]


def test_joint_page_lists_the_velocity_reading(built):
    rows = Page(read_member(built / "FrictionJoint.fmu", documentation.PAGE).decode("utf-8")).tables["ports"]
    assert ["qd_measured", "output", "rad/s", "Velocity reading: qd plus velocity noise"] in rows


@pytest.mark.parametrize("name", NAMES)
def test_page_states_the_python_it_needs(built, name):
    fmu = built / f"{name}.fmu"
    page = Page(read_member(fmu, documentation.PAGE).decode("utf-8"))
    assert page.text["python-versions"] == native_layer.supported_python()
    assert read_member(fmu, native_layer.VERSION_FILE).decode() == native_layer.supported_python() + "\n"
    assert page.text["python-tested"] == ", ".join(native_layer.TESTED_PYTHONS)
    assert page.text["platform"] == native_layer.PLATFORM
    text = read_member(fmu, documentation.PAGE).decode("utf-8")
    assert native_layer.PYTHON_VARIABLE in text and "libpython3.N.so.1.0" in text


def test_controller_page_names_the_baked_parameter_set(built):
    page = Page(read_member(built / "FuzzyFrictionController.fmu", documentation.PAGE).decode("utf-8"))
    assert page.text["parameter-file"] == build_fmus.DEFAULT_PARAMETER_FILE.name
    assert page.text["parameter-file-sha256"] == hashlib.sha256(
        build_fmus.DEFAULT_PARAMETER_FILE.read_bytes()).hexdigest()
    plain = Page(read_member(built / "FrictionJoint.fmu", documentation.PAGE).decode("utf-8"))
    assert "parameter-file" not in plain.text


@pytest.mark.parametrize("name", NAMES)
def test_page_states_the_pythonfmu_version_and_step_size(built, name):
    import pythonfmu

    fmu = built / f"{name}.fmu"
    page = Page(read_member(fmu, documentation.PAGE).decode("utf-8"))
    root = ElementTree.fromstring(read_member(fmu, "modelDescription.xml"))
    assert page.text["pythonfmu-version"] == pythonfmu.__version__
    assert root.get("generationTool") == f"PythonFMU {pythonfmu.__version__}"
    assert float(page.text["step-size"]) == float(root.find("DefaultExperiment").get("stepSize")) == 1e-3


def test_controller_page_states_the_sampling_contract(built):
    text = read_member(built / "FuzzyFrictionController.fmu", documentation.PAGE).decode("utf-8")
    assert ("<code>doStep(t, h)</code> samples the inputs at <code>t</code> and afterwards "
            "<code>tau</code> is the torque to hold over <code>[t, t + h]</code>") in text
    assert "keep the step at 1 ms or below" in text


def test_a_missing_page_makes_the_fmu_stale(built):
    name = "ReferenceTrajectory"
    assert not build_fmus.is_stale(name, built)
    page = build_fmus.page_path(name, built)
    kept = page.read_bytes()
    page.unlink()
    try:
        assert build_fmus.is_stale(name, built)
    finally:
        page.write_bytes(kept)


@dataclass
class _FakeExperiment:
    start_time: float = 0.0
    stop_time: float = 1.0
    step_size: float = 1e-3


class _FakeCore:
    """A <core> & "friends" summary."""

    MAX_COMMUNICATION_STEP = 1.0


class _FakeSlave:
    """Slave <b>docstring</b> & more."""

    core_class = _FakeCore
    description = 'Describes <script>alert("x")</script> & co'
    default_experiment = _FakeExperiment()


def test_page_escapes_every_text():
    hostile = '<script>alert("x")</script> & <b>'
    spec = VariableSpec("x<1>", "input", "Real", "N.m", hostile, "x", start=0.5)
    text = documentation.render_page("Fake<Model>", _FakeSlave, "FMU ``<fake>``.\n\nPorts & <timing>.",
                                     [(spec, "N.m", 0.5)], "3.9+", ("<py>",), "<VAR>", "0.7.0", "_pythonfmu.so",
                                     start_values=("<file>.toml", "<sha>", 3))
    assert "<script>" not in text and "<b>" not in text and "<fake>" not in text and "<py>" not in text
    assert "<VAR>" not in text and "<file>" not in text
    page = Page(text)
    assert page.variables() == {"x<1>": ("input", "Real", "N.m", 0.5, hostile)}
    assert page.tables["ports"][1:] == [["x<1>", "input", "N.m", hostile]]  # from the variables, not the docstring
    assert page.text["python-tested"] == "<py>" and page.text["parameter-file"] == "<file>.toml"
    assert "<code>&lt;fake&gt;</code>" in text  # a docstring literal stays a literal


@pytest.mark.parametrize("name", NAMES)
def test_fmu_python_code_needs_no_third_party_package(built, name, tmp_path):
    """What the page says: the slave runs on the standard library and the bundled resources/ alone."""
    with zipfile.ZipFile(built / f"{name}.fmu") as archive:
        archive.extractall(tmp_path)
    resources = tmp_path / "resources"
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(resources)!r})
        module = __import__(open({str(resources / "slavemodule.txt")!r}).read().strip())
        slave = module.{name}(instance_name="bare", resources={str(resources)!r})
        slave.setup_experiment(0.0, None, None)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        slave.do_step(0.0, 1e-3)
        refused = [m.msg for m in slave.log_queue if int(m.status) >= 3]  # a slave reports errors by logging
        assert not refused, refused
        assert slave._initialized
        third_party = sorted(m for m in sys.modules if m.split(".")[0] in ("numpy", "scipy", "fmpy"))
        assert not third_party, third_party
        print("ok")
    """)
    # -I: no PYTHONPATH, no user site; -S: no site-packages at all
    result = subprocess.run([sys.executable, "-I", "-S", "-c", script], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"
