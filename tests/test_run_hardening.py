"""`servo-cosim run` as a careless user and a CI runner meet it: partial results marked, one run per folder,
write failures, counts out of range, a malformed reference."""
import errno
import json

import pytest

from servo_cosim.scenarios.cli.main import main
import servo_cosim.scenarios.output.plots as plots
import servo_cosim.scenarios.workflows.run as runner


def _stop_run_early(monkeypatch, name):
    """Make the run ``name`` stop after its first chunk of steps, as Ctrl-C would."""
    real = runner.execute_run

    def execute_run(system, run, dirs, forward_level=1, progress=None, should_stop=None, sink=None):
        stop = (lambda: True) if run == name else should_stop
        return real(system, run, dirs, forward_level, progress, stop, sink)
    monkeypatch.setattr(runner, "execute_run", execute_run)


def test_a_partial_run_gets_no_ratio_and_is_marked_in_the_table(toy_scenario, tmp_path, monkeypatch, capsys):
    _stop_run_early(monkeypatch, "fast")  # "slow", the baseline, runs to its end
    out = tmp_path / "out"
    assert main(["run", str(toy_scenario(stop=100.0)), "--out", str(out), "--jobs", "1", "--no-plots"]) == 130
    captured = capsys.readouterr().out
    slow, fast = json.loads((out / "summary.json").read_text())["runs"]
    assert slow["improvement_over_baseline"] == 1.0
    assert fast["status"] == "interrupted" and 0 < fast["steps_done"] < fast["n_steps"] == 10000
    assert fast["rms_error"] is not None and fast["improvement_over_baseline"] is None
    row = next(line for line in captured.splitlines() if line.startswith("fast "))
    assert row.count("*") == 3 and f"interrupted at step {fast['steps_done']}/10000" in row
    end = fast["steps_done"] * 0.01
    assert (f"* fast: partial (interrupted), errors over t = 0 to {end:.6g} s only ({fast['steps_done']} of 10000 "
            f"steps); no ratio") in captured


def test_a_partial_baseline_gives_no_run_a_ratio(toy_scenario, tmp_path, monkeypatch):
    _stop_run_early(monkeypatch, "slow")
    out = tmp_path / "out"
    assert main(["run", str(toy_scenario(stop=100.0)), "--out", str(out), "--jobs", "1", "--no-plots"]) == 130
    assert [e["improvement_over_baseline"] for e in json.loads((out / "summary.json").read_text())["runs"]] == [
        None, None]


def test_a_diverged_run_is_hatched_and_labelled_partial_in_the_comparison(toy_scenario, tmp_path, monkeypatch):
    drawn, save = {}, plots.save_figure

    def record(figure, path, **options):
        drawn[path.name] = figure.axes
        save(figure, path, **options)
    monkeypatch.setattr(plots, "save_figure", record)
    path = toy_scenario(stop=20.0, extra="parameters = { controller.gain = -5.0 }")  # "fast" diverges
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--jobs", "1"]) == 1
    bars = drawn["comparison.png"][-1]
    labels = [tick.get_text() for tick in bars.get_xticklabels()]
    assert labels == ["slow", "fast\n(partial)"]
    assert [patch.get_hatch() for patch in bars.patches] == [None, "//"]
    notes = [text.get_text() for text in bars.texts]
    assert notes[0] == "x1.0" and notes[1].startswith("diverged, ") and notes[1].endswith("/2000 steps")
    errors = [axis.get_ylabel() for axis in drawn["comparison.png"] if axis.get_ylabel().endswith("e [mrad]")]
    assert errors[1].startswith("fast\ndiverged at ")
