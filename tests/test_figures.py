"""Every figure the tool draws, drawn with the plots on and written as a PNG.

An upstream change to matplotlib (a keyword renamed or removed) then fails
here, not at the end of a user's study. Where each figure is drawn:

* ``servo-cosim run``: ``<run>.png`` and ``comparison.png``, here and in
  ``tests/test_cli_run.py``;
* ``servo-cosim check``: ``<name>_check.png``, ``tests/test_check.py``;
* ``servo-cosim identify``: ``presliding.png``, ``stribeck.png``, ``tests/test_identify.py``;
* ``servo-cosim design``: ``damping_low_velocity.png``, ``damping_high_velocity.png``,
  ``schedule.png``, ``tests/test_design.py``;
* ``servo-cosim plot`` and ``compare``: the redrawn run figures, ``plot.png`` and the overlays,
  ``tests/test_result_files.py``;
* ``servo-cosim sweep``: ``ratio_conditions.png``, ``ratio_<axis>.png``,
  ``heatmap_<run>.png`` and ``ratio_box.png`` (one study of each shape), here.

:data:`DRAWN_BY` names the test of each drawing function, and
:func:`test_every_drawing_function_has_a_test_that_draws_it` fails on a new one
without a test.
"""
import ast
import importlib
import json
from pathlib import Path

import pytest

from servo_cosim.scenarios.cli.main import main
import servo_cosim.scenarios.output.plots as plots
import servo_cosim.scenarios.output.study_figures as study_figures

ROOT = Path(__file__).resolve().parent.parent
PNG = b"\x89PNG\r\n\x1a\n"

#: ``module:function`` that writes a figure -> ``tests/module.py::test`` that draws it with the plots on.
DRAWN_BY = {
    "servo_cosim.scenarios.output.plots:plot_run": "tests/test_cli_run.py::test_run_writes_csv_summary_and_figures",
    "servo_cosim.scenarios.output.plots:plot_comparison": "tests/test_cli_run.py::test_run_writes_csv_summary_and_figures",
    "servo_cosim.scenarios.output.check_plot:write_check_figure":
        "tests/test_check.py::test_update_then_check_passes_and_a_moved_value_fails_naming_variable_and_time",
    "servo_cosim.scenarios.workflows.identify.plots:plot_presliding":
        "tests/test_identify.py::test_identify_command_on_the_default_plant_is_within_5_percent",
    "servo_cosim.scenarios.workflows.identify.plots:plot_stribeck":
        "tests/test_identify.py::test_identify_command_on_the_default_plant_is_within_5_percent",
    "servo_cosim.scenarios.workflows.design.plots:plot_damping_maps":
        "tests/test_design.py::test_design_command_writes_the_schedule_and_accepts_it_back",
    "servo_cosim.scenarios.workflows.design.plots:plot_schedule":
        "tests/test_design.py::test_design_command_writes_the_schedule_and_accepts_it_back",
    "servo_cosim.scenarios.output.study_figures:write_study_figures":
        "tests/test_figures.py::test_a_study_with_samples_and_three_axes_exits_0_with_its_box_plot",
    "servo_cosim.scenarios.output.study_figures:_conditions_figure":
        "tests/test_figures.py::test_a_study_of_conditions_draws_a_bar_per_condition_and_run",
    "servo_cosim.scenarios.output.plots:plot_variables":
        "tests/test_result_files.py::test_plot_redraws_the_figures_and_draws_variables",
    "servo_cosim.scenarios.output.compare_plot:write_compare_figure":
        "tests/test_result_files.py::test_compare_a_folder_with_itself_is_equal",
}

#: The short study of the sweep figures: the bundled ``step`` scenario cut to 0.25 s (the step is at 0.2 s), two runs.
STUDY_HEAD = """
description = "{description}"
scenario = "step"
runs = ["fuzzy_observer", "lugre_observer"]
stop = 0.25
"""
FRICTION_AXIS = """
[[axes]]
name = "friction"
variables = ["plant.Fc_pos", "plant.Fs_pos"]
values = [0.9, 1.1]
relative = true
"""
NOISE_AXIS = """
[[axes]]
name = "noise"
variables = ["plant.position_noise_std"]
values = [0.0, 1e-5]
"""
SIGMA0_AXIS = """
[[axes]]
name = "sigma0"
variables = ["plant.sigma0"]
values = [0.5, 2.0]
relative = true
"""
SAMPLES = """
[samples]
count = 2
seed = 3
[[samples.variables]]
variable = "plant.J"
distribution = "uniform"
low = 0.9
high = 1.1
relative = true
"""
CONDITIONS = """
[[conditions]]
name = "nominal"
[[conditions]]
name = "soft bristles"
scale = { "plant.sigma0" = 0.5 }
[[conditions]]
name = "Dahl plant"
values = { "plant.friction_model" = 2 }
"""


def _capture(monkeypatch, module):
    """Record each figure's axes (label, limits, title, tick labels) and still write it."""
    drawn, save = {}, module.save_figure

    def record(figure, path, **options):
        drawn[path.name] = [{"ylabel": axis.get_ylabel(), "ylim": axis.get_ylim(), "title": axis.get_title(),
                             "xticks": [t.get_text() for t in axis.get_xticklabels()],
                             "yticks": [t.get_text() for t in axis.get_yticklabels()]}
                            for axis in figure.axes]
        save(figure, path, **options)
    monkeypatch.setattr(module, "save_figure", record)
    return drawn


def _sweep(tmp_path, name, *parts):
    study = tmp_path / f"{name}.toml"
    study.write_text(STUDY_HEAD.format(description=name) + "".join(parts))
    out = tmp_path / name
    status = main(["sweep", str(study), "--out", str(out), "--jobs", "1"])
    return status, out, json.loads((out / "study.json").read_text())


def _pngs(out, names):
    for name in names:
        assert (out / name).read_bytes()[:8] == PNG, name


def test_a_study_with_samples_and_three_axes_exits_0_with_its_box_plot(tmp_path, monkeypatch):
    drawn = _capture(monkeypatch, study_figures)
    status, out, summary = _sweep(tmp_path, "three_axes", FRICTION_AXIS, NOISE_AXIS, SIGMA0_AXIS, SAMPLES)
    assert status == 0
    assert summary["figures"] == ["ratio_box.png"]  # more than two axes: the box plot only
    _pngs(out, summary["figures"])
    box, = drawn["ratio_box.png"]
    assert box["xticks"] == ["fuzzy_observer", "lugre_observer"]  # one box per run, named
    assert box["title"] == "three_axes: 16 cases" and box["ylabel"] == "RMS(pd_only) / RMS(run)"


def test_a_one_axis_study_with_samples_draws_its_median_line_and_the_box_plot(tmp_path, monkeypatch):
    drawn = _capture(monkeypatch, study_figures)
    status, out, summary = _sweep(tmp_path, "one_axis", FRICTION_AXIS, SAMPLES)
    assert status == 0
    assert summary["figures"] == ["ratio_friction.png", "ratio_box.png"]
    _pngs(out, summary["figures"])
    line, = drawn["ratio_friction.png"]
    assert line["title"] == "one_axis: friction (median, band min-max of the samples)"


def test_a_two_axis_study_draws_a_heatmap_per_run(tmp_path, monkeypatch):
    drawn = _capture(monkeypatch, study_figures)
    status, out, summary = _sweep(tmp_path, "two_axes", FRICTION_AXIS, NOISE_AXIS)
    assert status == 0
    assert summary["figures"] == ["heatmap_fuzzy_observer.png", "heatmap_lugre_observer.png"]
    _pngs(out, summary["figures"])
    heatmap = drawn["heatmap_fuzzy_observer.png"][0]
    assert heatmap["xticks"] == ["0.9", "1.1"] and heatmap["yticks"] == ["0", "1e-05"]


def test_a_study_of_conditions_draws_a_bar_per_condition_and_run(tmp_path, monkeypatch):
    drawn = _capture(monkeypatch, study_figures)
    status, out, summary = _sweep(tmp_path, "conditions", CONDITIONS)
    assert status == 0
    assert summary["figures"] == ["ratio_conditions.png"]
    _pngs(out, summary["figures"])
    bars = drawn["ratio_conditions.png"][0]
    assert bars["yticks"] == ["nominal", "soft bristles", "Dahl plant"]


def test_every_run_figure_has_its_error_in_mrad_on_one_scale(toy_scenario, tmp_path, monkeypatch):
    drawn = _capture(monkeypatch, plots)
    out = tmp_path / "out"
    assert main(["run", str(toy_scenario()), "--out", str(out)]) == 0
    _pngs(out, ["slow.png", "fast.png", "comparison.png"])
    slow, fast = drawn["slow.png"][0], drawn["fast.png"][0]
    assert slow["ylabel"].endswith("[mrad]") and slow["ylim"] == fast["ylim"]
    comparison = drawn["comparison.png"]
    errors = [axis for axis in comparison if axis["ylabel"].endswith("e [mrad]")]
    assert [axis["ylabel"].split("\n")[0] for axis in errors] == ["slow", "fast"]  # one panel per run
    assert errors[0]["ylim"] == errors[1]["ylim"] == slow["ylim"]
    assert any("close-up: first velocity reversal" in axis["title"] for axis in comparison)


def test_a_run_figure_draws_the_torque_and_the_true_friction_against_its_estimate(tmp_path, monkeypatch):
    drawn = _capture(monkeypatch, plots)
    out = tmp_path / "out"
    assert main(["run", "step", "--out", str(out), "--stop-time", "0.3", "--runs", "pd_only,fuzzy_observer"]) == 0
    _pngs(out, ["fuzzy_observer.png"])
    titles = [axis["title"] for axis in drawn["fuzzy_observer.png"]]
    assert "(c) control torque" in titles and "(d) true friction torque and its estimate" in titles


def _drawing_functions():
    """``module:function`` of every function in ``scenarios/`` that calls ``save_figure``."""
    found = set()
    for path in sorted((ROOT / "scenarios").rglob("*.py")):
        module = ".".join(["servo_cosim", *path.relative_to(ROOT).with_suffix("").parts])
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef) and node.name != "save_figure" and any(
                    isinstance(call, ast.Call) and getattr(call.func, "id", None) == "save_figure"
                    for call in ast.walk(node)):
                found.add(f"{module}:{node.name}")
    return found


def test_every_drawing_function_has_a_test_that_draws_it():
    assert _drawing_functions() == set(DRAWN_BY), "a figure without a test: add it to DRAWN_BY and draw it"
    for test in set(DRAWN_BY.values()):
        path, name = test.split("::")
        module = importlib.import_module(Path(path).with_suffix("").as_posix().replace("/", "."))
        assert callable(getattr(module, name, None)), f"{test} does not exist"
