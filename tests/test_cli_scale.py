"""The command line on hostile or large scenario files: a parser failure is one line (exit 2), checking
is linear in the number of runs, and the default output folder is always a plain sub-folder of results/."""
from pathlib import Path
import sys

import pytest

from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.output.results import default_output_folder
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.language.scenario import load

HEAD = '''
[experiment]
stop = 1.0
step = 0.5
[components.c]
fmu = "c.fmu"
'''


def test_a_deeply_nested_file_is_one_line_exit_2(tmp_path, capsys):
    path = tmp_path / "deep.toml"
    path.write_text(HEAD + "x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nested too deeply" in err and "Traceback" not in err


def test_any_other_parser_failure_is_one_line_exit_2(tmp_path, capsys, monkeypatch):
    import tomllib

    def broken(text):
        raise IndexError("parser bug")
    monkeypatch.setattr(tomllib, "loads", broken)
    path = tmp_path / "s.toml"
    path.write_text(HEAD)
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "TOML parser failed" in err and "IndexError: parser bug" in err


def _scenario_text(n_runs):
    return HEAD + "".join(f'[[runs]]\nname = "r{i}"\nparameters = {{ c.k = {i} }}\n' for i in range(n_runs))


def _lines_executed(function):
    """Python line events while ``function()`` runs (deterministic, unlike a time)."""
    count = [0]

    def tracer(frame, event, arg):
        if event == "line":
            count[0] += 1
        return tracer
    sys.settrace(tracer)
    try:
        function()
    finally:
        sys.settrace(None)
    return count[0]


def test_loading_and_selecting_runs_is_linear_in_the_number_of_runs(tmp_path):
    """Twice the runs cost about twice the work (a quadratic check costs four times)."""
    from servo_cosim.scenarios.cli.run import selected_runs as _selected_runs

    def work(n):
        path = tmp_path / f"runs{n}.toml"
        path.write_text(_scenario_text(n))

        def body():
            scenario = load(path)
            _selected_runs(scenario, ",".join(f"r{i}" for i in range(n)))
            for i in range(n):
                scenario.run(f"r{i}")
        return _lines_executed(body)
    small, large = work(300), work(1200)
    assert large / small < 4.8, (small, large)  # linear: about 4; quadratic: about 16


def test_binding_is_linear_in_the_number_of_runs(tmp_path, toy_fmus):
    from fmpy import read_model_description
    from servo_cosim.scenarios.language.bind import bind
    from conftest import toy_scenario_text

    text = toy_scenario_text(toy_fmus).split("[[runs]]")[0]
    paths = {name: toy_fmus[model] for name, model in
             (("controller", "ToyController"), ("plant", "ToyPlant"), ("clock", "ToyClock"))}
    descriptions = {name: read_model_description(str(path)) for name, path in paths.items()}

    def work(n):
        path = tmp_path / f"toy{n}.toml"
        path.write_text(text.replace('baseline = "slow"', 'baseline = "r0"') +
                        "".join(f'[[runs]]\nname = "r{i}"\nparameters = {{ controller.gain = {i}.0 }}\n'
                                for i in range(n)))
        scenario = load(path)
        return _lines_executed(lambda: bind(scenario, paths, descriptions))
    small, large = work(200), work(800)
    assert large / small < 4.8, (small, large)


@pytest.mark.parametrize("stem", ["..", ".", "-x"])
def test_a_default_output_folder_from_a_stem_that_is_no_plain_name_is_refused(tmp_path, monkeypatch, capsys, stem):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / f"{stem}.toml"
    path.write_text(HEAD)
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"'{stem}' is no plain folder name" in err and "--out" in err
    assert not (tmp_path / "results").exists()


def test_a_plain_stem_gives_results_slash_stem(tmp_path):
    path = tmp_path / "my-test.v2.toml"
    path.write_text(HEAD)
    assert default_output_folder(load(path)) == Path("results") / "my-test.v2"
