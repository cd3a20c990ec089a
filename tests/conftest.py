"""Shared fixtures for the master, scenario and CLI tests.

``toy_fmus`` builds three tiny pythonfmu FMUs once per session. They mirror
the shape of the servo loop (controller, plant, reference) with dynamics
simple enough to predict step by step in the tests:

* ``ToyController``: inputs ``r``, ``y``; samples them at ``t`` and holds
  ``u = gain (r - y)`` over ``[t, t + h]``; output ``e = r - y`` (the error
  that produced ``u``).
* ``ToyPlant``: input ``u``; ``y(t + h) = y(t) + h u``; it can fail on
  purpose at ``fail_time`` (``fail_mode`` 1 raises -> fmi2Fatal, 2 returns
  False -> fmi2Discard, 3 crashes the process), logging a message first;
  it rejects ``|y0| > 100`` when leaving initialization (-> fmi2Fatal, the
  message names the value and the range); ``step_delay`` [s] makes each
  step sleep that long in the FMU's Python code (a slow FMU).
* ``ToyClock``: no input; after ``doStep(t, h)`` output ``r = sin(omega (t + h))``.
"""
import textwrap

# An FMU loaded in this process puts its resources/ folder, with a bundled copy of
# pythonfmu's Python package but no binaries, on sys.path. Importing pythonfmu's
# builder first keeps the installed package the one every later build uses.
import pythonfmu.builder  # noqa: F401
import pytest

TOY_SOURCES = {
    "toyfmu_controller.py": '''
        from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
        import sys
        # pythonfmu 0.7 drops a reference to this namespace at each instantiation (see
        # fmu_src/core_slave.py, hold_namespace): keep one more, in a module that lives on.
        sys.__dict__.setdefault("toyfmu_namespaces", []).append(globals())

        class ToyController(Fmi2Slave):
            def __init__(self, **kwargs):
                super().__init__(**kwargs)
                self.r = self.y = self.u = self.e = 0.0
                self.gain = 2.0
                for name in ("r", "y"):
                    self.register_variable(Real(name, causality=Fmi2Causality.input))
                for name in ("u", "e"):
                    self.register_variable(Real(name, causality=Fmi2Causality.output))
                self.register_variable(Real("gain", causality=Fmi2Causality.parameter,
                                            variability=Fmi2Variability.fixed))

            def do_step(self, t, h):
                self.e = self.r - self.y
                self.u = self.gain * self.e
                return True
    ''',
    "toyfmu_plant.py": '''
        from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
        from pythonfmu.enums import Fmi2Status
        import sys
        import time
        # pythonfmu 0.7 drops a reference to this namespace at each instantiation (see
        # fmu_src/core_slave.py, hold_namespace): keep one more, in a module that lives on.
        sys.__dict__.setdefault("toyfmu_namespaces", []).append(globals())

        class ToyPlant(Fmi2Slave):
            def __init__(self, **kwargs):
                super().__init__(**kwargs)
                self.u = self.y = self.y0 = self.step_delay = 0.0
                self.fail_time, self.fail_mode = -1.0, 0
                self.register_variable(Real("u", causality=Fmi2Causality.input))
                self.register_variable(Real("y", causality=Fmi2Causality.output))
                for name in ("y0", "fail_time", "step_delay"):
                    self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                                variability=Fmi2Variability.fixed))
                self.register_variable(Integer("fail_mode", causality=Fmi2Causality.parameter,
                                               variability=Fmi2Variability.fixed))

            def exit_initialization_mode(self):
                if abs(self.y0) > 100.0:
                    raise ValueError(f"y0 = {self.y0} is out of range: allowed -100..100")
                self.y = self.y0

            def do_step(self, t, h):
                if self.step_delay > 0.0:
                    time.sleep(self.step_delay)
                if self.fail_mode and t >= self.fail_time:
                    self.log(f"toy plant gives up at t = {t:.3f}", Fmi2Status.error)
                    if self.fail_mode == 1:
                        raise RuntimeError("toy plant exploded")
                    if self.fail_mode == 3:  # a real crash: read address 0
                        import ctypes
                        ctypes.string_at(0)
                    return False
                self.y += h * self.u
                return True
    ''',
    "toyfmu_clock.py": '''
        import math
        from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
        import sys
        # pythonfmu 0.7 drops a reference to this namespace at each instantiation (see
        # fmu_src/core_slave.py, hold_namespace): keep one more, in a module that lives on.
        sys.__dict__.setdefault("toyfmu_namespaces", []).append(globals())

        class ToyClock(Fmi2Slave):
            def __init__(self, **kwargs):
                super().__init__(**kwargs)
                self.r, self.omega = 0.0, 3.0
                self.register_variable(Real("r", causality=Fmi2Causality.output))
                self.register_variable(Real("omega", causality=Fmi2Causality.parameter,
                                            variability=Fmi2Variability.fixed))

            def do_step(self, t, h):
                self.r = math.sin(self.omega * (t + h))
                return True
    ''',
}


@pytest.fixture(scope="session")
def native_extracted(tmp_path_factory):
    """The native FMUs of dist/native (built when stale), extracted: name -> (model description, folder)."""
    from servo_cosim import build_fmus
    from fmpy import extract, read_model_description

    dest = build_fmus.native_fmu_dir()
    stale = [name for name in build_fmus.FMUS if build_fmus.is_native_stale(name, dest)]
    if stale:
        build_fmus.build_native(stale, dest)
    return {name: (read_model_description(str(dest / f"{name}.fmu")),
                   extract(str(dest / f"{name}.fmu"), str(tmp_path_factory.mktemp(name)))) for name in build_fmus.FMUS}


@pytest.fixture(scope="session")
def extracted_fmus(tmp_path_factory):
    """servo-cosim FMU name -> (model description, extracted folder), rebuilding stale FMUs."""
    from servo_cosim import build_fmus
    from servo_cosim.fmu_src import default_fmu_dir
    from fmpy import extract, read_model_description

    stale = [name for name in build_fmus.FMUS if build_fmus.is_stale(name)]
    if stale:
        build_fmus.build(stale)
    out = {}
    for name in build_fmus.FMUS:
        path = str(default_fmu_dir() / f"{name}.fmu")
        out[name] = (read_model_description(path), extract(path, str(tmp_path_factory.mktemp(name))))
    return out


@pytest.fixture(scope="session")
def toy_fmus(tmp_path_factory):
    """``{"ToyController": path, "ToyPlant": path, "ToyClock": path}`` of freshly built FMUs."""
    from pythonfmu import FmuBuilder

    folder = tmp_path_factory.mktemp("toy_fmus")
    paths = {}
    for filename, source in TOY_SOURCES.items():
        script = folder / filename
        script.write_text(textwrap.dedent(source))
        fmu = FmuBuilder.build_FMU(script, dest=folder)
        paths[fmu.stem] = fmu
    return paths


@pytest.fixture
def toy_scenario(tmp_path, toy_fmus):
    """A function writing the toy-loop scenario file (keyword options below) and returning its path."""
    def write(name="toy", **options):
        path = tmp_path / f"{name}.toml"
        path.write_text(toy_scenario_text(toy_fmus, **options))
        return path
    return write


def toy_scenario_text(toy_fmus, ordering="gauss-seidel", delay=0, stop=1.0, extra=""):
    """TOML of the toy loop controller -> plant -> clock, recording inputs and outputs."""
    return textwrap.dedent(f'''
        description = "toy loop"
        [experiment]
        stop = {stop}
        step = 0.01
        ordering = "{ordering}"

        [components.controller]
        fmu = "{toy_fmus['ToyController']}"
        parameters = {{ gain = 5.0 }}
        [components.plant]
        fmu = "{toy_fmus['ToyPlant']}"
        parameters = {{ y0 = 0.25 }}
        [components.clock]
        fmu = "{toy_fmus['ToyClock']}"

        [[connections]]
        from = "clock.r"
        to = "controller.r"
        [[connections]]
        from = "plant.y"
        to = "controller.y"
        [[connections]]
        from = "controller.u"
        to = "plant.u"
        delay = {delay}

        [record]
        variables = ["clock.r", "plant.y", "controller.u", "controller.e", "controller.r", "controller.y", "plant.u"]

        [metrics]
        reference = "clock.r"
        position = "plant.y"
        reference_velocity = "clock.r"
        transient = 0.1
        reversal_velocity = 0.5
        baseline = "slow"
        mode = "controller.gain"

        [[runs]]
        name = "slow"
        parameters = {{ controller.gain = 1.0 }}
        [[runs]]
        name = "fast"
        {extra}
    ''')
