"""The table source: the player core, its table file checks, its FMU, and runs driven by a table.

The acceptance runs compare a scenario driven by a table with the same scenario driven
the way the table reproduces: a constant load table against ``--set plant.tau_load``, the
ReferenceTrajectory's own outputs at every step played back with hold (bit for bit), and
q_ref alone at 10 ms, smooth, its derivative outputs as qd_ref and qdd_ref (the tracking
RMS within 1 % of the paper run's).
"""
import io
import math
from pathlib import Path
import random
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

import servo_cosim
from servo_cosim import build_fmus
from servo_cosim.controller import ReferenceTrajectory, TrajectoryParameters
from servo_cosim.fmu_src import native_layer
from servo_cosim.scenarios import BUNDLED_DIR
from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.engine.fmus import load_system
from servo_cosim.scenarios.engine.master import simulate
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.language.scenario import VariableRef, load
from servo_cosim.scenarios.language.settings import apply_settings
from servo_cosim.scenarios.output.ssp import export_ssp
from servo_cosim.scenarios.workflows.container import export_container
from servo_cosim.signals import UNITS, TableError, TableParameters, TableSource, table_of
from servo_cosim.signals.interpolation import monotone_tangents

ROOT = Path(__file__).resolve().parents[1]
TABLE = "# a test table\ntime [s], q [rad], tau [N.m]\n0, 0, 0.5\n1, 1, 0.5\n2, 0, 0.25\n3, 1, 0.25\n"


def player(text=TABLE, start=0.0, **parameters):
    core = TableSource.playing(table_of(text))(TableParameters(**parameters))
    core.reset(start)
    return core


# -- the player core --------------------------------------------------------------------------------

@pytest.mark.parametrize("interpolation", [1, 2, 3])
def test_at_a_rows_time_every_interpolation_gives_the_rows_values_exactly(interpolation):
    rows = [(0.1 * k, math.sin(0.7 * k) + 0.3 * k) for k in range(30)]
    text = "time [s], y [1]\n" + "".join(f"{t!r}, {y!r}\n" for t, y in rows)
    core = player(text, interpolation=interpolation)
    for t, y in rows[:-1]:
        assert core.evaluate(t)["y"] == y
        assert core.evaluate(t * (1 + 1e-15))["y"] == y  # a time a few bits off is still the row's


def test_hold_keeps_the_row_at_or_before_and_has_no_derivative():
    core = player(interpolation=1)
    assert core.evaluate(0.999) == {"q": 0.0, "q_der": 0.0, "q_der2": 0.0, "tau": 0.5, "tau_der": 0.0,
                                    "tau_der2": 0.0}
    assert core.evaluate(1.5)["q"] == 1.0 and core.evaluate(2.5)["tau"] == 0.25


def test_linear_is_the_line_between_rows_with_its_slope():
    core = player(interpolation=2)
    values = core.evaluate(1.25)
    assert values["q"] == pytest.approx(0.75) and values["q_der"] == -1.0 and values["q_der2"] == 0.0
    assert values["tau"] == pytest.approx(0.5 - 0.25 * 0.25) and values["tau_der"] == -0.25


def test_smooth_derivatives_are_those_of_its_own_curve():
    rows = [(0.05 * k + 0.01 * math.sin(k), math.sin(0.3 * k)) for k in range(60)]
    text = "time [s], y [rad]\n" + "".join(f"{t!r}, {y!r}\n" for t, y in rows)
    core = player(text, interpolation=3)
    h = 1e-6
    for t in np.linspace(0.1, 2.8, 97):
        value = core.evaluate(t)
        after, before = core.evaluate(t + h), core.evaluate(t - h)
        assert (after["y"] - before["y"]) / (2 * h) == pytest.approx(value["y_der"], rel=1e-5, abs=1e-7)
        assert (after["y_der"] - before["y_der"]) / (2 * h) == pytest.approx(value["y_der2"], rel=1e-4, abs=1e-5)


def test_smooth_never_leaves_the_range_of_neighbouring_rows():
    generator = random.Random(3)
    times = [0.0]
    for _ in range(80):
        times.append(times[-1] + generator.uniform(0.01, 1.0))
    values = [generator.choice([0.0, 0.0, 1.0, generator.uniform(-5, 5)]) for _ in times]
    text = "time [s], y [1]\n" + "".join(f"{t!r}, {y!r}\n" for t, y in zip(times, values))
    core = player(text, interpolation=3)
    for k in range(len(times) - 1):
        low, high = sorted(values[k:k + 2])
        for s in np.linspace(0.0, 1.0, 23):
            y = core.evaluate(times[k] + s * (times[k + 1] - times[k]))["y"]
            assert low - 1e-12 <= y <= high + 1e-12


def test_monotone_tangents_are_zero_where_the_data_turn():
    tangents = monotone_tangents([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 0.0, 0.0])
    assert tangents[1] == 0.0 and tangents[2] == 0.0 and tangents[3] == 0.0


@pytest.mark.parametrize("interpolation", [1, 2, 3])
def test_extrapolation_holds_continues_or_refuses(interpolation):
    held = player(interpolation=interpolation, extrapolation=1)
    assert held.evaluate(-1.0)["q"] == 0.0 and held.evaluate(5.0)["q"] == 1.0
    assert held.evaluate(5.0)["q_der"] == 0.0
    extended = player(interpolation=interpolation, extrapolation=2)
    slope = extended.evaluate(5.0)["q_der"]
    assert extended.evaluate(5.0)["q"] == 1.0 + 2.0 * slope
    assert (slope == 0.0) == (interpolation == 1)
    refusing = player(interpolation=interpolation, extrapolation=3)
    refusing.step(1.0)
    refusing.step(1.0)
    refusing.step(1.0)  # t = 3, the last row: still inside
    with pytest.raises(ValueError, match=r"t = 3\.5 s lies after the table \(0\.0 \.\. 3\.0 s\)"):
        refusing.step(0.5)
    assert refusing.time == 3.0 and refusing.q == 1.0  # a refused step changes nothing
    with pytest.raises(ValueError, match="before the table"):
        player(start=-0.1, extrapolation=3)


def test_one_row_is_a_constant_and_the_state_restores():
    constant = player("time [s], tau_load [N.m]\n0.0, 0.02\n", interpolation=3)
    constant.step(0.5)
    assert (constant.tau_load, constant.tau_load_der) == (0.02, 0.0)
    core = player(interpolation=3)
    for _ in range(7):
        core.step(0.1)
    state = core.get_state()
    other = player(interpolation=3)
    other.set_state(state)
    assert other.get_state() == state and other.q == core.q and other.tau_der2 == core.tau_der2
    with pytest.raises(ValueError, match="not a TableSource state"):
        other.set_state({"state_of": "ReferenceTrajectory", "version": 1, "time": 0.0, "carry": 0.0})


@pytest.mark.parametrize("field, value, message", [
    ("interpolation", 4, "interpolation = 4 is invalid; allowed: 1 (hold), 2 (linear), 3 (smooth)"),
    ("extrapolation", 0, "extrapolation = 0 is invalid; allowed: 1 (hold), 2 (extrapolate), 3 (error)"),
    ("interpolation", 1.5, "interpolation = 1.5 is invalid; allowed: an integer"),
])
def test_parameters_out_of_range_are_refused(field, value, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        player(**{field: value})


# -- the table file ---------------------------------------------------------------------------------

@pytest.mark.parametrize("text, message", [
    ("time [s], q [rad]\n0, 1\n0.5, 2\n0.5, 3\n",
     "row 3 (line 4), column time: 0.5 s repeats the time of the row before (0.5 s)"),
    ("time [s], q [rad]\n0, 1\n# a comment\n1, 2\n0.5, 3\n",
     "row 3 (line 5), column time: 0.5 s is earlier than the time of the row before (1.0 s)"),
    ("time [s], q [rad]\n0, 1\n1, nan\n", "row 2 (line 3), column q: 'nan' is not a finite number"),
    ("time [s], q [rad]\n0, 1\n1, inf\n", "row 2 (line 3), column q: 'inf' is not a finite number"),
    ("time [s], q [rad]\n0, 1\n1, one\n", "row 2 (line 3), column q: 'one' is not a number"),
    ("time [s], q [rad], tau [N.m]\n0, 1, 2\n1, 2\n",
     "row 2 (line 3) has 2 cells, the header 3 (time, q, tau)"),
    ("time [s], q [rad]\n0, 1, 7\n", "row 1 (line 2) has 3 cells, the header 2 (time, q)"),
    ("time [s], q [m]\n0, 1\n", "header (line 1), column q: unit [m] is not one of [1], [rad]"),
    ("time [s], q\n0, 1\n", "header (line 1), column 2: 'q' is not 'NAME [UNIT]'"),
    ("time [s], 2q [rad]\n0, 1\n", "header (line 1), column 2: '2q [rad]' is not 'NAME [UNIT]'"),
    ("t [s], q [rad]\n0, 1\n", "header (line 1), column 1: the first column must be 'time [s]', not 't [s]'"),
    ("time [ms], q [rad]\n0, 1\n", "column 1: the first column must be 'time [s]', not 'time [ms]'"),
    ("time [s], q [rad], q [rad]\n0, 1, 1\n", "header (line 1), column q: the name appears twice"),
    ("time [s], q_der [rad]\n0, 1\n", "column q_der: a name may not end in _der or _der2"),
    ("time [s], step [rad]\n0, 1\n", "column step: the name is reserved by the player"),
    ("time [s]\n0\n", "header (line 1): only the time column"),
    ("# only a comment\n", "no header line"),
    ("time [s], q [rad]\n", "no data row after the header (line 1)"),
])
def test_a_bad_table_is_one_line_naming_the_row_and_column(text, message):
    with pytest.raises(TableError) as caught:
        table_of(text)
    assert message in str(caught.value)
    assert "\n" not in str(caught.value)


def write_scenario(folder, body, table=None, name="s.toml"):
    if table is not None:
        (folder / "load.csv").write_text(table, encoding="utf-8")
    path = folder / name
    path.write_text('[experiment]\nstart = 0.0\nstop = 1.0\nstep = 0.001\n' + body, encoding="utf-8")
    return path


@pytest.mark.parametrize("body, table, message", [
    ('[components.load]\nfmu = "TableSource"\n', None,
     'components.load.table: missing; fmu = "TableSource" plays a table: expected table = "load.csv"'),
    ('[components.load]\nfmu = "TableSource"\ntable = "nowhere.csv"\n', None,
     "components.load.table: no such table file: "),
    ('[components.load]\nfmu = "FrictionJoint"\ntable = "load.csv"\n', "time [s], x [1]\n0, 1\n",
     'components.load.table: fmu = "FrictionJoint" plays no table'),
    ('[components.load]\nfmu = "TableSource"\ntable = "load.csv"\n', "time [s], x [1]\n0, 1\n0, 2\n",
     "load.csv: row 2 (line 3), column time: 0.0 s repeats the time of the row before"),
    ('[components.load]\nfmu = "TableSource"\ntable = 3\n', None,
     'components.load.table: expected table = "load.csv"'),
])
def test_a_scenario_with_a_bad_table_entry_is_one_line(tmp_path, body, table, message):
    with pytest.raises(ScenarioError) as caught:
        load(write_scenario(tmp_path, body, table))
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_a_table_saved_with_a_byte_order_mark_reads_as_without(tmp_path):
    path = write_scenario(tmp_path, '[components.load]\nfmu = "TableSource"\ntable = "load.csv"\n')
    (tmp_path / "load.csv").write_bytes(b"\xef\xbb\xbftime [s], tau_load [N.m]\r\n0, 0.01\r\n")
    assert load(path).components["load"].table_text == "time [s], tau_load [N.m]\r\n0, 0.01\r\n"


def test_a_connection_from_a_column_the_table_lacks_names_its_columns(tmp_path):
    path = write_scenario(tmp_path, '[components.load]\nfmu = "TableSource"\ntable = "load.csv"\n'
                                    '[components.plant]\nfmu = "FrictionJoint"\n'
                                    '[[connections]]\nfrom = "load.tau_lod"\nto = "plant.tau_load"\n',
                          "time [s], tau_load [N.m]\n0, 0.01\n1, 0.02\n")
    with pytest.raises(ScenarioError) as caught:
        load_system(load(path))
    assert ("connections[1].from: TableSource ('load') has no variable 'tau_lod' (did you mean 'tau_load'?); "
            "its outputs: tau_load, tau_load_der, tau_load_der2") in str(caught.value)


def test_the_command_line_refuses_a_bad_table_with_exit_2_and_one_line(tmp_path, capsys):
    path = write_scenario(tmp_path, '[components.load]\nfmu = "TableSource"\ntable = "load.csv"\n',
                          "time [s], tau_load [N.m]\n0, 0.1\n1, nan\n")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "row 2 (line 3), column tau_load: 'nan' is not a finite number" in err


# -- the FMU ----------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def table_fmu(tmp_path_factory):
    return build_fmus.build_table(TABLE, tmp_path_factory.mktemp("tables"))


def test_the_table_fmu_passes_fmpy_validate(table_fmu):
    assert validate_fmu(str(table_fmu)) == []


def test_the_table_fmus_outputs_are_its_columns_with_their_units(table_fmu):
    variables = {v.name: v for v in read_model_description(str(table_fmu)).modelVariables}
    outputs = [(name, v.unit) for name, v in variables.items() if v.causality == "output"]
    assert outputs == [("q", "rad"), ("q_der", "rad/s"), ("q_der2", "rad/s2"),
                       ("tau", "N.m"), ("tau_der", "N.m/s"), ("tau_der2", "N.m/s2")]
    assert (variables["interpolation"].min, variables["interpolation"].max) == ("1", "3")


def test_the_table_fmu_plays_its_table_as_the_core_does(table_fmu):
    result = simulate_fmu(str(table_fmu), stop_time=3.5, step_size=0.25, output_interval=0.25,
                          start_values={"interpolation": 3, "extrapolation": 2})
    core = player(interpolation=3, extrapolation=2)
    for row in result:
        expected = core.evaluate(row["time"])
        assert [row[name] for name in expected] == pytest.approx(list(expected.values()), abs=1e-15)


def test_a_table_fmu_is_built_once_per_content(table_fmu):
    built = table_fmu.stat().st_mtime_ns
    assert build_fmus.build_table(TABLE, table_fmu.parent.parent) == table_fmu
    assert table_fmu.stat().st_mtime_ns == built  # found again, not rebuilt
    other = build_fmus.table_fmu_path(TABLE.replace("0.25", "0.3"), table_fmu.parent.parent)
    assert other != table_fmu and other.parent == table_fmu.parent


def test_every_unit_a_column_may_have_and_its_derivatives_are_defined_for_the_fmu():
    for unit, derivatives in UNITS.items():
        assert {unit, *derivatives} <= set(build_fmus.BASE_UNITS)


def test_servo_cosim_build_names_the_table_fmu_as_built_per_table(tmp_path):
    with pytest.raises(ValueError, match='TableSource is built per table: name it in a scenario'):
        build_fmus.build(["TableSource"], tmp_path)


# -- runs driven by a table -------------------------------------------------------------------------

PAPER = (BUNDLED_DIR / "paper.toml").read_text(encoding="utf-8")
PAPER_REFERENCE = ('[components.reference]\nfmu = "ReferenceTrajectory"\n'
                   'parameters = { profile = 1, amplitude = 1.0, frequency = 0.1, envelope_ratio = 10.0 }\n')
assert PAPER_REFERENCE in PAPER


def run(path, stop, **options):
    result = servo_cosim.run(path, runs="fuzzy_observer", stop_time=stop, **options)["fuzzy_observer"]
    assert result.status == "ok", result.message
    return result


def assert_same_run(ours, theirs, names):
    for name in names:
        np.testing.assert_array_equal(ours[name], theirs[name], err_msg=name)
    assert ours.metrics == theirs.metrics


def test_a_constant_load_table_equals_setting_the_load_input(tmp_path):
    """A one-row table of 0.02 N.m into plant.tau_load: the run of ``--set plant.tau_load=0.02``, bit for bit."""
    (tmp_path / "load.csv").write_text("# constant load torque\ntime [s], tau_load [N.m]\n0.0, 0.02\n")
    loaded = PAPER.replace(PAPER_REFERENCE, PAPER_REFERENCE + '\n[components.load]\nfmu = "TableSource"\n'
                           'table = "load.csv"\n\n[[connections]]\nfrom = "load.tau_load"\nto = "plant.tau_load"\n')
    (tmp_path / "loaded.toml").write_text(loaded)
    ours = run(tmp_path / "loaded.toml", 2.0)
    theirs = run("paper", 2.0, settings={"plant.tau_load": 0.02})
    assert_same_run(ours, theirs, ["plant.q", "plant.qd", "controller.tau", "controller.friction_estimate"])
    unloaded = run("paper", 2.0)
    assert not np.array_equal(ours["plant.q"], unloaded["plant.q"])  # the load does act


def reference_rows(stop, step, every=1):
    """``(t_k, q_ref, qd_ref, qdd_ref)`` of the paper's ReferenceTrajectory core stepped as the master steps it."""
    core = ReferenceTrajectory(TrajectoryParameters(profile=1, amplitude=1.0, frequency=0.1, envelope_ratio=10.0))
    core.reset(0.0)
    rows = []
    for k in range(int(round(stop / step)) + 1):
        if k:
            core.step(step)
        if k % every == 0:
            rows.append((k * step, core.q_ref, core.qd_ref, core.qdd_ref))
    return rows


def test_the_reference_played_back_with_hold_reproduces_the_paper_run_bit_for_bit(tmp_path):
    stop = 3.0
    rows = reference_rows(stop, 0.001)
    (tmp_path / "reference.csv").write_text(
        "# ReferenceTrajectory profile 1 at every 1 ms step\ntime [s], q_ref [rad], qd_ref [rad/s], qdd_ref [rad/s2]\n"
        + "".join(", ".join(map(repr, row)) + "\n" for row in rows))
    table = '[components.reference]\nfmu = "TableSource"\ntable = "reference.csv"\nparameters = { interpolation = 1 }\n'
    (tmp_path / "replayed.toml").write_text(PAPER.replace(PAPER_REFERENCE, table))
    ours, theirs = run(tmp_path / "replayed.toml", stop), run("paper", stop)
    assert_same_run(ours, theirs, ["reference.q_ref", "reference.qd_ref", "plant.q", "controller.tau",
                                   "controller.z_hat"])


def smooth_reference_scenario(folder, stop):
    """The paper scenario with q_ref alone at 10 ms, smooth, its derivative outputs as qd_ref and qdd_ref."""
    rows = reference_rows(stop, 0.001, every=10)
    (folder / "reference.csv").write_text("# ReferenceTrajectory profile 1, q_ref every 10 ms\ntime [s], q_ref [rad]\n"
                                          + "".join(f"{t!r}, {q!r}\n" for t, q, _, _ in rows))
    table = '[components.reference]\nfmu = "TableSource"\ntable = "reference.csv"\nparameters = { interpolation = 3 }\n'
    text = PAPER.replace(PAPER_REFERENCE, table)
    text = text.replace('"reference.qd_ref"', '"reference.q_ref_der"').replace('"reference.qdd_ref"',
                                                                               '"reference.q_ref_der2"')
    (folder / "smooth.toml").write_text(text)
    return folder / "smooth.toml"


def test_q_ref_at_10_ms_smooth_tracks_as_the_paper_run_within_1_percent(tmp_path):
    stop = 20.0
    ours = run(smooth_reference_scenario(tmp_path, stop), stop)
    theirs = run("paper", stop)
    assert ours.metrics["rms_error"] == pytest.approx(theirs.metrics["rms_error"], rel=0.01)
    assert ours.metrics["rms_error"] != theirs.metrics["rms_error"]  # it is an interpolation, not the profile


# -- the bundled replay, and a table scenario exported ----------------------------------------------

@pytest.fixture(scope="module")
def recipe():
    """benchmarks/replay_recording.py, the recipe of the bundled recording."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import replay_recording
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    return replay_recording


def test_the_bundled_recording_is_what_its_recipe_makes_and_says_it_is_simulated(recipe):
    text = recipe.RECORDING.read_text(encoding="utf-8")
    assert text == recipe.recording_text()
    assert text.startswith("# SIMULATED RECORDING, not a measurement")


def test_replaying_the_recorded_torque_gives_the_recorded_runs_position_bit_for_bit(recipe):
    """The open-loop plant driven by the recorded torque moves exactly as the recorded closed loop's plant did."""
    scenario = load("paper", stop=recipe.STOP)
    apply_settings(scenario, list(recipe.NOISE))
    scenario.record = [VariableRef("plant", "q")]
    scenario.decimation = 1
    recorded = simulate(load_system(scenario), recipe.RUN)
    assert recorded.status == "ok", recorded.message
    replayed = servo_cosim.run("replay")
    nominal = replayed["as_recorded"]
    decimation = load("replay").decimation
    np.testing.assert_array_equal(nominal["plant.q"], recorded.data[::decimation, recorded.columns.index("plant.q")])
    # the fit error is the encoder noise (5e-5 rad); another plant fits far worse
    assert nominal.metrics["rms_error"] == pytest.approx(5e-5, rel=0.05)
    for other in ("friction_low", "inertia_high"):
        assert replayed[other].metrics["rms_error"] > 50 * nominal.metrics["rms_error"]


def test_a_table_scenario_exports_to_ssp_with_its_table(tmp_path):
    system = load_system(load("replay"))
    package = export_ssp(system, tmp_path / "replay.ssp")
    recording = system.components["recording"].fmu_path
    with zipfile.ZipFile(package) as archive:
        carried = archive.read(f"resources/{recording.name}")
    assert carried == recording.read_bytes()
    with zipfile.ZipFile(io.BytesIO(carried)) as fmu:
        assert fmu.read("resources/table.csv") == (BUNDLED_DIR / "replay_recording.csv").read_bytes()


def test_a_table_scenario_in_a_container_runs_the_masters_run_bit_for_bit(tmp_path):
    stop = 0.5
    system = load_system(load("replay", stop=stop))
    out = tmp_path / "replay_loop.fmu"
    export_container(system, out, "as_recorded")
    assert validate_fmu(str(out)) == []
    ours = simulate(system, "as_recorded")
    theirs = simulate_fmu(str(out), stop_time=stop, output=["plant_q", "recording_q"],
                          output_interval=system.experiment.step)
    np.testing.assert_array_equal(theirs["plant_q"], ours.signals["position"])
    np.testing.assert_array_equal(theirs["recording_q"], ours.signals["reference"])
    assert np.ptp(ours.signals["position"]) > 1e-3


def test_the_table_fmus_code_runs_on_every_cpython_it_claims(table_fmu, tmp_path):
    pytest.importorskip("vermin", reason="vermin is in the test extras: pip install -e '.[test]'")
    folder = Path(extract(str(table_fmu), str(tmp_path / "extracted")))
    target = "{}.{}-".format(*native_layer.MIN_PYTHON)
    result = subprocess.run([sys.executable, "-c", "import sys, vermin; sys.exit(vermin.main())", "--no-tips",
                             "--violations", f"-t={target}", "--eval-annotations", "--feature", "union-types",
                             str(folder / "resources")], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Analyzing" in result.stdout
    assert (folder / "resources" / "table.csv").read_text() == TABLE


def test_the_table_fmu_saves_and_restores_its_state(table_fmu, tmp_path):
    from fmpy.fmi2 import FMU2Slave

    description = read_model_description(str(table_fmu))
    vr = {v.name: v.valueReference for v in description.modelVariables}
    fmu = FMU2Slave(guid=description.guid, unzipDirectory=extract(str(table_fmu), str(tmp_path / "x")),
                    modelIdentifier=description.coSimulation.modelIdentifier, instanceName="state")
    fmu.instantiate()
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.setInteger([vr["interpolation"]], [3])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        outputs = [vr[name] for name in ("q", "q_der", "q_der2", "tau")]
        for k in range(5):
            fmu.doStep(currentCommunicationPoint=0.1 * k, communicationStepSize=0.1)
        state = fmu.serializeFMUstate(fmu.getFMUstate())
        for k in range(5, 12):
            fmu.doStep(currentCommunicationPoint=0.1 * k, communicationStepSize=0.1)
        later = fmu.getReal(outputs)
        fmu.setFMUstate(fmu.deSerializeFMUstate(state))
        assert fmu.getReal(outputs) == pytest.approx(list(player(interpolation=3).evaluate(0.5).values())[:3]
                                                     + [player(interpolation=3).evaluate(0.5)["tau"]], abs=1e-15)
        for k in range(5, 12):
            fmu.doStep(currentCommunicationPoint=0.1 * k, communicationStepSize=0.1)
        assert fmu.getReal(outputs) == later
        fmu.terminate()
    finally:
        fmu.freeInstance()
