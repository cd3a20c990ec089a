"""Output files are whole or absent: a writer stopped half way leaves the previous file and no temporary file."""
import io
import os
from pathlib import Path
import re
import subprocess
import sys

import numpy as np
import pytest

from servo_cosim.scenarios.output import results
from servo_cosim.scenarios.output.figures import save_figure
from servo_cosim.scenarios.output.results import CsvWriter, atomic_write, read_csv, write_csv, write_summary

ROOT = Path(__file__).resolve().parents[1]


def leftovers(folder):
    return sorted(p.name for p in Path(folder).iterdir() if p.name.endswith(".tmp"))


def test_an_interrupted_writer_leaves_the_previous_file(tmp_path):
    target = tmp_path / "summary.json"
    target.write_text("previous\n")
    with pytest.raises(KeyboardInterrupt):
        with atomic_write(target) as handle:
            handle.write("half of the new cont")
            raise KeyboardInterrupt
    assert target.read_text() == "previous\n"
    assert leftovers(tmp_path) == []


def test_a_finished_writer_replaces_the_file_with_plain_permissions(tmp_path):
    target = tmp_path / "sub" / "a.txt"  # the folder is created
    with atomic_write(target) as handle:
        handle.write("new\n")
    assert target.read_text() == "new\n" and leftovers(target.parent) == []
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask  # as open() would make it, not mkstemp's 0600


class HalfWriter:
    """A file whose write puts half the text on disk, then fails as a full disk would."""

    def __init__(self, handle):
        self.handle = handle

    def write(self, text):
        self.handle.write(text[:len(text) // 2])
        self.handle.flush()
        raise OSError(28, "No space left on device")

    def __getattr__(self, name):
        return getattr(self.handle, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.handle.close()


def test_write_summary_failing_mid_way_keeps_the_previous_summary(tmp_path, monkeypatch):
    target = tmp_path / "summary.json"
    write_summary(target, {"complete": True, "runs": []})
    before = target.read_bytes()
    real_fdopen = os.fdopen
    monkeypatch.setattr(os, "fdopen", lambda *args, **kwargs: HalfWriter(real_fdopen(*args, **kwargs)))
    with pytest.raises(OSError):
        write_summary(target, {"complete": False, "runs": [{"name": "x", "status": "interrupted"}]})
    assert target.read_bytes() == before and leftovers(tmp_path) == []


def test_write_csv_interrupted_mid_way_keeps_the_previous_csv(tmp_path, monkeypatch):
    target = tmp_path / "run.csv"
    write_csv(target, ["time", "a"], np.array([[0.0, 1.0], [1.0, 2.0]]))
    before = target.read_bytes()

    def rows_then_stop(data):
        raise KeyboardInterrupt  # Ctrl-C while the rows are formatted, the header already written

    monkeypatch.setattr(results, "csv_rows", rows_then_stop)
    with pytest.raises(KeyboardInterrupt):
        write_csv(target, ["time", "a"], np.zeros((5, 2)))
    assert target.read_bytes() == before and leftovers(tmp_path) == []


def test_save_figure_interrupted_keeps_the_previous_png(tmp_path):
    class FailingFigure:
        def savefig(self, handle, format, **options):
            assert format == "png"
            handle.write(b"\x89PNG half")
            raise RuntimeError("renderer failed")

    target = tmp_path / "run.png"
    target.write_bytes(b"previous png")
    with pytest.raises(RuntimeError):
        save_figure(FailingFigure(), target, dpi=110)
    assert target.read_bytes() == b"previous png" and leftovers(tmp_path) == []


def test_save_figure_writes_a_png(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    figure = plt.figure(figsize=(1, 1))
    save_figure(figure, tmp_path / "f.png", dpi=50)
    plt.close(figure)
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG" and leftovers(tmp_path) == []


def test_streamed_csv_equals_the_one_shot_csv(tmp_path):
    data = np.random.default_rng(1).normal(size=(23, 4))
    data[-1, 2:] = np.nan
    write_csv(tmp_path / "once.csv", ["time", "a", "b", "c"], data)
    with CsvWriter(tmp_path / "streamed.csv") as csv:
        for block in (data[:10], data[10:10], data[10:]):  # an empty block too
            csv.write(["time", "a", "b", "c"], block)
        assert not (tmp_path / "streamed.csv").exists()  # published only when closed
    assert (tmp_path / "streamed.csv").read_bytes() == (tmp_path / "once.csv").read_bytes()
    assert leftovers(tmp_path) == []


def test_streamed_csv_keeps_its_whole_rows_on_ctrl_c(tmp_path):
    target = tmp_path / "run.csv"
    with pytest.raises(KeyboardInterrupt):
        with CsvWriter(target) as csv:
            csv.write(["time", "a"], np.array([[0.0, 1.0], [0.5, 2.0]]))
            temporary = next(tmp_path.glob(".run.csv.*.tmp"))
            assert temporary.read_text() == "time,a\n0.0,1.0\n0.5,2.0\n"  # flushed: readable while running
            csv._handle.write("1,3")  # half a row, as if Ctrl-C came in the middle of a block
            raise KeyboardInterrupt
    columns, data = read_csv(target)
    assert columns == ["time", "a"] and data.tolist() == [[0.0, 1.0], [0.5, 2.0]]
    assert leftovers(tmp_path) == []


def test_streamed_csv_failing_otherwise_leaves_the_previous_file(tmp_path):
    target = tmp_path / "run.csv"
    target.write_text("time,a\n0,9\n")
    with pytest.raises(OSError):
        with CsvWriter(target) as csv:
            csv.write(["time", "a"], np.array([[0.0, 1.0]]))
            raise OSError(28, "No space left on device")
    assert target.read_text() == "time,a\n0,9\n" and leftovers(tmp_path) == []


BUILD_INTERRUPTED = """
import sys
from servo_cosim import build_fmus
dest = sys.argv[1]
build_fmus.build(["ReferenceTrajectory"], dest)
with open(dest + "/before", "wb") as handle:
    handle.write(open(dest + "/ReferenceTrajectory.fmu", "rb").read())

def interrupted(*args, **kwargs):
    raise KeyboardInterrupt

build_fmus.add_native_layer = interrupted  # Ctrl-C during the last stage of the build
try:
    build_fmus.build(["ReferenceTrajectory"], dest)
except KeyboardInterrupt:
    sys.exit(0)
sys.exit(1)
"""


def test_an_interrupted_fmu_build_keeps_the_previous_fmu(tmp_path):
    # in a fresh process: pythonfmu's builder is not reliable in a process that has run FMUs
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    subprocess.run([sys.executable, "-c", BUILD_INTERRUPTED, str(tmp_path)], check=True, env=env, timeout=600)
    assert (tmp_path / "ReferenceTrajectory.fmu").read_bytes() == (tmp_path / "before").read_bytes()
    # no staging left; the documentation page of the first build is still there, alone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ReferenceTrajectory.fmu", "before", "documentation"]
    assert [p.name for p in (tmp_path / "documentation").iterdir()] == ["ReferenceTrajectory.html"]


def test_every_output_file_goes_through_the_helper():
    """No module of scenarios/ writes a file but through servo_cosim.scenarios.output.results (atomic_write, save_figure, CsvWriter)."""
    raw = re.compile(r"\.savefig\(|\.write_text\(|\.write_bytes\(|open\([^)]*[\"'][wa]b?[\"']")
    offenders = []
    for path in sorted((ROOT / "scenarios").rglob("*.py")):
        if path.relative_to(ROOT).as_posix() in ("scenarios/output/results.py", "scenarios/output/figures.py"):
            continue  # the helpers themselves
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if raw.search(line):
                offenders.append(f"{path.name}:{number}: {line.strip()}")
    assert offenders == []


def test_csv_rows_write_each_value_as_its_repr_and_read_back_exactly():
    # every magnitude of a double, signed zeros, NaN and infinities, shapes down to one value and no rows
    rng = np.random.default_rng(7)
    for shape in [(0, 3), (1, 1), (9, 11), (300, 4)]:
        data = rng.standard_normal(shape) * 10.0 ** rng.integers(-320, 308, shape)
        data.flat[:4] = [np.nan, np.inf, -np.inf, -0.0][:data.size]
        text = results.csv_rows(data)
        assert text == "".join(",".join(map(repr, row)) + "\n" for row in data.tolist()), shape
        back = np.array([[float(x) for x in line.split(",")] for line in text.splitlines()]).reshape(shape)
        assert back.tobytes() == data.tobytes(), shape  # bit for bit, the sign of zero and NaN included
