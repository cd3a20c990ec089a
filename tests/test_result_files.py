"""Results that other tools open, and figures after the run.

* A result CSV holds every double exactly: read back, it is the master's data bit for bit.
* ``run --mat`` writes ``<run>.mat`` in the MAT v4 trajectory layout that Dymola and
  OpenModelica plot (the matrices, their order, types and shapes their readers check) and
  its values equal the CSV's exactly.
  ``api.run(mat=True)`` writes the same; ``sweep --mat`` writes the metrics of ``cases.csv``.
* ``servo-cosim compare`` exits 0 for a folder against itself (and for the Jacobi run
  against Gauss-Seidel with a one-step torque delay, bit for bit), 1 naming the variable for a
  changed run, 2 for a folder that is no result folder; ``servo-cosim plot`` redraws the
  figures and refuses an unknown variable in one line naming the recorded ones.
"""
import csv
import json
import shutil
import struct

import numpy as np
import pytest

from servo_cosim.scenarios import BUNDLED_DIR
from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.engine.master import simulate
from servo_cosim.scenarios.language.scenario import load
from servo_cosim.scenarios.output.mat_results import read_mat, write_mat
from servo_cosim.scenarios.output.results import LOCK_FILE, read_csv, write_csv

STOP = "0.4"  # s of the step scenario: the step at 0.2 s and the joint's answer


def test_csv_round_trips_every_double(tmp_path):
    rng = np.random.default_rng(7)
    data = rng.standard_normal((50, 4)) * 10.0 ** rng.integers(-300, 300, (50, 4))
    data[:, 0] = np.arange(50) * 0.001  # time, with its round-off
    data[3, 1], data[4, 2], data[5, 3], data[6, 3] = np.nan, -0.0, np.inf, 5e-324
    write_csv(tmp_path / "run.csv", ["time", "a.x", "a.y", "b.z"], data)
    columns, back = read_csv(tmp_path / "run.csv")
    assert columns == ["time", "a.x", "a.y", "b.z"]
    np.testing.assert_array_equal(back, data)  # NaN in the same places, every other value the same double
    assert np.signbit(back[4, 2])  # -0.0 stays negative


def test_a_run_csv_is_the_masters_data_bit_for_bit(tmp_path):
    scenario = load("step", stop=float(STOP))
    scenario.decimation = 1
    result = simulate(load_system(scenario), "fuzzy_observer")
    assert result.status == "ok", result.message
    write_csv(tmp_path / "run.csv", result.columns, result.data)
    columns, back = read_csv(tmp_path / "run.csv")
    assert columns == list(result.columns) and np.ptp(result.data[:, 1:]) > 0
    np.testing.assert_array_equal(back, result.data)


def _matrices(path):
    """``[(name, type, rows, columns)]`` of every MAT v4 matrix in the file, in file order (the raw headers)."""
    found, raw, at = [], path.read_bytes(), 0
    sizes = {0: 8, 1: 4, 2: 4, 3: 2, 4: 2, 5: 1}  # precision digit P of the type -> bytes per element
    while at < len(raw):
        kind, rows, columns, imaginary, length = struct.unpack_from("<5i", raw, at)
        name = raw[at + 20:at + 20 + length]
        assert name.endswith(b"\0") and imaginary == 0
        found.append((name[:-1].decode(), kind, rows, columns))
        at += 20 + length + rows * columns * sizes[(kind // 10) % 10]
    return found


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """A result folder of two runs of ``step``, with ``--mat``."""
    out = tmp_path_factory.mktemp("results") / "step"
    argv = ["run", "step", "--stop-time", STOP, "--runs", "fuzzy_observer,pd_only", "--out", str(out), "--mat",
            "--no-plots"]
    assert main(argv) == 0
    return out


def test_run_mat_has_the_layout_dymola_and_omedit_read(run_folder):
    path = run_folder / "fuzzy_observer.mat"
    columns, data = read_csv(run_folder / "fuzzy_observer.csv")
    summary = json.loads((run_folder / "summary.json").read_text())
    matrices = _matrices(path)
    # the six matrices in this order, text as uint8 characters (51), dataInfo int32 (20), data doubles (0)
    assert [(name, kind) for name, kind, _, _ in matrices] == [
        ("Aclass", 51), ("name", 51), ("description", 51), ("dataInfo", 20), ("data_1", 0), ("data_2", 0)]
    shapes = {name: (rows, cols) for name, _, rows, cols in matrices}
    parameters = [f"{c}.{v}" for c, values in summary["runs"][0]["parameters"].items() for v, value in values.items()
                  if isinstance(value, (bool, int, float))]
    n = len(columns) + len(parameters)
    assert shapes["Aclass"] == (4, 11)  # OpenModelica's reader refuses any other
    assert shapes["name"][1] == shapes["description"][1] == n and shapes["dataInfo"] == (4, n)
    assert shapes["data_1"] == (1 + len(parameters), 2)  # transposed: one row per constant, start and stop
    assert shapes["data_2"] == (len(columns), len(data))  # transposed: one row per series, time first

    result = read_mat(path)
    assert result["aclass"] == ["Atrajectory", "1.1", "", "binTrans"]
    assert list(result["series"]) == columns  # time, then component.variable in the CSV's order
    for index, name in enumerate(columns):
        np.testing.assert_array_equal(result["series"][name], data[:, index])  # the CSV's values, exactly
    assert result["units"]["time"] == "s" and result["units"]["plant.q"] == "rad"
    assert result["units"]["controller.tau"] == summary["units"]["controller.tau"] == "N.m"
    assert result["descriptions"]["plant.q"] == "output of plant"
    values = summary["runs"][0]["parameters"]
    assert result["parameters"]["controller.J"] == values["controller"]["J"] and result["units"]["controller.J"] == "kg.m2"
    assert result["parameters"]["controller.mode"] == values["controller"]["mode"] == 3

    import scipy.io  # the raw matrices: dataInfo's columns and data_1's time span
    mat = scipy.io.loadmat(path, chars_as_strings=False)
    info = mat["dataInfo"]
    assert info[:, 0].tolist() == [0, 1, 0, -1]  # time: the abscissa, row 1 of data_2
    assert info[:2, 1:len(columns)].T.tolist() == [[2, k] for k in range(2, len(columns) + 1)]
    assert info[:2, len(columns):].T.tolist() == [[1, k] for k in range(2, len(parameters) + 2)]
    assert mat["data_1"][0].tolist() == [data[0, 0], data[-1, 0]]


def test_write_mat_refuses_rows_without_time(tmp_path):
    with pytest.raises(ValueError, match="first column must be time"):
        write_mat(tmp_path / "x.mat", ["t", "a.x"], np.zeros((2, 2)))
    with pytest.raises(ValueError, match="at least one row"):
        write_mat(tmp_path / "x.mat", ["time", "a.x"], np.zeros((0, 2)))


def test_compare_a_folder_with_itself_is_equal(run_folder, tmp_path, capsys):
    assert main(["compare", str(run_folder), str(run_folder), "--out", str(tmp_path / "fig")]) == 0
    out = capsys.readouterr().out
    assert "compare step: equal" in out and "DIFFERS" not in out
    # the figures and the lock by which compare held the folder while it drew them
    assert sorted(p.name for p in (tmp_path / "fig").iterdir()) == [LOCK_FILE, "fuzzy_observer.png", "pd_only.png"]


def test_compare_names_the_variable_of_a_changed_run(run_folder, tmp_path, capsys):
    changed = tmp_path / "changed"
    argv = ["run", "step", "--stop-time", STOP, "--runs", "fuzzy_observer,pd_only", "--out", str(changed),
            "--no-plots", "--set", "plant.J=0.0011"]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(["compare", str(run_folder), str(changed), "--no-plots"]) == 1
    captured = capsys.readouterr()
    assert "servo-cosim: compare: run fuzzy_observer: plant.q: largest difference" in captured.err
    assert "reference.q_ref" not in captured.err  # the reference does not depend on the plant
    assert "DIFFERENT" in captured.err.splitlines()[-1]
    # inside a tolerance wider than the change: equal
    assert main(["compare", str(run_folder), str(changed), "--no-plots", "--atol", "1"]) == 0


def test_compare_one_changed_value(run_folder, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(run_folder, copy)
    columns, data = read_csv(copy / "pd_only.csv")
    data[7, columns.index("controller.tau")] = np.nextafter(data[7, columns.index("controller.tau")], 1.0)
    write_csv(copy / "pd_only.csv", columns, data)  # one value one ulp away
    assert main(["compare", str(run_folder), str(copy), "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert f"run pd_only: controller.tau: largest difference" in err and f"at t = {data[7, 0]:.6g} s" in err
    assert "fuzzy_observer" not in err


def test_compare_refuses_a_folder_that_is_no_result(run_folder, tmp_path, capsys):
    assert main(["compare", str(run_folder), str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing, not a result folder" in err and "Traceback" not in err
    (tmp_path / "empty").mkdir()
    assert main(["compare", str(tmp_path / "empty"), str(run_folder)]) == 2
    assert "has no summary.json" in capsys.readouterr().err


def test_plot_redraws_the_figures_and_draws_variables(run_folder, tmp_path, capsys):
    assert main(["plot", str(run_folder), "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [LOCK_FILE, "comparison.png", "fuzzy_observer.png", "pd_only.png"]
    figure = tmp_path / "q.png"
    assert main(["plot", str(run_folder), "plant.q", "controller.tau", "--out", str(figure)]) == 0
    assert figure.read_bytes().startswith(b"\x89PNG")


def test_plot_an_unknown_variable_names_the_recorded_ones(run_folder, capsys):
    assert main(["plot", str(run_folder), "plant.x"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no recorded variable 'plant.x'" in err
    assert "recorded: reference.q_ref, reference.qd_ref, plant.q" in err and "Traceback" not in err


def test_sweep_mat_holds_the_metrics_of_cases_csv(tmp_path):
    study = tmp_path / "small.toml"
    study.write_text('scenario = "step"\nruns = ["fuzzy_observer"]\nstop = 0.3\n'
                     '[[axes]]\nname = "friction"\nvariables = ["plant.Fc_pos"]\nvalues = [0.9, 1.1]\nrelative = true\n')
    out = tmp_path / "out"
    assert main(["sweep", str(study), "--out", str(out), "--jobs", "1", "--no-plots", "--mat"]) == 0
    result = read_mat(out / "cases.mat")
    assert result["aclass"] == ["Atrajectory", "1.1", "", "binTrans"]
    np.testing.assert_array_equal(result["series"]["time"], [0.0, 0.3])
    with open(out / "cases.csv", newline="") as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 4  # 2 cases x (the baseline pd_only, fuzzy_observer)
    for row in rows:
        for metric, unit in (("rms_error", "rad"), ("torque_roughness", "N.m"), ("improvement_over_baseline", "1")):
            name = f"case{row['case']}.{row['run']}.{metric}"
            assert result["parameters"][name] == float(row[metric]) and result["units"][name] == unit
        assert result["parameters"][f"case{row['case']}.friction"] == float(row["friction"])


def test_api_run_with_mat_writes_the_masters_values(tmp_path):
    import servo_cosim

    result = servo_cosim.run("step", runs="pd_only", stop_time=0.3, out=tmp_path / "api", plots=False, mat=True)
    run = result["pd_only"]
    written = read_mat(tmp_path / "api" / "pd_only.mat")
    np.testing.assert_array_equal(written["series"]["time"], run.time)
    for name, values in run.trajectories.items():
        np.testing.assert_array_equal(written["series"][name], values)  # the master's doubles, through the CSV
        assert written["units"][name] == run.units[name]


def test_compare_checks_from_the_files_that_jacobi_is_gauss_seidel_with_a_torque_delay(tmp_path, capsys):
    """docs/timing.md: Gauss-Seidel with ``delay = 1`` on the torque is the Jacobi run, bit for bit."""
    text = (BUNDLED_DIR / "paper.toml").read_text()
    torque = 'from = "controller.tau"\nto = "plant.tau"\n'
    assert torque in text
    delayed = tmp_path / "delayed" / "paper.toml"  # the same stem: a result of the scenario `paper`
    delayed.parent.mkdir()
    delayed.write_text(text.replace(torque, torque + "delay = 1\n"))
    common = ["--runs", "fuzzy_observer", "--stop-time", "1.0", "--no-plots"]
    assert main(["run", "paper", "--ordering", "jacobi", "--out", str(tmp_path / "jacobi")] + common) == 0
    assert main(["run", str(delayed), "--out", str(tmp_path / "gs_delay")] + common) == 0
    assert main(["run", "paper", "--out", str(tmp_path / "gs")] + common) == 0
    capsys.readouterr()
    assert main(["compare", str(tmp_path / "jacobi"), str(tmp_path / "gs_delay"), "--no-plots"]) == 0
    assert main(["compare", str(tmp_path / "jacobi"), str(tmp_path / "gs"), "--no-plots"]) == 1
    assert "run fuzzy_observer: controller.tau: largest difference" in capsys.readouterr().err


def test_plot_of_csvs_without_the_tracking_signals_says_to_name_variables(run_folder, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(run_folder, copy)
    for run in ("fuzzy_observer", "pd_only"):
        columns, data = read_csv(copy / f"{run}.csv")
        keep = [columns.index(name) for name in ("time", "controller.tau")]
        write_csv(copy / f"{run}.csv", [columns[i] for i in keep], data[:, keep])
    assert main(["plot", str(copy)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not record reference.q_ref, plant.q, reference.qd_ref" in err
    assert "name the variables to plot instead (recorded: controller.tau)" in err
    assert main(["plot", str(copy), "controller.tau", "--out", str(tmp_path / "tau.png")]) == 0


def test_plot_and_compare_wait_for_no_run_they_would_write_beside(run_folder, tmp_path, capsys):
    """A folder another command holds (a run still writing it) is refused by plot and compare alike."""
    from folder_holder import held_by_another_process

    folder, figures = tmp_path / "held", tmp_path / "fig"
    shutil.copytree(run_folder, folder)
    with held_by_another_process(folder, figures):
        assert main(["plot", str(folder)]) == 2
        assert "is in use" in capsys.readouterr().err
        assert main(["compare", str(run_folder), str(run_folder), "--out", str(figures)]) == 2
        assert "is in use" in capsys.readouterr().err
