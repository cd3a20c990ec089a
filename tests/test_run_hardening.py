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


def test_a_stop_request_is_told_by_the_signals_of_this_command_not_of_an_earlier_one(toy_scenario, tmp_path,
                                                                                       monkeypatch):
    import signal
    from servo_cosim.scenarios.workflows import processes
    monkeypatch.setattr(processes, "_stop_signals", [signal.SIGTERM])  # an earlier command in this process
    _stop_run_early(monkeypatch, "fast")  # a stop request polled, no signal: Ctrl-C's status
    out = tmp_path / "out"
    assert main(["run", str(toy_scenario(stop=100.0)), "--out", str(out), "--jobs", "1", "--no-plots"]) == 130


def test_a_partial_baseline_gives_no_run_a_ratio(toy_scenario, tmp_path, monkeypatch):
    _stop_run_early(monkeypatch, "slow")
    out = tmp_path / "out"
    assert main(["run", str(toy_scenario(stop=100.0)), "--out", str(out), "--jobs", "1", "--no-plots"]) == 130
    assert [e["improvement_over_baseline"] for e in json.loads((out / "summary.json").read_text())["runs"]] == [
        None, None]


@pytest.mark.parametrize("fast_fmus", [False, True])
def test_a_diverged_run_is_hatched_and_labelled_partial_in_the_comparison(toy_scenario, tmp_path, monkeypatch,
                                                                          fast_fmus):
    if fast_fmus:  # chunks as long as they may be (the native FMUs step this fast): the bound still stops the run
        from servo_cosim.scenarios.engine import master
        monkeypatch.setattr(master, "POLL_INTERVAL", 1e9)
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


# -- one command per output folder, checked before anything runs ----------------------------------

def test_a_second_run_into_a_folder_in_use_is_refused_before_it_touches_it(toy_scenario, tmp_path, capsys):
    from folder_holder import held_by_another_process

    out = tmp_path / "out"
    with held_by_another_process(out) as [pid]:
        assert main(["run", str(toy_scenario()), "--out", str(out), "--no-plots"]) == 2
        err = capsys.readouterr().err
        assert f"servo-cosim: error: --out: {out} is in use: process {pid} (another servo-cosim command)" in err
        assert sorted(p.name for p in out.iterdir()) == [".servo-cosim.lock"]  # nothing of the second run
    # a holder killed outright leaves no lock behind
    assert main(["run", str(toy_scenario()), "--out", str(out), "--no-plots"]) == 0


def test_an_out_that_cannot_be_written_is_refused_before_the_fmus_are_built(toy_scenario, monkeypatch, capsys):
    import sys
    import servo_cosim.scenarios.cli.run as run_command
    if not sys.platform.startswith("linux"):
        pytest.skip("/proc is Linux's")

    def built(*args, **kwargs):
        raise AssertionError("the FMUs were built before --out was checked")
    monkeypatch.setattr(run_command, "bound_system", built)
    assert main(["run", str(toy_scenario()), "--out", "/proc/servo-cosim-results", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("servo-cosim: error: --out: ")
    assert "/proc" in err[0] and "give a folder you can write to" in err[0]


class _FullDisk:
    """A file on a disk with ``room`` bytes free: writes beyond fail with ENOSPC, and so does closing it with
    unwritten data (as a buffered file's flush does)."""

    def __init__(self, handle, room):
        self.handle, self.room, self.pending = handle, room, False

    def write(self, text):
        if len(text) > self.room:
            self.pending = True
            raise OSError(errno.ENOSPC, "No space left on device")
        self.room -= len(text)
        return self.handle.write(text)

    def close(self):
        self.handle.close()
        if self.pending:
            self.pending = False
            raise OSError(errno.ENOSPC, "No space left on device")

    def __getattr__(self, name):
        return getattr(self.handle, name)

    def __enter__(self):
        return self

    def __exit__(self, *exception):
        self.close()


def test_a_full_disk_gives_one_line_exit_1_no_hidden_file_and_a_summary_that_says_so(toy_scenario, tmp_path,
                                                                                     monkeypatch, capsys):
    import servo_cosim.scenarios.output.results as results
    real = results._temporary

    def temporary(path, binary):
        handle, name = real(path, binary)
        return (_FullDisk(handle, 3000) if path.suffix == ".csv" else handle), name
    monkeypatch.setattr(results, "_temporary", temporary)
    out = tmp_path / "out"
    assert main(["run", str(toy_scenario(stop=100.0)), "--out", str(out), "--jobs", "1", "--no-plots"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["servo-cosim: error: cannot write the results: [Errno 28] No space left on device"]
    assert not list(out.glob(".*.tmp")) and not list(out.glob("*.csv"))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False
    assert summary["error"] == "writing the results failed: [Errno 28] No space left on device"
    assert {entry["status"] for entry in summary["runs"]} == {"failed"}


# -- counts out of range: one line, exit 2, never a traceback -------------------------------------

@pytest.mark.parametrize("edit, options, expected", [
    (("[record]", "[record]\ndecimation = 9223372036854775808"), [],
     "record.decimation: expected decimation = N, keep every N-th step (1 <= N <= 1000000000); got 9223372036854775808"),
    (("delay = 0", "delay = 9223372036854775808"), [], "connections[3].delay: expected delay = N"),
    (("delay = 0", "delay = 101"), [], "got 101, more than the run's 100 steps"),
    (None, ["--stop-time", "1e300", "--step", "1e-300"],
     "experiment.stop (--stop-time): (stop - start) / step = inf steps, more than the 1000000000 a run may have"),
    (None, ["--stop-time", "1e7", "--step", "0.001"], "= 1e+10 steps, more than the 1000000000 a run may have"),
])
def test_a_count_out_of_range_is_one_line_and_exit_2(toy_scenario, tmp_path, capsys, edit, options, expected):
    path = toy_scenario()
    if edit is not None:
        assert edit[0] in path.read_text()
        path.write_text(path.read_text().replace(*edit))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots", *options]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("servo-cosim: error: ") and expected in err[0], err


def test_a_design_grid_too_fine_for_memory_is_refused(tmp_path, capsys):
    from servo_cosim.scenarios import BUNDLED_DIR
    params = BUNDLED_DIR / "parameters" / "identified_default.toml"
    assert main(["design", "--params", str(params), "--points", "99999999999", "--out", str(tmp_path)]) == 2
    assert "points_per_interval = 99999999999: expected 2..1000000" in capsys.readouterr().err


# -- a malformed reference CSV: bad input, not a mismatch ------------------------------------------

@pytest.mark.parametrize("content, why", [
    ("time,a\n0,1\n0.1,x\n", "could not convert string 'x' to float64"),
    ("time,a\n0,1\n0.1\n", "the number of columns changed from 2 to 1"),
    ("", "its header must begin with 'time'"),
    ("time,a\n", "it has no row of values"),
    ("time,a,b\n0,1\n", "its header names 3 columns, its rows hold 2 values"),
    (b"\x89PNG\r\n\x1a\n\xff\xfe", "it is not text"),
])
def test_a_malformed_reference_is_one_line_and_exit_2_before_any_run(toy_scenario, tmp_path, monkeypatch, capsys,
                                                                     content, why):
    import servo_cosim.scenarios.cli.check as check_command
    reference = tmp_path / "ref.csv"
    reference.write_bytes(content if isinstance(content, bytes) else content.encode())

    def ran(*args, **kwargs):
        raise AssertionError("the scenario ran before its reference was read")
    monkeypatch.setattr(check_command, "simulate", ran)
    assert main(["check", str(toy_scenario()), "--reference", str(reference)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"servo-cosim: error: --reference: {reference} is not a reference CSV: {why}")
    assert err[0].endswith("write it again with `servo-cosim check " + str(toy_scenario()) + " --update` (or restore it)")


def test_a_streamed_csv_on_a_full_disk_leaves_no_temporary_file(tmp_path, monkeypatch):
    import numpy as np
    import servo_cosim.scenarios.output.results as results
    real = results._temporary
    monkeypatch.setattr(results, "_temporary", _on_a_full_disk(real, 100))
    with pytest.raises(OSError):
        with results.CsvWriter(tmp_path / "run.csv") as rows:
            rows.write(["time", "x"], np.zeros((100, 2)))
    assert list(tmp_path.iterdir()) == []


def _on_a_full_disk(real, room):
    def temporary(path, binary):
        handle, name = real(path, binary)
        return _FullDisk(handle, room), name
    return temporary
