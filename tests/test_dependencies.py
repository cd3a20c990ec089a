"""The dependencies hold: each has a lower bound that was tested.

``tests/oldest-versions.txt`` pins the oldest release of each dependency that
``pyproject.toml`` allows; the suite is run with those pins as well as with the
newest releases (``pip install -c tests/oldest-versions.txt -e ".[test]"``).
"""
from pathlib import Path
import tomllib

from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parent.parent


def dependencies():
    """``pyproject.toml``'s run-time requirements, by project name."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    return {(r := Requirement(line)).name: r for line in project["dependencies"]}


def oldest_pins():
    """``name -> Version`` of ``tests/oldest-versions.txt``."""
    pins = {}
    for line in (ROOT / "tests" / "oldest-versions.txt").read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, pinned = line.partition("==")
            pins[name.strip()] = Version(pinned.strip())
    return pins


def lower_bound(requirement):
    bounds = [Version(s.version) for s in requirement.specifier if s.operator == ">="]
    assert len(bounds) == 1, f"{requirement}: give one lower bound, the oldest release tested"
    return bounds[0]


def test_every_dependency_has_its_lower_bound_pinned_as_the_oldest_tested():
    required, pins = dependencies(), oldest_pins()
    assert set(pins) == set(required)
    for name, requirement in required.items():
        assert pins[name] == lower_bound(requirement), name
        assert requirement.specifier.contains(pins[name]), name

