"""``servo-cosim check`` and the scenario test of docs/api.md#a-test-of-your-own-scenario.

A user's own scenario with user-built FMUs (the toy loop of conftest.py) in a folder outside the
repository: the reference is written with ``--update``, the check passes, a reference value moved
beyond its tolerance fails with exit 1 naming the variable and the time, and the pytest file of
docs/api.md, copied out of the page, passes and fails when the FMU's behaviour changes.
"""
from pathlib import Path
import re
import shutil
import subprocess
import sys
import textwrap

import pytest

from conftest import TOY_SOURCES, toy_scenario_text
from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.output.results import read_csv, write_csv

ROOT = Path(__file__).resolve().parent.parent


def user_folder(tmp_path, toy_fmus):
    """A folder with the user's FMUs (copied in, named relatively) and my_scenario.toml."""
    folder = tmp_path / "user"
    folder.mkdir()
    fmus = {}
    for model, path in toy_fmus.items():
        shutil.copy(path, folder / path.name)
        fmus[model] = path.name
    (folder / "my_scenario.toml").write_text(toy_scenario_text(fmus) + "\n[check]\nstop = 0.5\n")
    return folder


def test_update_then_check_passes_and_a_moved_value_fails_naming_variable_and_time(tmp_path, toy_fmus, capsys):
    folder = user_folder(tmp_path, toy_fmus)
    scenario = folder / "my_scenario.toml"
    assert main(["check", str(scenario)]) == 2  # no reference yet: says how to write one
    assert "--update" in capsys.readouterr().err
    elsewhere = tmp_path / "elsewhere_ref.csv"
    assert main(["check", str(scenario), "--reference", str(elsewhere)]) == 2  # the hint names the file
    assert f"`servo-cosim check {scenario} --reference {elsewhere} --update`" in capsys.readouterr().err
    assert main(["check", str(scenario), "--update"]) == 0
    reference = folder / "my_scenario_ref.csv"
    columns, data = read_csv(reference)
    assert len(data) == 51 and columns[0] == "time"
    assert main(["check", str(scenario)]) == 0
    assert "ok, 7 variables" in capsys.readouterr().out

    column = columns.index("plant.y")
    data[30, column] += 1e-3  # far outside atol 1e-9 + rtol 1e-6 |y|
    write_csv(reference, columns, data)
    assert main(["check", str(scenario), "--out", str(tmp_path / "figures")]) == 1
    err = capsys.readouterr().err
    failing = [line for line in err.splitlines() if "outside the band" in line]
    assert len(failing) == 1, err
    assert re.search(r"plant\.y: outside the band \(rtol 1e-06, atol 1e-09\) from t = 0\.3 s; "
                     r"largest deviation 1\.000e-03 at t = 0\.3 s", failing[0]), failing[0]
    assert (tmp_path / "figures" / "my_scenario_check.png").stat().st_size > 0
    assert err.splitlines()[-1] == (f"servo-cosim: check my_scenario: FAILED, 1 of 7 variables outside their "
                                    f"tolerances of {reference} (run slow, 0-0.5 s, every 1 steps)")
    assert main(["check", str(scenario), "--atol", "2e-3"]) == 0  # a wider band on the command line
    assert main(["check", str(scenario), "--update"]) == 0
    assert main(["check", str(scenario)]) == 0


def test_per_variable_tolerances_of_the_check_table(tmp_path, toy_fmus, capsys):
    folder = user_folder(tmp_path, toy_fmus)
    scenario = folder / "my_scenario.toml"
    assert main(["check", str(scenario), "--update"]) == 0
    columns, data = read_csv(folder / "my_scenario_ref.csv")
    data[10, columns.index("plant.y")] += 1e-4
    write_csv(folder / "my_scenario_ref.csv", columns, data)
    scenario.write_text(scenario.read_text() + '[check.tolerances]\n"plant.y" = { atol = 1e-3 }\n')
    assert main(["check", str(scenario)]) == 0
    scenario.write_text(scenario.read_text().replace("atol = 1e-3", "atol = 1e-5"))
    assert main(["check", str(scenario)]) == 1
    assert "plant.y: outside the band (rtol 1e-06, atol 1e-05) from t = 0.1 s" in capsys.readouterr().err


def docs_example():
    """The pytest file of docs/api.md#a-test-of-your-own-scenario, as written there."""
    text = (ROOT / "docs" / "api.md").read_text()
    section = text.split("## A test of your own scenario", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


@pytest.mark.slow
def test_the_docs_example_passes_outside_the_repository_and_fails_when_the_fmu_changes(tmp_path, toy_fmus):
    folder = user_folder(tmp_path, toy_fmus)
    assert main(["check", str(folder / "my_scenario.toml"), "--update"]) == 0
    (folder / "test_my_scenario.py").write_text(docs_example())

    def pytest_in_folder():
        return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(folder)],
                              cwd=folder, capture_output=True, text=True, timeout=300)
    passed = pytest_in_folder()
    assert passed.returncode == 0, passed.stdout + passed.stderr
    assert "2 passed" in passed.stdout

    # the user changes their plant FMU: 1 % more gain on the input
    from pythonfmu import FmuBuilder
    source = textwrap.dedent(TOY_SOURCES["toyfmu_plant.py"]).replace("self.y += h * self.u",
                                                                      "self.y += 1.01 * h * self.u")
    assert source != textwrap.dedent(TOY_SOURCES["toyfmu_plant.py"])
    build = tmp_path / "rebuild"
    build.mkdir()
    (build / "toyfmu_plant.py").write_text(source)
    rebuilt = FmuBuilder.build_FMU(build / "toyfmu_plant.py", dest=build)
    shutil.copy(rebuilt, folder / "ToyPlant.fmu")
    failed = pytest_in_folder()
    assert failed.returncode == 1, failed.stdout + failed.stderr
    assert "1 failed, 1 passed" in failed.stdout
    assert "plant.y: outside the band" in failed.stdout


def test_the_check_figure_labels_each_axis_with_the_variable_s_unit(tmp_path, monkeypatch):
    import servo_cosim.scenarios.output.check_plot as check_plot

    columns, data = read_csv(ROOT / "scenarios" / "bundled" / "step_ref.csv")
    data[10, columns.index("plant.q")] += 1e-3  # far outside the band: plant.q fails
    reference = tmp_path / "moved_ref.csv"
    write_csv(reference, columns, data)
    labels = []
    monkeypatch.setattr(check_plot, "save_figure",
                        lambda figure, path, **options: labels.extend(axis.get_ylabel() for axis in figure.axes))
    assert main(["check", "step", "--reference", str(reference), "--out", str(tmp_path / "figures")]) == 1
    assert labels == ["plant.q [rad]", "deviation of plant.q [rad]"]
