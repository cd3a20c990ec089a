"""common/: what the plant and controller cores share, defined once.

The Stribeck level both cores evaluate, the parameter metadata helper and range
check both parameter classes use, the named state layout, and the build's rewrite of
the cores' imports of ``common`` inside an FMU.
"""
import ast
import math
import re
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path

import pytest

import servo_cosim.controller.laws
import servo_cosim.controller.parameters
import servo_cosim.plant.friction
import servo_cosim.plant.parameters
from servo_cosim.common.declarations import meta, range_problem
from servo_cosim.common.state import Field, StateLayout
from servo_cosim.common.stribeck import stribeck_level, stribeck_level_and_slope
from servo_cosim.fmu_src.namespace import relative_imports

ROOT = Path(__file__).resolve().parent.parent
LEVELS = (0.015, 0.06, 0.02, 0.08, 0.02, 2.0)


def test_both_cores_use_the_one_stribeck_level_and_metadata_helper():
    assert servo_cosim.plant.friction.stribeck_level is servo_cosim.controller.laws.stribeck_level is stribeck_level
    assert servo_cosim.plant.friction.stribeck_level_and_slope is stribeck_level_and_slope
    assert servo_cosim.plant.parameters._meta is servo_cosim.controller.parameters._meta is meta
    assert servo_cosim.controller.parameters.range_problem is range_problem


def test_no_core_module_writes_the_stribeck_curve_again():
    """Outside common/stribeck.py no core module spells out exp(-(v / vs)^delta) but the
    controller's sampled core (controller/modes/stribeck.py: it multiplies by 1 / vs, once computed,
    which gives other bits than the division of common/stribeck.py); the plant's inlined kernels (integrator.py, and friction.py's
    one-sided variant for the static law) form exp(-x) of a power computed beforehand."""
    allowed = {"controller/modes/stribeck.py"}
    found = []
    for package in ("plant", "controller"):
        for path in sorted((ROOT / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                name = getattr(node, "func", None)
                name = getattr(name, "attr", None) or getattr(name, "id", None)
                if (isinstance(node, ast.Call) and name == "exp" and node.args
                        and isinstance(node.args[0], ast.UnaryOp) and isinstance(node.args[0].operand, ast.BinOp)
                        and isinstance(node.args[0].operand.op, ast.Pow)):
                    found.append(path.relative_to(ROOT).as_posix())
    assert set(found) <= allowed, found


@pytest.mark.parametrize("v", [-1.0, -0.02, -1e-3, -0.0, 0.0, 1e-3, 0.02, 0.5])
def test_the_stribeck_level_and_its_slope(v):
    fc, fs = (0.015, 0.06) if v >= 0.0 else (0.02, 0.08)
    g = stribeck_level(v, *LEVELS)
    assert g == pytest.approx(fc + (fs - fc) * math.exp(-(abs(v) / 0.02) ** 2.0), rel=1e-15)
    level, slope = stribeck_level_and_slope(v, *LEVELS)
    assert level == g
    if v != 0.0:
        dv = 1e-7 * max(abs(v), 1e-3)
        numeric = (stribeck_level(v + dv, *LEVELS) - stribeck_level(v - dv, *LEVELS)) / (2 * dv)
        assert slope == pytest.approx(numeric, rel=1e-5, abs=1e-9)
    else:
        assert slope == 0.0


@dataclass
class _Example:
    gain: float = field(default=1.0, metadata=meta("1", "a gain", low=0.0, low_open=True))
    count: int = field(default=2, metadata=meta("1", "a count", low=1, high=4))
    level: float = field(default=0.5, metadata=meta("N.m", "a level", low=0.0, high=1.0, rule="must be in [0, 1] N.m"))
    free: float = field(default=0.0, metadata=meta("rad", "no range", 3))


def test_meta_and_the_range_check():
    f = {x.name: x for x in fields(_Example)}
    assert f["free"].metadata == {"unit": "rad", "description": "no range", "size": 3}
    assert f["gain"].metadata == {"unit": "1", "description": "a gain", "min": 0.0, "min_open": True}
    assert range_problem(f["gain"], 1e-300) is None and range_problem(f["gain"], 0.0) == "> 0"
    assert range_problem(f["count"], 4) is None and range_problem(f["count"], 5) == "1..4"
    assert range_problem(f["level"], 1.5) == "must be in [0, 1] N.m"
    assert range_problem(f["free"], -1e9) is None


LAYOUT = StateLayout("Thing", 7, (Field("mode", int), Field("x"), Field("flags", bool, 2), Field("raw", None, 2)))


def test_a_state_layout_packs_and_unpacks_by_name():
    values = {"mode": 3, "x": 1.5, "flags": [True, False], "raw": [4, 0.25]}
    state = LAYOUT.pack(values)
    assert state == (7, 3, 1.5, True, False, 4, 0.25) and len(state) == LAYOUT.length
    assert LAYOUT.unpack(list(state)) == values
    assert isinstance(LAYOUT.unpack((7, 3, 2, True, False, 4, 0.25))["x"], float)  # JSON may give an int


@pytest.mark.parametrize("state, fragment", [
    ((6, 3, 1.5, True, False, 4, 0.25), "not a Thing state of layout version 7"),
    ((True, 3, 1.5, True, False, 4, 0.25), "not a Thing state of layout version 7"),
    ((), "version 7 (empty)"),
    ((7, 3, 1.5, True, False, 4), "has 7 entries (mode, x, flags, raw), this one 6"),
    ((7, 3, 1.5, True, False, 4, 0.25, 0.0), "this one 8"),
    ((7, 3.0, 1.5, True, False, 4, 0.25), "field mode = 3.0 is not an integer"),
    ((7, 3, math.nan, True, False, 4, 0.25), "field x = nan is not a finite number"),
    ((7, 3, 1.5, True, 0, 4, 0.25), "field flags[2] = 0 is not true or false"),
    ((7, 3, 1.5, True, False, "4", 0.25), "field raw[1] = '4' is not a finite number"),
    ((7, 4, 1.5, True, False, 4, 0.25), "a Thing state with mode = 4 given to one with mode = 3"),
])
def test_a_state_layout_refuses_a_foreign_or_damaged_state_naming_the_problem(state, fragment):
    with pytest.raises(ValueError, match=re.escape(fragment)):
        LAYOUT.unpack(state, expect={"mode": 3})


def test_a_state_layout_names_each_field_once_and_packs_whole_lists():
    with pytest.raises(ValueError, match="names a field twice"):
        StateLayout("Thing", 1, (Field("x"), Field("x")))
    with pytest.raises(ValueError, match="field flags has 3 entries, the layout 2"):
        LAYOUT.pack({"mode": 3, "x": 1.5, "flags": [True, False, True], "raw": [4, 0.25]})


def test_the_cores_import_the_project_relatively():
    # inside an FMU the cores and common sit in a package of that build's own (fmu_src/namespace.py):
    # an absolute `from servo_cosim.common import ...` would reach for the host's installation
    absolute = []
    for core in ("common", "plant", "controller", "signals"):
        for path in sorted((ROOT / core).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and not node.level and \
                        node.module.split(".")[0] in ("servo_cosim", "common", "plant", "controller", "signals"):
                    absolute.append(f"{path.relative_to(ROOT)}: from {node.module}")
    assert absolute == []


def test_inside_an_fmu_the_slave_scripts_imports_become_relative():
    source = "from core_slave import CoreSlave\nfrom servo_cosim.plant import FrictionJoint\nfrom plantx import y\n"
    assert relative_imports(source, ["core_slave", "plant"]) == (
        "from .core_slave import CoreSlave\nfrom .plant import FrictionJoint\nfrom plantx import y\n")
    with pytest.raises(ValueError, match="imports plant with a plain `import`"):
        relative_imports("import servo_cosim.plant\n", ["core_slave", "plant"])


def test_common_imports_only_the_standard_library():
    for path in sorted((ROOT / "common").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                names = [node.module]
            else:
                continue
            assert all(name.split(".")[0] in sys.stdlib_module_names for name in names), (path, names)
