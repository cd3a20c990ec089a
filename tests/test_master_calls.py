"""How the master calls the FMUs: GIL policy per FMU, chunked stepping, stop checks.

The master calls a pythonfmu FMU's functions with the GIL held (a
``ctypes.PyDLL`` view) and any other FMU's with it released (``CDLL``); the
two must give the same numbers, from the Python loop and from the C loop
(tests/test_stepping.py compares the two loops). Steps run in chunks whose length follows the
measured speed; the recorded results must not depend on where the chunks
end, and slow steps must shorten the chunks so a stop request is seen soon.
"""
import subprocess
import time
import types

import numpy as np
import pytest

from servo_cosim.scenarios.engine import master as master_module
from servo_cosim.scenarios.engine.fmus import Unpacked, load_system
from servo_cosim.scenarios.engine.master import Master, _keeps_gil
from servo_cosim.scenarios.language.scenario import load


def run_toy(toy_scenario, chunk=500, native_loop=True, **options):
    scenario = load(toy_scenario(**{k: v for k, v in options.items() if k in ("ordering", "delay", "stop")}))
    scenario.decimation = options.get("decimation", 1)
    system = load_system(scenario)
    with Unpacked(system) as unpacked:
        result = Master(system, "fast", unpacked.dirs, native_loop=native_loop).run(chunk=chunk)
    assert result.status == "ok", result.message
    assert result.stepping == ("C" if native_loop else "Python")
    return result


def assert_same(a, b):
    np.testing.assert_array_equal(a.data, b.data)
    assert a.signals.keys() == b.signals.keys()
    for name in a.signals:
        np.testing.assert_array_equal(a.signals[name], b.signals[name])


# -- which FMUs keep the GIL ------------------------------------------------------------------------

def keeps_gil_by_component(system):
    """``_keeps_gil`` of each component's FMU, loaded as the master loads it (not instantiated)."""
    from fmpy.fmi2 import FMU2Slave
    keeps = {}
    with Unpacked(system) as unpacked:
        for name, c in system.components.items():
            fmu = FMU2Slave(guid=c.guid, modelIdentifier=c.model_identifier,
                            unzipDirectory=unpacked.dirs[c.fmu_path], instanceName=name)
            keeps[name] = _keeps_gil(fmu)
            fmu.freeLibrary()
    return keeps


def test_servo_cosim_fmus_behind_the_native_layer_keep_the_gil():
    keeps = keeps_gil_by_component(load_system(load("paper", stop=0.01)))
    assert keeps == {"controller": True, "plant": True, "reference": True}


def test_plain_pythonfmu_fmus_keep_the_gil(toy_scenario):
    keeps = keeps_gil_by_component(load_system(load(toy_scenario())))
    assert keeps == {"controller": True, "plant": True, "clock": True}


@pytest.fixture
def native_library(tmp_path):
    """A shared library with an FMI-like function and no Python in it (compiled with gcc)."""
    source = tmp_path / "native.c"
    source.write_text("int fmi2DoStep(void *c, double t, double h, int last) { return 0; }\n")
    library = tmp_path / "binaries" / "linux64" / "Native.so"
    library.parent.mkdir(parents=True)
    subprocess.run(["gcc", "-shared", "-fPIC", "-o", str(library), str(source)], check=True)
    return library


def fake_fmu(unzipped, library):
    return types.SimpleNamespace(unzipDirectory=str(unzipped), dll=types.SimpleNamespace(_name=str(library)))


def test_a_native_fmu_releases_the_gil_even_with_a_slavemodule_file(native_library, tmp_path):
    assert not _keeps_gil(fake_fmu(tmp_path, native_library))
    (tmp_path / "resources").mkdir()
    (tmp_path / "resources" / "slavemodule.txt").write_text("not_really_python\n")
    assert not _keeps_gil(fake_fmu(tmp_path, native_library))


def test_a_pythonfmu_binary_without_the_slave_module_file_releases_the_gil(tmp_path):
    from fmpy import extract
    system = load_system(load("paper", stop=0.01))
    component = system.components["plant"]
    folder = extract(str(component.fmu_path), str(tmp_path / "fmu"))
    library = f"{folder}/binaries/linux64/{component.model_identifier}.so"
    assert _keeps_gil(fake_fmu(folder, library))
    (tmp_path / "fmu" / "resources" / "slavemodule.txt").unlink()
    assert not _keeps_gil(fake_fmu(folder, library))


@pytest.mark.parametrize("native_loop", [False, True], ids=["python loop", "C loop"])
@pytest.mark.parametrize("ordering, delay", [("gauss-seidel", 0), ("gauss-seidel", 2), ("jacobi", 0)])
def test_calls_with_the_gil_released_give_the_same_results(toy_scenario, monkeypatch, ordering, delay,
                                                           native_loop):
    kept = run_toy(toy_scenario, native_loop=native_loop, ordering=ordering, delay=delay)
    monkeypatch.setattr(master_module, "_keeps_gil", lambda fmu: False)
    released = run_toy(toy_scenario, native_loop=native_loop, ordering=ordering, delay=delay)
    assert_same(released, kept)


@pytest.mark.parametrize("native_loop", [False, True], ids=["python loop", "C loop"])
def test_the_paper_loop_with_the_gil_released_gives_the_same_results(monkeypatch, native_loop):
    system = load_system(load("paper", stop=0.3))
    with Unpacked(system) as unpacked:
        kept = Master(system, "fuzzy_observer", unpacked.dirs, native_loop=native_loop).run()
        monkeypatch.setattr(master_module, "_keeps_gil", lambda fmu: False)
        released = Master(system, "fuzzy_observer", unpacked.dirs, native_loop=native_loop).run()
    assert kept.status == released.status == "ok"
    assert_same(released, kept)


# -- chunks ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("native_loop", [False, True], ids=["python loop", "C loop"])
@pytest.mark.parametrize("ordering, delay", [("gauss-seidel", 0), ("gauss-seidel", 3), ("jacobi", 1)])
def test_results_do_not_depend_on_where_the_chunks_end(toy_scenario, ordering, delay, native_loop):
    # decimation 7 against chunks of 1, 3, 10 and 500 steps: rows and chunk ends fall everywhere
    runs = [run_toy(toy_scenario, chunk=chunk, native_loop=native_loop, ordering=ordering, delay=delay,
                    decimation=7)
            for chunk in (500, 1, 3, 10)]
    for other in runs[1:]:
        assert_same(other, runs[0])
    full = run_toy(toy_scenario, native_loop=native_loop, ordering=ordering, delay=delay)
    np.testing.assert_array_equal(runs[0].data, full.data[::7])
    np.testing.assert_array_equal(runs[0].signals["position"], full.signals["position"])


class SlowSteps(Master):
    """A master whose plant takes 20 ms per doStep (a diverging run slows down like this)."""

    def _plan(self, instances):
        plan = super()._plan(instances)
        real_do_step = plan[1].do_step

        def do_step(*args):
            time.sleep(0.02)
            return real_do_step(*args)
        plan[1] = plan[1]._replace(do_step=do_step)
        return plan


def test_slow_steps_shorten_the_chunks_so_a_stop_request_is_seen_soon(toy_scenario):
    system = load_system(load(toy_scenario()))
    polls = []

    def should_stop():
        polls.append(time.perf_counter())
        return len(polls) == 3
    with Unpacked(system) as unpacked:
        result = SlowSteps(system, "fast", unpacked.dirs).run(should_stop=should_stop, chunk=500)
    # 100 steps of at least 20 ms: with 500-step chunks the only check would come at the end
    assert result.status == "interrupted" and "on request" in result.message
    # a first chunk of 10 steps, then chunks of about POLL_INTERVAL (0.05 s) = 2-3 slow steps
    assert result.steps_done <= 10 + 2 * 3
    assert len(result.signals["position"]) == result.steps_done + 1
    assert np.isfinite(result.signals["position"]).all()
