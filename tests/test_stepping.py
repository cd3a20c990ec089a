"""The master's C stepping loop (scenarios/engine/native/stepping.c): same results as the Python loop.

Every case runs the same run twice, with the C loop and with the Python
loop (``Master(..., native_loop=False)``), and compares the recorded rows and
the metric signals bit for bit; failures must stop both at the same step with
the same message. The library is built by ``load_system`` (as for a real
run); the fallback cases build copies in temporary folders.
"""
import math
import shutil
import textwrap

import numpy as np
import pytest

from servo_cosim.scenarios.engine import master as master_module
from servo_cosim.scenarios.engine import stepping
from servo_cosim.scenarios.engine.fmus import Unpacked, load_system
from servo_cosim.scenarios.engine.master import Master
from servo_cosim.scenarios.language.scenario import load

if shutil.which("gcc") is None:
    pytest.skip("gcc not found on the PATH: the C stepping loop cannot be built", allow_module_level=True)


def both(system, run, chunk=500, **options):
    """``(C loop result, Python loop result)`` of one run."""
    with Unpacked(system) as unpacked:
        native = Master(system, run, unpacked.dirs, **options).run(chunk=chunk)
        python = Master(system, run, unpacked.dirs, native_loop=False, **options).run(chunk=chunk)
    assert native.stepping == "C" and python.stepping == "Python"
    return native, python


def assert_same(a, b):
    assert (a.status, a.message, a.steps_done, a.freed) == (b.status, b.message, b.steps_done, b.freed)
    assert a.columns == b.columns
    np.testing.assert_array_equal(a.data, b.data)
    assert a.signals.keys() == b.signals.keys()
    for name in a.signals:
        np.testing.assert_array_equal(a.signals[name], b.signals[name])


def toy_system(toy_scenario, decimation=1, **options):
    scenario = load(toy_scenario(**options))
    scenario.decimation = decimation
    return load_system(scenario)


@pytest.mark.parametrize("ordering, delay", [("gauss-seidel", 0), ("gauss-seidel", 1), ("gauss-seidel", 3),
                                             ("jacobi", 0), ("jacobi", 2)])
@pytest.mark.parametrize("decimation, chunk", [(1, 500), (7, 3)])
def test_toy_loop_c_equals_python(toy_scenario, ordering, delay, decimation, chunk):
    native, python = both(toy_system(toy_scenario, decimation, ordering=ordering, delay=delay), "fast", chunk)
    assert native.status == "ok"
    assert_same(native, python)


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_paper_loop_c_equals_python(ordering):
    native, python = both(load_system(load("paper", stop=1.0, ordering=ordering)), "fuzzy_observer")
    assert native.status == "ok" and native.steps_done == 1000
    assert_same(native, python)


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_both_loops_step_on_the_masters_grid_of_times_and_step_sizes(toy_scenario, ordering):
    # a grid whose steps differ from h in the last bit (libcosim's nanosecond clock makes one)
    system = toy_system(toy_scenario, ordering=ordering)
    times = np.array([k * 10_000_000 / 1e9 for k in range(101)])
    assert np.count_nonzero(np.diff(times) != 0.01) > 50
    results = []
    with Unpacked(system) as unpacked:
        for native in (True, False):
            master = Master(system, "fast", unpacked.dirs, native_loop=native)
            uniform = master.times.copy()
            master.times, master.steps = times, np.diff(times)
            results.append(master.run())
    native, python = results
    assert native.stepping == "C" and python.stepping == "Python"
    np.testing.assert_array_equal(native.data[:, 1:], python.data[:, 1:])
    np.testing.assert_array_equal(native.signals["position"], python.signals["position"])
    # the FMUs saw the grid: the clock's output r = sin(omega (t + h)) (math.sin, as in the FMU)
    clock = lambda grid, steps: [math.sin(3.0 * (t + h)) for t, h in zip(grid[:-1].tolist(), steps)]
    np.testing.assert_array_equal(native.data[1:, 1], clock(times, np.diff(times).tolist()))
    assert not np.array_equal(native.data[1:, 1], clock(uniform, [0.01] * 100))


def test_c_loop_with_the_gil_released_equals_python(toy_scenario, monkeypatch):
    monkeypatch.setattr(master_module, "_keeps_gil", lambda fmu: False)
    native, python = both(toy_system(toy_scenario, delay=2), "fast")
    assert_same(native, python)


@pytest.mark.parametrize("mode, time, expected", [
    (1, 0.3, "returned fmi2Fatal from fmi2DoStep at t = 0.3 s"),
    (2, 0.0, "returned fmi2Discard from fmi2DoStep at t = 0 s"),
])
def test_a_failing_doStep_stops_both_loops_alike(toy_scenario, mode, time, expected):
    extra = f"parameters = {{ plant.fail_mode = {mode}, plant.fail_time = {time} }}"
    native, python = both(load_system(load(toy_scenario(extra=extra))), "fast")
    assert native.status == "failed" and expected in native.message
    assert_same(native, python)


# A probe FMU that raises (fmi2Fatal) in the call it is told to, from the time it is told to.
PROBE = '''
    import sys
    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
    # pythonfmu 0.7 drops a reference to this namespace at each instantiation (see
    # fmu_src/core_slave.py, hold_namespace): keep one more, in a module that lives on.
    sys.__dict__.setdefault("stepping_probe_namespaces", []).append(globals())

    class SteppingProbe(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.u = self.y = 0.0
            self.now, self.stepping = 0.0, False
            self.fail_call, self.fail_time = 0, 0.0
            self.register_variable(Real("u", causality=Fmi2Causality.input))
            self.register_variable(Real("y", causality=Fmi2Causality.output))
            self.register_variable(Real("fail_time", causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed))
            self.register_variable(Integer("fail_call", causality=Fmi2Causality.parameter,
                                           variability=Fmi2Variability.fixed))

        def _check(self, call):
            if self.stepping and self.fail_call == call and self.now >= self.fail_time - 1e-9:
                raise RuntimeError(f"probe fails in call {call} at t = {self.now:.3f}")

        def exit_initialization_mode(self):
            self.stepping = True

        def set_real(self, vrs, values):
            self._check(1)
            super().set_real(vrs, values)

        def do_step(self, t, h):
            self.now = t
            self._check(2)
            self.y += h * self.u
            self.now = t + h
            return True

        def get_real(self, vrs):
            self._check(3)
            return super().get_real(vrs)
'''


@pytest.fixture(scope="module")
def probe_fmu(tmp_path_factory):
    from pythonfmu import FmuBuilder
    folder = tmp_path_factory.mktemp("probe")
    script = folder / "stepping_probe.py"
    script.write_text(textwrap.dedent(PROBE))
    return FmuBuilder.build_FMU(script, dest=folder)


# the probe fails from t = 0.2 s: fmi2SetReal and fmi2DoStep of step 20 (t = 0.2 s), or
# fmi2GetReal after step 19, which reads the outputs at t = 0.2 s
@pytest.mark.parametrize("call, function, steps_done", [(1, "fmi2SetReal", 20), (2, "fmi2DoStep", 20),
                                                        (3, "fmi2GetReal", 19)])
def test_a_failing_set_step_or_get_stops_both_loops_alike(toy_scenario, toy_fmus, probe_fmu, tmp_path,
                                                          call, function, steps_done):
    # the toy loop with the probe in the plant's place
    text = toy_scenario().read_text().replace(str(toy_fmus["ToyPlant"]), str(probe_fmu))
    text = text.replace("parameters = { y0 = 0.25 }",
                        f"parameters = {{ fail_call = {call}, fail_time = 0.2 }}")
    path = tmp_path / "probe.toml"
    path.write_text(text)
    native, python = both(load_system(load(path)), "fast")
    assert native.status == "failed"
    assert f"FMU 'plant' (SteppingProbe, {probe_fmu.name}) returned fmi2Fatal from {function} at t = 0.2 s" \
        in native.message
    assert f"probe fails in call {call} at t = 0.200" in native.message  # the FMU's log
    assert native.steps_done == steps_done
    assert_same(native, python)


# -- when the C loop does not run ------------------------------------------------------------------

def test_test_doubles_in_the_plan_make_the_master_step_in_python(toy_scenario):
    class Wrapped(Master):
        def _plan(self, instances):
            plan = super()._plan(instances)
            plan[0] = plan[0]._replace(do_step=lambda *args, real=plan[0].do_step: real(*args))
            return plan
    system = toy_system(toy_scenario)
    with Unpacked(system) as unpacked:
        result = Wrapped(system, "fast", unpacked.dirs).run()
        reference = Master(system, "fast", unpacked.dirs).run()
    assert result.stepping == "Python" and reference.stepping == "C"
    assert_same(result, reference)


@pytest.fixture
def private_library(tmp_path, monkeypatch):
    """The stepping library at a temporary path, built from a copy of the source there."""
    source = tmp_path / "stepping.c"
    shutil.copy(stepping.SOURCE, source)
    monkeypatch.setattr(stepping, "SOURCE", source)
    monkeypatch.setattr(stepping, "library_path", lambda: tmp_path / "lib" / "libservo_stepping.so")
    monkeypatch.setattr(stepping, "_loaded", {})
    return source


def test_a_missing_library_makes_the_master_step_in_python_until_it_is_built(toy_scenario, private_library):
    system = load_system(load(toy_scenario()), build=False)  # build=True would build the library
    assert stepping.load(True) == (None, f"{stepping.library_path()} is missing (built with the FMUs)")
    assert stepping.csv_text(np.zeros((1, 1))) is None  # csv_rows writes the text with repr then
    with Unpacked(system) as unpacked:
        result = Master(system, "fast", unpacked.dirs).run()
        assert result.status == "ok" and result.stepping == "Python"
        assert stepping.ensure_built()
        rebuilt = Master(system, "fast", unpacked.dirs).run()
    assert rebuilt.stepping == "C"
    assert_same(rebuilt, result)
    assert stepping.csv_text(np.array([[0.1, -2.0]])) == "0.1,-2.0\n"


def test_a_stale_or_foreign_library_is_not_used(private_library, monkeypatch):
    import os
    path = stepping.build()
    assert path == stepping.library_path() and not stepping.is_stale()
    later = path.stat().st_mtime + 10
    os.utime(private_library, (later, later))
    assert stepping.is_stale()
    function, why = stepping.load(True)
    assert function is None and "is older than stepping.c" in why
    assert stepping.csv_text(np.zeros((1, 1))) is None
    # a library of another ABI version
    private_library.write_text(private_library.read_text().replace(f"#define SERVO_STEPPING_ABI {stepping.ABI}",
                                                                   "#define SERVO_STEPPING_ABI 99"))
    stepping.build(stepping.library_path().with_name("libservo_stepping_abi99.so"))
    monkeypatch.setattr(stepping, "library_path", lambda: private_library.parent / "lib" / "libservo_stepping_abi99.so")
    function, why = stepping.load(False)
    assert function is None and f"has ABI 99, this master needs {stepping.ABI}" in why


def test_a_library_that_cannot_be_loaded_is_not_used(private_library):
    path = stepping.library_path()
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a shared library")
    function, why = stepping.load(True)
    assert function is None and f"{path} cannot be loaded" in why


def test_the_built_library_can_be_read_by_everyone(private_library):
    assert stepping.build().stat().st_mode & 0o777 == 0o755


def test_without_a_compiler_the_build_says_why_and_runs_go_on(private_library, monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    lines = []
    assert stepping.ensure_built(lines.append) is False
    assert len(lines) == 1 and "no-such-compiler-xyz" in lines[0] and "step in Python" in lines[0]
    assert not stepping.library_path().exists()
