"""The native FMUs' win64 DLLs, loaded by a plain C host built with MinGW-w64 and run under Wine.

The closed-loop host ``tests/c_host/loop_host.c`` is one source for both platforms: built
with gcc it loads ``binaries/linux64/*.so``, built with MinGW-w64 it loads
``binaries/win64/*.dll`` under Wine. Both run the same loop and their rows are compared.
Arithmetic alone gives the same bits on both (the test model); the C library's math
functions do not: Wine's sin and cos differ from glibc's in the last bit at a few points
of the reference, and the friction law's functions too, which the closed loop then carries
on (measured over the paper's first 2 s: q within 1.3e-8 rad, tau within 5.7e-7 N.m).
Skipped, with the reason, without MinGW-w64 or Wine.
"""
import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from servo_cosim import build_fmus
from servo_cosim.fmu_src.native_fmus import toolchains

HOST = Path(__file__).resolve().parent / "c_host" / "loop_host.c"
TEST_MODEL = Path(__file__).resolve().parent / "native_test_model"
MINGW = shutil.which("x86_64-w64-mingw32-gcc")
WINE = shutil.which("wine")

pytestmark = [
    pytest.mark.skipif(MINGW is None, reason="MinGW-w64 is not installed (apt-get install gcc-mingw-w64-x86-64)"),
    pytest.mark.skipif(WINE is None, reason="Wine is not installed (apt-get install wine64 wine)"),
]


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    """The loop host for linux64 and for win64: {platform: path}."""
    folder = tmp_path_factory.mktemp("loop_host")
    linux, windows = folder / "loop_host", folder / "loop_host.exe"
    subprocess.run(["gcc", "-O2", "-Wall", "-o", str(linux), str(HOST), "-ldl"], check=True)
    subprocess.run([MINGW, "-O2", "-Wall", "-D__USE_MINGW_ANSI_STDIO=1", "-static-libgcc", "-o", str(windows),
                    str(HOST)], check=True)
    return {"linux64": linux, "win64": windows}


@pytest.fixture(scope="module")
def wine_env():
    """Wine's environment: one prefix for the tests (made on first use), no debugger, no noise."""
    prefix = Path(tempfile.gettempdir()) / f"servo-cosim-wine-{os.getuid()}"
    env = dict(os.environ, WINEPREFIX=str(prefix), WINEDEBUG="-all", WINEDLLOVERRIDES="winedbg.exe=d")
    yield env
    subprocess.run(["wineserver", "-k"], env=env, capture_output=True)


def run_loop(hosts, wine_env, platform, h, n_steps, fmus, links, outputs, parameters=""):
    """The loop host's rows for ``platform``: a list of lists of floats."""
    if platform == "win64":
        arguments = [WINE, str(hosts["win64"])]
        folders = ["Z:" + str(folder).replace("/", "\\") for _, folder, _ in fmus]
    else:
        arguments, folders = [str(hosts["linux64"])], [str(folder) for _, folder, _ in fmus]
    arguments += [repr(h), str(n_steps), str(len(fmus))]
    for (identifier, _, guid), folder in zip(fmus, folders):
        arguments += [identifier, folder, guid]
    arguments += [links, outputs, parameters]
    done = subprocess.run(arguments, capture_output=True, text=True, env=wine_env if platform == "win64" else None,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = [[float(x) for x in line.split(",")] for line in done.stdout.splitlines() if line]
    assert len(rows) == n_steps + 1, done.stderr[-2000:]
    return rows


def test_the_test_models_dll_runs_a_loop_under_wine_as_the_linux_binary_does(tmp_path, hosts, wine_env):
    generated = tmp_path / "generated"
    generated.mkdir()
    (generated / "Accumulator_glue.c").write_text(toolchains.glue_source("Accumulator", "{loop}"))
    for platform, extension in (("linux64", ".so"), ("win64", ".dll")):
        binary = tmp_path / "fmu" / "binaries" / platform / f"Accumulator{extension}"
        binary.parent.mkdir(parents=True)
        toolchains.compile_binary(platform, "Accumulator", generated, binary, core=TEST_MODEL)
    (tmp_path / "fmu" / "resources").mkdir()
    fmus = [("Accumulator", tmp_path / "fmu", "{loop}")] * 2
    # a chain of two instances: y0 integrates 0.7 * 0.3, y1 integrates 1.3 * y0
    arguments = (1e-3, 200, fmus, "0:1>1:0", "0:1,1:1,1:2", "0:3=0.7,1:3=1.3,0:0=0.3")
    linux = run_loop(hosts, wine_env, "linux64", *arguments)
    assert linux[-1][3] == 200.0 and linux[-1][2] > 0.0  # every step ran, and moved the chain
    assert run_loop(hosts, wine_env, "win64", *arguments) == linux


def _native_fmus_built(dest):
    missing = [name for name in build_fmus.FMUS if not build_fmus.has_native_core(name)]
    if missing:
        pytest.skip(f"no native C core yet for {', '.join(missing)}")
    return build_fmus.build_native(None, dest)


def test_the_native_closed_loop_runs_under_wine_as_on_linux_up_to_the_c_librarys_last_bits(tmp_path, hosts,
                                                                                            wine_env):
    built = _native_fmus_built(tmp_path / "native")
    fmus, md = [], {}
    for path in built:
        folder = tmp_path / path.stem
        with zipfile.ZipFile(path) as archive:
            archive.extractall(folder)
        description = read_model_description(str(folder / "modelDescription.xml"))
        md[path.stem] = {v.name: v.valueReference for v in description.modelVariables}
        fmus.append((path.stem, folder, description.guid))
    order = [name for name, _, _ in fmus]
    k = {name: order.index(name) for name in order}
    ref, ctrl, plant = "ReferenceTrajectory", "FuzzyFrictionController", "FrictionJoint"
    links = [(ref, "q_ref", ctrl, "q_ref"), (ref, "qd_ref", ctrl, "qd_ref"), (ref, "qdd_ref", ctrl, "qdd_ref"),
             (plant, "q_measured", ctrl, "q"), (plant, "qd", ctrl, "qd"), (ctrl, "tau", plant, "tau")]
    # Gauss-Seidel: the trajectory, the controller, then the plant (the README's order)
    fmus = [fmus[k[ref]], fmus[k[ctrl]], fmus[k[plant]]]
    position = {ref: 0, ctrl: 1, plant: 2}
    text = ",".join(f"{position[a]}:{md[a][x]}>{position[b]}:{md[b][y]}" for a, x, b, y in links)
    outputs = ",".join(f"{position[a]}:{md[a][x]}" for a, x in
                       [(plant, "q"), (plant, "qd"), (ctrl, "tau"), (ctrl, "z_hat"), (ref, "q_ref")])
    linux = run_loop(hosts, wine_env, "linux64", 1e-3, 2000, fmus, text, outputs)
    assert any(row[1] != 0.0 for row in linux)  # the joint moved
    wine = run_loop(hosts, wine_env, "win64", 1e-3, 2000, fmus, text, outputs)
    assert [row[0] for row in wine] == [row[0] for row in linux]
    worst = [max(abs(w[j] - l[j]) for w, l in zip(wine, linux)) for j in range(1, 6)]
    q, qd, tau, z_hat, q_ref = worst
    assert q < 1e-7 and tau < 1e-5 and z_hat < 1e-8 and q_ref <= 2 ** -52, worst  # [rad], [N.m], [rad], [rad]
    assert sum(w == l for w, l in zip(wine, linux)) > 100  # the first steps to the bit


@pytest.fixture(scope="module")
def native_fmus(tmp_path_factory):
    """The three native FMUs, extracted: {name: (folder, GUID, {variable: value reference})}."""
    folder = tmp_path_factory.mktemp("native_fmus")
    out = {}
    for path in _native_fmus_built(folder / "built"):
        target = folder / path.stem
        with zipfile.ZipFile(path) as archive:
            archive.extractall(target)
        description = read_model_description(str(target / "modelDescription.xml"))
        out[path.stem] = (target, description.guid, {v.name: v.valueReference for v in description.modelVariables})
    return out


def test_the_fuzz_harness_host_drives_every_native_dll_under_wine_as_on_linux(native_fmus, tmp_path, wine_env):
    from script_host import compile_host, run_script

    hosts = {p: compile_host(tmp_path, p) for p in ("linux64", "win64")}
    outputs = {"FrictionJoint": "q", "FuzzyFrictionController": "tau", "ReferenceTrajectory": "q_ref"}
    for name, (folder, guid, vr) in native_fmus.items():
        def script(folder_text, location):
            return [f"load {name} {folder_text}", f"new {name} {guid} {location}", "setup 0 -", "enter", "exit",
                    "step 0 0.001", "step 0.001 0.001", f"getr {vr[outputs[name]]}", "get 0", "save 0",
                    "step 0.5 0.001",  # not the instance's time: refused
                    "set 0", "step 0.002 0.001", f"getr {vr[outputs[name]]}", "terminate", "free"]
        windows = "Z:" + str(folder).replace("/", "\\")
        linux = run_script(hosts["linux64"], script(folder, (folder / "resources").as_uri()))
        wine = run_script(hosts["win64"], script(windows, f"file:///Z:{folder}/resources"), wine=wine_env)
        assert wine.returncode == linux.returncode == 0, wine.stdout[-2000:]
        assert [(c.command, c.status) for c in wine.calls] == [(c.command, c.status) for c in linux.calls]
        assert [c.status for c in linux.calls if c.command == "step"] == ["OK", "OK", "Error", "OK"]
        refused = [c for c in wine.calls if c.command == "step" and c.status == "Error"][0]
        assert "communication point 0.5 s is not the instance's time 0.002 s" in refused.texts[0]
        # the serialized state of the DLL restores in the linux64 binary: one layout on both platforms
        saved = next(c for c in wine.calls if c.command == "save").rest.split(" ", 1)[1]
        restored = run_script(hosts["linux64"], [f"load {name} {folder}",
                                                 f"new {name} {guid} {(folder / 'resources').as_uri()}",
                                                 f"restore 0 {saved}", "set 0", f"getr {vr[outputs[name]]}"])
        assert [c.status for c in restored.calls[1:]] == ["ok", "OK", "OK", "OK"], restored.stdout[-2000:]
        value_after_two_steps = next(c for c in wine.calls if c.command == "getr").rest
        assert restored.calls[-1].rest == value_after_two_steps
