"""The Python API (scenarios/api.py): the examples of docs/api.md run as written, and what they stand on.

The examples are the ``python`` code blocks of the page, run in order in one
namespace from an empty folder, so a page that drifts from the code fails here.
"""
import json
import re
from pathlib import Path

import numpy as np
import pytest

from servo_cosim.scenarios.api import ScenarioError, check, run, sweep
from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.output.results import read_csv

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "api.md"


def code_blocks():
    """The ``python`` code blocks of docs/api.md, in page order."""
    return re.findall(r"^```python\n(.*?)^```$", PAGE.read_text(encoding="utf-8"), re.S | re.M)


def examples():
    """The examples that run as they stand: every block but a pytest file (``# test_....py``; tests/test_check.py)."""
    return [block for block in code_blocks() if not re.match(r"# test_\w+\.py\n", block)]


def test_the_page_has_an_example_of_every_function():
    code = "\n".join(examples())
    for function in ("run(", "check(", "sweep(", "build("):
        assert function in code, f"docs/api.md shows no call of {function[:-1]}"


def test_the_examples_of_the_page_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = {}
    for number, block in enumerate(examples(), start=1):
        try:
            exec(compile(block, f"docs/api.md, example {number}", "exec"), namespace)
        except Exception as error:
            raise AssertionError(f"example {number} of docs/api.md fails: {error!r}\n{block}") from error
    assert (tmp_path / "results" / "soft" / "summary.json").is_file()  # written where the example says


def test_trajectories_and_files_are_those_of_the_command_line(toy_scenario, tmp_path):
    path = toy_scenario()
    assert main(["run", str(path), "--out", str(tmp_path / "cli"), "--jobs", "1", "--no-plots"]) == 0
    result = run(path, out=tmp_path / "api", plots=False)
    assert list(result) == ["slow", "fast"] and result.ok
    for name in result:  # the CSVs written from memory equal the streamed ones, byte for byte
        assert (tmp_path / "api" / f"{name}.csv").read_bytes() == (tmp_path / "cli" / f"{name}.csv").read_bytes()
    cli, api = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("cli", "api"))
    timings = ("wall_time", "cpu_time")
    strip = lambda s: {**s, "wall_time": None, "runs": [{k: v for k, v in e.items() if k not in timings}
                                                         for e in s["runs"]]}
    assert strip(cli) == strip(api)
    fast = result["fast"]
    columns, data = read_csv(tmp_path / "cli" / "fast.csv")
    assert np.allclose(fast.time, data[:, 0], rtol=1e-11, atol=0)
    assert np.allclose(fast["plant.y"], data[:, columns.index("plant.y")], rtol=1e-11, atol=1e-12)
    assert fast.units["time"] == "s" and set(fast.units) == set(columns)
    assert fast.metrics == {k: cli["runs"][1][k] for k in fast.metrics}
    assert result["slow"].metrics["improvement_over_baseline"] == 1.0


def test_a_run_kept_in_memory_writes_nothing(toy_scenario, tmp_path, monkeypatch):
    path = toy_scenario()
    monkeypatch.chdir(tmp_path)
    before = sorted(tmp_path.rglob("*"))
    result = run(path, runs="fast", stop_time=0.5)
    assert list(result) == ["fast"] and result.summary is None and result.out is None
    assert len(result["fast"].time) == 51 and result["fast"].time[-1] == pytest.approx(0.5)
    assert sorted(tmp_path.rglob("*")) == before


def test_a_failed_run_is_in_the_result_with_its_rows_up_to_the_failure(toy_scenario):
    result = run(toy_scenario(extra="parameters = { plant.fail_mode = 2, plant.fail_time = 0.5 }"))
    assert not result.ok and result["slow"].ok
    failed = result["fast"]
    assert failed.status == "failed" and "fmi2Discard" in failed.message
    assert failed.metrics["rms_error"] is None and failed.time[-1] == pytest.approx(0.5)


@pytest.mark.parametrize("call, expected", [
    (lambda: run("papr"), "unknown scenario 'papr' (did you mean 'paper'?)"),
    (lambda: run("paper", runs=["pd_onyl"]), "runs: no run named 'pd_onyl' (did you mean 'pd_only'?)"),
    (lambda: run("paper", settings={"plant.sigm0": 1.0}), "has no parameter or input 'sigm0' (did you mean 'sigma0'?)"),
    (lambda: run("paper", settings=["plant.sigma0=1.0"]), "settings: expected a mapping"),
    (lambda: run("paper", stop_time=-1.0), "experiment"),
    (lambda: check("step", reference="missing_ref.csv"), "no reference file missing_ref.csv; give the path"),
    (lambda: check("step", rtol=-1.0), "rtol: expected a tolerance >= 0"),
    (lambda: sweep("robustness", dask="not an address"), "--dask: 'not an address' is no Dask address"),
    (lambda: sweep("no_such_study"), "no such study file"),
])
def test_a_mistake_raises_a_scenario_error_with_its_fix(call, expected, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ScenarioError) as raised:
        call()
    assert expected in str(raised.value)
    # nothing written, but the FMUs a check of the names needs, built into the default folder dist/
    assert [p for p in tmp_path.rglob("*") if p.is_file() and p.relative_to(tmp_path).parts[0] != "dist"] == []


def test_a_check_that_fails_names_the_variables(tmp_path):
    verdict = check("step", rtol=0.0, atol=0.0, settings={"plant.sigma0": 490.0})
    assert not verdict and verdict.mismatches
    assert all("outside the band (rtol 0, atol 0)" in line for line in verdict.mismatches)
    assert verdict.report() == "\n".join(verdict.mismatches)
