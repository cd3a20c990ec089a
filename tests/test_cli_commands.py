"""The command table of ``servo-cosim``: one module per subcommand, errors mapped by ``main`` alone,
``--version``, and ``--fmu-dir`` with the one line naming the FMU folder."""
import importlib
import importlib.metadata
from pathlib import Path

import pytest

from servo_cosim.fmu_src import default_fmu_dir
from servo_cosim.scenarios.cli import listing
from servo_cosim.scenarios.cli.common import CommandFailed
from servo_cosim.scenarios.cli.main import COMMANDS, _parser, main, version
from servo_cosim.scenarios.language.errors import ScenarioError

ROOT = Path(__file__).resolve().parent.parent
#: The subcommands that use the servo-cosim FMUs (design only with --paper-check).
USES_FMUS = ("build", "run", "check", "sweep", "identify", "design", "export-ssp", "export-container",
             "export-cross-check")


def test_every_subcommand_is_a_module_of_the_table_without_an_entry_point_of_its_own():
    subparsers = _parser()._subparsers._group_actions[0].choices
    assert list(subparsers) == list(COMMANDS)
    for name, module in COMMANDS.items():
        assert callable(module.add_arguments) and callable(module.run) and "help" in module.PARSER, name
        assert not hasattr(module, "main"), f"{name} has its own main(), bypassing the error mapping"


@pytest.mark.parametrize("name", USES_FMUS)
def test_every_command_that_uses_fmus_takes_fmu_dir(name):
    subparsers = _parser()._subparsers._group_actions[0].choices
    assert "--fmu-dir" in subparsers[name].format_help()


@pytest.mark.parametrize("raised, status, line", [
    (ScenarioError("my.toml", "experiment.step", "expected a number"), 2,
     "servo-cosim: error: my.toml: experiment.step: expected a number\n"),
    (CommandFailed("building the FMUs failed: gcc: not found"), 1,
     "servo-cosim: error: building the FMUs failed: gcc: not found\n"),
    (OSError(28, "No space left on device", "out/a.csv"), 1,
     "servo-cosim: error: input/output failed: [Errno 28] No space left on device: 'out/a.csv'\n"),
    (KeyboardInterrupt(), 130, "servo-cosim: interrupted\n"),
])
def test_main_maps_what_a_command_raises_to_one_line_and_its_exit_status(monkeypatch, capsys, raised, status,
                                                                        line):
    def fail(args):
        raise raised
    monkeypatch.setattr(listing, "run", fail)
    assert main(["list"]) == status
    assert capsys.readouterr().err == line
    assert main(["list", "--debug"]) == status
    err = capsys.readouterr().err
    assert err.endswith(line) and ("Traceback (most recent call last)" in err) == (status != 130)


def test_version_is_the_installed_package_s(capsys, monkeypatch):
    with pytest.raises(SystemExit) as exited:
        main(["--version"])
    assert exited.value.code == 0
    assert capsys.readouterr().out == f"servo-cosim {importlib.metadata.version('servo-cosim')}\n"

    def not_installed(name):
        raise importlib.metadata.PackageNotFoundError(name)
    import servo_cosim
    monkeypatch.setattr(importlib.metadata, "version", not_installed)
    try:
        importlib.reload(servo_cosim)  # the version is read once, when the package is imported
        assert version().startswith("unknown (not installed")
    finally:
        monkeypatch.undo()
        importlib.reload(servo_cosim)


def test_run_prints_the_fmu_folder_it_uses(tmp_path, capsys):
    argv = ["run", "step", "--stop-time", "0.01", "--runs", "pd_only", "--no-plots", "--jobs", "1"]
    assert main(argv + ["--out", str(tmp_path / "default")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line for line in lines if line.startswith("FMUs: ")] == \
        [f"FMUs: {default_fmu_dir()} (built when missing or stale)"]
    assert main(argv + ["--out", str(tmp_path / "given"), "--fmu-dir", str(default_fmu_dir())]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line for line in lines if line.startswith("FMUs: ")] == \
        [f"FMUs: {default_fmu_dir()} (used as they are)"]


def test_a_missing_fmu_dir_is_refused_naming_the_build_command(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["export-ssp", "step", "--out", str(tmp_path / "x.ssp"), "--fmu-dir", str(empty)]) == 2
    assert f"(run `servo-cosim build --fmu-dir {empty}`)" in capsys.readouterr().err
