"""The run and comparison figures: errors in mrad on one scale for every run, torque and friction panels,
one comparison panel per run with a reversal close-up."""
from scenarios.cli.main import main
import scenarios.output.plots as plots


def _capture(monkeypatch):
    drawn = {}

    def save(figure, path, **options):
        drawn[path.name] = [(axis.get_ylabel(), axis.get_ylim(), axis.get_title()) for axis in figure.axes]
    monkeypatch.setattr(plots, "save_figure", save)
    return drawn


def test_every_run_figure_has_its_error_in_mrad_on_one_scale(toy_scenario, tmp_path, monkeypatch):
    drawn = _capture(monkeypatch)
    assert main(["run", str(toy_scenario()), "--out", str(tmp_path / "out")]) == 0
    slow, fast = drawn["slow.png"][0], drawn["fast.png"][0]
    assert slow[0].endswith("[mrad]") and slow[1] == fast[1]
    comparison = drawn["comparison.png"]
    errors = [axis for axis in comparison if axis[0].endswith("e [mrad]")]
    assert [axis[0].split("\n")[0] for axis in errors] == ["slow", "fast"]  # one panel per run
    assert errors[0][1] == errors[1][1] == slow[1]
    assert any("close-up: first velocity reversal" in axis[2] for axis in comparison)


def test_a_run_figure_draws_the_torque_and_the_true_friction_against_its_estimate(tmp_path, monkeypatch):
    drawn = _capture(monkeypatch)
    assert main(["run", "step", "--out", str(tmp_path / "out"), "--stop-time", "0.3",
                 "--runs", "pd_only,fuzzy_observer"]) == 0
    titles = [axis[2] for axis in drawn["fuzzy_observer.png"]]
    assert "(c) control torque" in titles and "(d) true friction torque and its estimate" in titles
