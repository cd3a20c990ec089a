"""Speed of the paper's closed loop three ways, measured side by side in one run.

The loop is the paper scenario (``scenarios/bundled/paper.toml``: eq. 13 at 1 ms, LuGre
joint with z0 = 3e-5 rad, the controller's identified parameters, run
``fuzzy_observer``), stepped as

(a) the three FMUs of ``dist/`` through the servo-cosim master
    (:class:`servo_cosim.scenarios.engine.master.Master`, the code ``servo-cosim run`` runs for
    each run, with its C stepping loop when built), one run in this process;
(b) the same Python cores (``plant.FrictionJoint``,
    ``controller.FuzzyFrictionController``, ``controller.ReferenceTrajectory``)
    stepped directly, no FMI: same order (controller, plant, reference), same
    parameters (the scenario's, mapped back through the slaves' variable
    list), the three metric signals recorded at every step as the master does;
(c) what a Python user without this project would write: the same LuGre joint
    ODE in numpy and the same sampled fuzzy observer-compensator (written again
    here, :class:`ScipyLoop`), the observer updated at every 1 ms sample, then
    ``scipy.integrate.solve_ivp`` over ``[t, t + h]`` with the torque held,
    restarted at every sample: LSODA, and Radau with and without the analytic
    Jacobian (see :data:`SCIPY_VARIANTS` for the tolerances). Its trajectory
    is compared with (a) and (b).

Cuts: the first 10 s (``--repeat`` repetitions, best of) and the full 100 s
(a and b, best of 2). (c) runs on the 10 s cut (Radau without Jacobian on its
first 2 s); its 100 s times are the 10 s times x 10, a linear extrapolation
printed as such, unless ``--full`` runs LSODA and Radau on 100 s.

Clocks: ``wall`` is ``time.perf_counter``, ``cpu`` is ``time.process_time`` of
this process. The machines are shared: every repetition measures (a), (b)
and (c) back to back, ratios are taken within one repetition (the median is
printed) and the load average is printed with the results.

Modes: (b) is repeated on the 10 s cut once per entry of the controller-mode
registry (``servo_cosim.controller.modes.MODES``, only ``mode`` changed), timing the
controller's ``step`` alone (:func:`mode_step_costs`): a new mode is
measured without a line here.

Profile of (a), by layers, each a closed-loop run of the 10 s cut with the
same data flow, the layers interleaved and repeated, every master run in
fixed 500-step chunks (:func:`fixed_chunks`); a layer's cost is the sum over
its 500-step chunks of the chunk's smallest CPU time across the repetitions
(:func:`chunk_estimate`; the median is printed beside it):

* (b), split between the cores by a pass with a timer around each ``step``;
* the slaves: the FMUs' Python classes (``fmu_src``, ``CoreSlave``)
  instantiated in this process, stepped through their ``do_step`` (the one
  Python call per FMU of the native layer's hot path,
  ``CoreSlave.take_hot_path``) with the values moved as (b) moves them, no
  FMI: (slaves - cores) is the Python side of the FMI calls;
* the FMI calls from Python: the FMUs loaded and instantiated by the master,
  the eight ``fmi2SetReal`` / ``fmi2DoStep`` / ``fmi2GetReal`` calls of a step
  made the way the master's Python loop makes them (no ``argtypes``, ctypes
  objects, ``PyDLL``), the outputs written straight where the next
  ``fmi2SetReal`` reads them (no copies, checks or recording): (FMI calls -
  slaves) is the native layer (its hot path) and ctypes; a no-op C
  function called the same way (:func:`ctypes_floor`) gives the ctypes part;
* the master's Python loop (``native_loop=False``, timed from its progress
  callbacks): (Python loop - FMI calls) is its bookkeeping (gather, status
  checks, snapshot row);
* the master's C loop (the default, ``scenarios/engine/native/stepping.c``): (C loop
  - slaves) is the native layer (its hot path) and the C loop;
* ``Master.run`` as a whole: the rest is instantiation, set-up and freeing.

``--instructions`` also counts the instructions per step of these layers
with valgrind's callgrind (:func:`instruction_counts`), which the load of a
shared machine does not move.

Master variants (:data:`VARIANTS`): the stepping loop in C or in Python, each
with the GIL kept over the FMI calls (``ctypes.PyDLL``, what the master does
for pythonfmu FMUs) or released (``ctypes.CDLL``, what it does for any other
FMU), each checked to record exactly what the master records.

Run ``python benchmarks/speed.py`` (about 1 minute on a quiet 2-core machine,
2-4 when it is loaded), ``--quick`` (the 10 s cut only) or ``--full`` (adds
(c) on 100 s and ``servo-cosim run paper`` in full, several minutes more). It
prints aligned tables and writes ``benchmarks/results/speed.json``. Nothing
asserts on timing.
"""
import argparse
from contextlib import contextmanager
import ctypes
import gc
import hashlib
import json
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from servo_cosim import build_fmus  # noqa: E402
from servo_cosim.controller import ControllerParameters, FuzzyFrictionController, ReferenceTrajectory  # noqa: E402
from servo_cosim.controller import TrajectoryParameters  # noqa: E402
from servo_cosim.controller.modes import MODES  # noqa: E402
from servo_cosim.fmu_src.core_slave import variable_specs  # noqa: E402
from servo_cosim.plant import FrictionJoint, JointParameters  # noqa: E402
from servo_cosim.scenarios.engine import master as master_module  # noqa: E402
from servo_cosim.scenarios.engine.fmus import Unpacked, load_system  # noqa: E402
from servo_cosim.scenarios.engine.master import Master  # noqa: E402
from servo_cosim.scenarios.language.scenario import load  # noqa: E402

RESULTS = os.path.join(ROOT, "benchmarks", "results")
RUN = "fuzzy_observer"
FULL = 100.0
CUT = 10.0
CHUNK = 500  # steps between the CPU stamps of the profile (the master's progress interval)
A_OVER_B_TARGET = 1.3  # (a) within this factor of (b): the FMI bridge costs at most 30 % over the cores

#: model identifier -> (core class, parameters class)
CORES = {
    "FrictionJoint": (FrictionJoint, JointParameters),
    "FuzzyFrictionController": (FuzzyFrictionController, ControllerParameters),
    "ReferenceTrajectory": (ReferenceTrajectory, TrajectoryParameters),
}

#: The paper's wiring, ``(source, target)`` as ``component.variable``; (b), (c)
#: and the FMI-calls layer hard-code it (checked against the scenario).
PAPER_WIRING = {
    ("reference.q_ref", "controller.q_ref"), ("reference.qd_ref", "controller.qd_ref"),
    ("reference.qdd_ref", "controller.qdd_ref"), ("plant.q_measured", "controller.q"),
    ("plant.qd", "controller.qd"), ("controller.tau", "plant.tau"),
}


# -- small helpers -----------------------------------------------------------------------------

def load_average():
    """The 1, 5 and 15 minute load averages (None where the OS has none)."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def source_fingerprint():
    """Short SHA-256 of the sources the numbers depend on (cores, slave, master, C loop), to tell runs apart."""
    groups = {"plant": ["plant"], "controller": ["controller"], "fmu_src/core_slave.py": ["fmu_src/core_slave.py"],
              "scenarios/engine/master.py": ["scenarios/engine/master.py"],
              "stepping": ["scenarios/engine/stepping.py", "scenarios/engine/native/stepping.c"]}
    out = {}
    for name, paths in groups.items():
        digest = hashlib.sha256()
        for path in paths:
            full = os.path.join(ROOT, path)
            files = sorted(os.path.join(full, f) for f in os.listdir(full) if f.endswith(".py")) \
                if os.path.isdir(full) else [full]
            for file in files:
                with open(file, "rb") as f:
                    digest.update(f.read())
        out[name] = digest.hexdigest()[:12]
    return out


def fmu_fingerprint(system):
    """Per FMU file of ``system``: short SHA-256 and whether the native FMI layer is its linux64 binary."""
    out = {}
    for component in system.components.values():
        path = component.fmu_path
        with open(path, "rb") as f:
            digest = hashlib.sha256(f.read()).hexdigest()[:12]
        with zipfile.ZipFile(path) as archive:
            layered = f"binaries/linux64/{component.model_identifier}_pythonfmu.so" in archive.namelist()
        out[path.name] = {"sha256": digest, "native_layer": layered}
    return out


class Clock:
    """Wall and CPU time since construction: ``Clock().stop()`` -> ``(wall, cpu)`` [s]."""

    def __init__(self):
        gc.collect()
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def stop(self):
        return time.perf_counter() - self.wall, time.process_time() - self.cpu


def paper_system(stop, echo=print):
    """The paper scenario cut at ``stop`` seconds, bound to its FMUs (built when stale)."""
    system = load_system(load("paper", stop=stop), echo=echo)
    wiring = {(str(c.source), str(c.target)) for c in system.scenario.connections}
    if wiring != PAPER_WIRING or list(system.components) != ["controller", "plant", "reference"] \
            or system.experiment.ordering != "gauss-seidel" or any(c.delay for c in system.scenario.connections):
        raise SystemExit("scenarios/bundled/paper.toml no longer has the wiring this benchmark hard-codes; update it")
    return system


def median(values):
    values = sorted(values)
    return values[len(values) // 2] if len(values) % 2 else 0.5 * (values[len(values) // 2 - 1]
                                                                   + values[len(values) // 2])


# -- (b): the cores ----------------------------------------------------------------------------

def core_settings(system, run, name):
    """Core class, parameters object and input start values of component ``name`` in ``run``.

    The scenario's FMI settings (``System.values``) are mapped back to the
    core's parameter fields through the slaves' own variable list
    (:func:`servo_cosim.fmu_src.core_slave.variable_specs`).
    """
    core_class, parameters_class = CORES[system.components[name].model_identifier]
    parameters = parameters_class()
    specs = {spec.name: spec for spec in variable_specs(core_class, parameters_class)}
    inputs = {}
    for variable, value in system.values[run][name]:
        spec = specs[variable.name]
        if spec.causality == "input":
            inputs[spec.attribute] = value
        elif spec.index is None:
            setattr(parameters, spec.attribute, value)
        else:
            getattr(parameters, spec.attribute)[spec.index] = value
    return core_class, parameters, inputs


def make_cores(system, run):
    """The three cores with the run's parameters, reset at the start time (as the FMUs are)."""
    cores = {}
    for name in system.components:
        core_class, parameters, inputs = core_settings(system, run, name)
        core = core_class(parameters)
        for attribute, value in inputs.items():
            setattr(core, attribute, value)
        if core_class is ReferenceTrajectory:
            core.reset(system.experiment.start)
        else:
            core.reset()
        cores[name] = core
    return cores


def step_cores(cores, n, h, stamps=None):
    """(b): ``n`` closed-loop steps of the cores; returns ``(q, q_ref, qd_ref)`` at every step.

    ``stamps``, a list, receives ``(step, cpu time)`` at every :data:`CHUNK` steps.
    """
    c, p, r = cores["controller"], cores["plant"], cores["reference"]
    q, q_ref, qd_ref = np.empty(n + 1), np.empty(n + 1), np.empty(n + 1)
    q[0], q_ref[0], qd_ref[0] = p.q, r.q_ref, r.qd_ref
    c_step, p_step, r_step = c.step, p.step, r.step
    stamp = (stamps if stamps is not None else []).append
    for k0 in range(0, n, CHUNK):
        stamp((k0, time.process_time()))
        for k in range(k0, min(k0 + CHUNK, n)):
            c.q_ref = r.q_ref
            c.qd_ref = r.qd_ref
            c.qdd_ref = r.qdd_ref
            c.q = p.q_measured
            c.qd = p.qd
            c_step(h)
            p.tau = c.tau
            p_step(h)
            r_step(h)
            q[k + 1] = p.q
            q_ref[k + 1] = r.q_ref
            qd_ref[k + 1] = r.qd_ref
    stamp((n, time.process_time()))
    return q, q_ref, qd_ref


def step_cores_timed(cores, n, h):
    """(b) with a ``perf_counter_ns`` read between the cores' ``step`` calls.

    Returns
    -------
    dict
        Wall ns per step of each core's ``step`` and of the whole pass
        (``"total"``, glue and the timer reads included).
    """
    c, p, r = cores["controller"], cores["plant"], cores["reference"]
    clock = time.perf_counter_ns
    spent = [0, 0, 0]
    c_step, p_step, r_step = c.step, p.step, r.step
    q = np.empty(n + 1)
    start = clock()
    for k in range(n):
        c.q_ref = r.q_ref
        c.qd_ref = r.qd_ref
        c.qdd_ref = r.qdd_ref
        c.q = p.q_measured
        c.qd = p.qd
        t0 = clock()
        c_step(h)
        t1 = clock()
        p.tau = c.tau
        p_step(h)
        t2 = clock()
        r_step(h)
        t3 = clock()
        spent[0] += t1 - t0
        spent[1] += t2 - t1
        spent[2] += t3 - t2
        q[k + 1] = p.q
    total = clock() - start
    return {"controller": spent[0] / n, "plant": spent[1] / n, "reference": spent[2] / n, "total": total / n}


def mode_step_costs(system, n, repeat):
    """(b) once per controller mode: the controller's ``step`` in the paper loop, every registered mode.

    The run's cores (:func:`make_cores`) with only the controller's ``mode``
    changed to each entry of :data:`servo_cosim.controller.modes.MODES`, ``n`` steps timed
    as :func:`step_cores_timed` does, best of ``repeat`` (the modes interleaved).

    Returns
    -------
    dict
        Mode number -> ``{"name", "controller_ns", "loop_ns"}``: wall ns per
        step of the controller's ``step`` and of the whole pass.
    """
    h = system.experiment.step
    best = {}
    for _ in range(repeat):
        for number in MODES:
            cores = make_cores(system, RUN)
            cores["controller"].parameters.mode = number
            cores["controller"].reset()
            gc.collect()
            split = step_cores_timed(cores, n, h)
            if number not in best or split["controller"] < best[number]["controller"]:
                best[number] = split
    return {number: {"name": MODES[number].name, "controller_ns": split["controller"], "loop_ns": split["total"]}
            for number, split in best.items()}


# -- (c): the scipy closed loop ----------------------------------------------------------------

class ScipyLoop:
    """The closed loop as a Python user would write it with scipy, without servo-cosim.

    Plant: ``y = [q, v, z]``, ``J v' = tau - F``, LuGre
    ``z' = v - sigma0 |v| z / g(v)``, ``F = sigma0 z + sigma1 z' + sigma2 v``,
    ``g(v) = Fc + (Fs - Fc) exp(-|v / vs|^delta)`` with the levels of the side
    of ``v``. Controller (mode 3 only): ``e = q_d - q``,
    ``r = (q_d' - v) + lambda e``, scheduled ``alpha(v)``, ``L(v)`` by linear
    interpolation between the rules (clamped outside),
    ``tau = J q_d'' + K r + sigma0 z_hat + d0 v``, then
    ``z_hat <- exp(alpha h) z_hat + (exp(alpha h) - 1) / alpha (v + L r)``.
    Reference: eq. 13, ``q_d = A sin(a t) sin(a t / N)``, ``a = 2 pi f``.

    Parameters
    ----------
    plant, controller, trajectory : dataclass
        The parameters objects of the three cores (same values as (a), (b)).
    method : str
        ``solve_ivp`` method (``"LSODA"``, ``"Radau"``, ...).
    analytic_jacobian : bool
        Give ``solve_ivp`` the Jacobian (else it differences ``rhs``).
    tolerance_scale : float
        Multiplies the plant's tolerances (rtol and the three atol).
    """

    def __init__(self, plant, controller, trajectory, method, analytic_jacobian, tolerance_scale=1.0):
        if plant.friction_model != 3 or int(controller.mode) != 3 or int(trajectory.profile) != 1:
            raise ValueError("the scipy loop is written for LuGre, mode 3 and the paper's profile")
        if int(controller.velocity_source) != 1 or int(controller.observer_discretization) != 1 \
                or controller.tau_max != 0.0 or plant.encoder_resolution != 0.0:
            raise ValueError("the scipy loop assumes measured qd, the zero-order-hold observer, "
                             "no saturation and an ideal encoder")
        self.method = method
        self.jacobian = self.jac if analytic_jacobian else None
        self.J, self.s0, self.s1, self.s2 = plant.J, plant.sigma0, plant.sigma1, plant.sigma2
        self.pos = (plant.Fc_pos, plant.Fs_pos - plant.Fc_pos)
        self.neg = (plant.Fc_neg, plant.Fs_neg - plant.Fc_neg)
        self.vs, self.delta = plant.vs, plant.stribeck_exponent
        self.y0 = np.array([plant.q0, plant.qd0, plant.z0], dtype=float)
        self.rtol = plant.rel_tol * tolerance_scale
        self.atol = np.array([plant.abs_tol_q, plant.abs_tol_qd, plant.abs_tol_q]) * tolerance_scale
        n = int(controller.n_rules)
        self.rule_v = np.array(controller.rule_velocity[:n], dtype=float)
        self.rule_alpha = np.array(controller.rule_alpha[:n], dtype=float)
        self.rule_gain = np.array(controller.rule_gain[:n], dtype=float)
        self.cJ, self.K, self.lam = controller.J, controller.K, controller.lambda_
        self.c_s0, self.d0, self.z_hat0 = controller.sigma0, controller.d0, controller.z_hat0
        self.A = trajectory.amplitude
        self.a = 2.0 * math.pi * trajectory.frequency
        self.b = self.a / trajectory.envelope_ratio

    def reference(self, t):
        """``(q_d, q_d', q_d'')`` of eq. 13 at time ``t``."""
        a, b = self.a, self.b
        sa, ca, sb, cb = math.sin(a * t), math.cos(a * t), math.sin(b * t), math.cos(b * t)
        return (self.A * sa * sb, self.A * (a * ca * sb + b * sa * cb),
                self.A * (2.0 * a * b * ca * cb - (a * a + b * b) * sa * sb))

    def stribeck(self, v):
        """``g(v)`` and ``dg/dv`` of the plant."""
        fc, dfs = self.pos if v >= 0.0 else self.neg
        x = abs(v) / self.vs
        e = dfs * math.exp(-x ** self.delta)
        if x == 0.0:
            return fc + e, 0.0
        return fc + e, -math.copysign(1.0, v) * e * self.delta * x ** (self.delta - 1.0) / self.vs

    def rhs(self, t, y, tau):
        _, v, z = y
        g, _ = self.stribeck(v)
        zd = v - self.s0 * abs(v) * z / g
        return np.array([v, (tau - self.s0 * z - self.s1 * zd - self.s2 * v) / self.J, zd])

    def jac(self, t, y, tau):
        _, v, z = y
        g, dg = self.stribeck(v)
        sign = 1.0 if v >= 0.0 else -1.0
        dzd_dv = 1.0 - self.s0 * z * (sign * g - abs(v) * dg) / (g * g)
        dzd_dz = -self.s0 * abs(v) / g
        return np.array([[0.0, 1.0, 0.0],
                         [0.0, -(self.s1 * dzd_dv + self.s2) / self.J, -(self.s0 + self.s1 * dzd_dz) / self.J],
                         [0.0, dzd_dv, dzd_dz]])

    def run(self, n, h):
        """``n`` samples of ``h``; returns ``(q, q_ref)`` at every sample and the solver's counts."""
        from scipy.integrate import solve_ivp  # here: the callgrind workers need no scipy
        y = self.y0.copy()
        z_hat = self.z_hat0
        q_out, q_ref_out = np.empty(n + 1), np.empty(n + 1)
        q_out[0], q_ref_out[0] = y[0], self.reference(0.0)[0]
        nfev = 0
        for k in range(n):
            t = k * h
            q_d, qd_d, qdd_d = self.reference(t)
            q, v = float(y[0]), float(y[1])
            e = q_d - q
            r = (qd_d - v) + self.lam * e
            alpha = float(np.interp(v, self.rule_v, self.rule_alpha))
            gain = float(np.interp(v, self.rule_v, self.rule_gain))
            tau = self.cJ * qdd_d + self.K * r + self.c_s0 * z_hat + self.d0 * v
            x = alpha * h
            phi = math.expm1(x) / alpha if x != 0.0 else h
            z_hat = z_hat + math.expm1(x) * z_hat + phi * (v + gain * r)
            sol = solve_ivp(self.rhs, (t, t + h), y, method=self.method, jac=self.jacobian, args=(tau,),
                            rtol=self.rtol, atol=self.atol)
            if not sol.success:
                raise RuntimeError(f"solve_ivp ({self.method}) failed at t = {t}: {sol.message}")
            y = sol.y[:, -1]
            nfev += sol.nfev
            q_out[k + 1] = y[0]
            q_ref_out[k + 1] = self.reference(t + h)[0]
        return q_out, q_ref_out, nfev / n


#: The (c) variants: name -> (solve_ivp method, analytic Jacobian, tolerance scale). Radau runs at
#: the plant's tolerances. LSODA does not reach the plant's accuracy there (in open loop its
#: velocity error is 40x the plant's, and the closed loop drifts by up to 4e-3 rad in 10 s,
#: RMS error +4 %), so it runs 100x tighter (rtol 1e-8: RMS within 0.1 % of (b)); that costs it
#: only about 7 % more time.
SCIPY_VARIANTS = {
    "LSODA, rtol 1e-8": ("LSODA", False, 1e-2),
    "Radau, analytic Jacobian": ("Radau", True, 1.0),
    "Radau, finite-difference Jacobian": ("Radau", False, 1.0),
}


# -- (a): the FMUs through the master -----------------------------------------------------------

def run_master(system, dirs, run=RUN, **options):
    """(a): one ``Master.run``; wall/CPU of the whole run and of its stepping loop alone.

    The loop is timed between the master's progress callbacks (after every
    chunk of steps): ``loop_*`` are per step from the end of the first chunk
    to the last, ``setup_*`` the time before the first step (instantiation,
    parameters, initialization), ``teardown_*`` after the last (freeing the
    instances). ``stamps`` holds ``(steps done, cpu time)`` at every callback.
    ``options`` go to :class:`servo_cosim.scenarios.engine.master.Master` (``native_loop``).
    """
    n = system.experiment.n_steps
    stamps = []
    clock = Clock()
    result = Master(system, run, dirs, **options).run(
        progress=lambda fraction: stamps.append((round(fraction * n), time.perf_counter(), time.process_time())))
    wall, cpu = clock.stop()
    if result.status != "ok":
        raise RuntimeError(result.message)
    (k0, wall0, cpu0), (k1, wall1, cpu1) = stamps[0], stamps[-1]
    loop_wall = (wall1 - wall0) / (k1 - k0) if k1 > k0 else wall / n
    loop_cpu = (cpu1 - cpu0) / (k1 - k0) if k1 > k0 else cpu / n
    return {"wall": wall, "cpu": cpu, "loop_wall_per_step": loop_wall, "loop_cpu_per_step": loop_cpu,
            "setup_wall": wall0 - clock.wall - k0 * loop_wall, "setup_cpu": cpu0 - clock.cpu - k0 * loop_cpu,
            "teardown_wall": clock.wall + wall - wall1, "teardown_cpu": clock.cpu + cpu - cpu1,
            "stamps": [(k, c) for k, _, c in stamps], "stepping": result.stepping, "result": result}


@contextmanager
def fixed_chunks():
    """Master runs in chunks of exactly :data:`CHUNK` steps (the profile compares chunk by chunk).

    The master sizes its chunks from the measured speed (about 50 ms each,
    at most ``chunk`` steps, the first 10 steps); for the profile every
    layer must stamp at the same steps, so the first chunk and all others
    are :data:`CHUNK` long here. The steps and the results are unchanged.
    """
    saved = master_module._FIRST_CHUNK, master_module.POLL_INTERVAL
    master_module._FIRST_CHUNK, master_module.POLL_INTERVAL = CHUNK, 1e9
    try:
        yield
    finally:
        master_module._FIRST_CHUNK, master_module.POLL_INTERVAL = saved


@contextmanager
def instantiated(system, dirs, run=RUN):
    """The master's FMU instances and per-step plan, initialized, outputs at t0 read; freed on exit.

    Uses the master's own set-up methods (``_layout``, ``_instantiate``,
    ``_plan``), so the instances and the FMI functions are exactly those of
    a run.
    """
    master = Master(system, run, dirs)
    master._layout()
    instances, initialized = {}, set()
    previous, master_module._active_master = master_module._active_master, master
    try:
        master._instantiate(instances, initialized)
        for slot, ref in master.constant_inputs:
            master.store[slot] = float(system.value(run, ref) or 0.0)
        plan = master._plan(instances)
        for entry in plan:
            if entry.n_all is not None:
                entry.get_real(entry.handle, entry.out_refs, entry.n_all, entry.out_values)
        yield master, instances, plan
    finally:
        master._free(instances, initialized, {})
        master_module._active_master = previous


# -- profile layers ----------------------------------------------------------------------------

def _vr(system, ref):
    component, variable = ref.split(".")
    return system.components[component].variables[variable].value_reference


def make_slaves(system, run):
    """The FMUs' Python slave classes instantiated in this process, set up as in a run (no FMI).

    Returns ``{component: hot path}``: what ``CoreSlave.take_hot_path`` gives the
    native layer, ``(core, do_step, log queue, inputs, outputs)``.
    """
    slaves = {}
    for name, component in system.components.items():
        cls = build_fmus.slave_class(component.model_identifier)
        slave = cls(instance_name=name, resources="", logger=None, visible=False)
        slave.setup_experiment(system.experiment.start, system.experiment.stop, None)
        slave.enter_initialization_mode()
        by_type = {}
        for variable, value in system.values[run][name]:
            by_type.setdefault(variable.type, []).append((variable.value_reference, value))
        for kind, pairs in by_type.items():
            setter = slave.set_real if kind == "Real" else slave.set_integer
            setter([vr for vr, _ in pairs], [value for _, value in pairs])
        slave.exit_initialization_mode()
        slaves[name] = cls.take_hot_path()
        if slaves[name] is None:
            raise SystemExit(f"{component.model_identifier}: the slave offers the native layer no hot path")
    return slaves


def step_slaves(system, slaves, n, h, stamps=None):
    """``n`` closed-loop steps through the slaves' ``do_step``, the values moved as (b) moves them.

    The native layer's hot path keeps a step's inputs and outputs in C and makes
    one Python call per FMU, the slave's ``do_step`` (``CoreSlave.take_hot_path``):
    (slaves - cores) is the Python side of the FMI calls. Returns ``q`` at the
    end. ``stamps`` receives ``(step, cpu time)`` every :data:`CHUNK` steps.
    """
    (c, c_do_step, *_), (p, p_do_step, *_), (r, r_do_step, *_) = (
        slaves["controller"], slaves["plant"], slaves["reference"])
    start = system.experiment.start
    stamp = (stamps if stamps is not None else []).append
    for k0 in range(0, n, CHUNK):
        stamp((k0, time.process_time()))
        for k in range(k0, min(k0 + CHUNK, n)):
            t = start + k * h
            c.q_ref = r.q_ref
            c.qd_ref = r.qd_ref
            c.qdd_ref = r.qdd_ref
            c.q = p.q_measured
            c.qd = p.qd
            c_do_step(t, h)
            p.tau = c.tau
            p_do_step(t, h)
            r_do_step(t, h)
    stamp((n, time.process_time()))
    return p.q


class FmiCalls:
    """The eight FMI calls of a master step from Python, the outputs written where the next set reads them.

    ``x`` holds ``[q_ref, qd_ref, qdd_ref, q_measured, qd, q]``: the
    reference's ``fmi2GetReal`` fills ``x[0:3]``, the plant's ``x[3:6]`` and
    the controller's ``fmi2SetReal`` reads ``x[0:5]``; ``y = [tau]`` goes from
    the controller's get to the plant's set. The functions and the way they
    are called are the master's Python loop's (``plan`` entries: no
    ``argtypes``, ctypes objects as arguments, PyDLL for these FMUs); no
    copies, status checks or recording.
    """

    def __init__(self, system, master, plan):
        def array(kind, values):
            return (kind * len(values))(*values)
        self.x = (ctypes.c_double * 6)()
        self.x_plant = (ctypes.c_double * 3).from_buffer(self.x, 24)
        self.y = (ctypes.c_double * 1)()
        self.vrs = [array(ctypes.c_uint, [_vr(system, ref) for ref in refs]) for refs in (
            ("controller.q_ref", "controller.qd_ref", "controller.qdd_ref", "controller.q", "controller.qd"),
            ("controller.tau",), ("plant.tau",), ("plant.q_measured", "plant.qd", "plant.q"),
            ("reference.q_ref", "reference.qd_ref", "reference.qdd_ref"))]
        self.counts = {n: ctypes.c_size_t(n) for n in (1, 3, 5)}
        self.plan, self.master = plan, master
        self.start = system.experiment.start

    def _arguments(self):
        c, p, r = self.plan
        return ((c.handle, c.do_step, c.set_real, c.get_real), (p.handle, p.do_step, p.set_real, p.get_real),
                (r.handle, r.do_step, r.get_real))

    def run(self, n, h, stamps=None):
        """``n`` steps; returns ``q`` at the end (``stamps``: ``(step, cpu)`` every :data:`CHUNK` steps)."""
        (ch, c_do, c_set, c_get), (ph, p_do, p_set, p_get), (rh, r_do, r_get) = self._arguments()
        x, xp, y = self.x, self.x_plant, self.y
        c_in, c_out, p_in, p_out, r_out = self.vrs
        one, three, five = self.counts[1], self.counts[3], self.counts[5]
        t_arg, h_arg, last = self.master.time_arg, self.master.step_arg, self.master.no_state_reset
        r_get(rh, r_out, three, x)
        p_get(ph, p_out, three, xp)
        start = self.start
        stamp = (stamps if stamps is not None else []).append
        for k0 in range(0, n, CHUNK):
            stamp((k0, time.process_time()))
            for k in range(k0, min(k0 + CHUNK, n)):
                t_arg.value = start + k * h
                c_set(ch, c_in, five, x)
                c_do(ch, t_arg, h_arg, last)
                c_get(ch, c_out, one, y)
                p_set(ph, p_in, one, y)
                p_do(ph, t_arg, h_arg, last)
                p_get(ph, p_out, three, xp)
                r_do(rh, t_arg, h_arg, last)
                r_get(rh, r_out, three, x)
        stamp((n, time.process_time()))
        return self.x[5]

    def run_timed(self, n, h):
        """As :meth:`run` with a ``perf_counter_ns`` timer around each call: ns per call."""
        (ch, c_do, c_set, c_get), (ph, p_do, p_set, p_get), (rh, r_do, r_get) = self._arguments()
        x, xp, y = self.x, self.x_plant, self.y
        c_in, c_out, p_in, p_out, r_out = self.vrs
        one, three, five = self.counts[1], self.counts[3], self.counts[5]
        t_arg, h_arg, last = self.master.time_arg, self.master.step_arg, self.master.no_state_reset
        r_get(rh, r_out, three, x)
        p_get(ph, p_out, three, xp)
        clock = time.perf_counter_ns
        s = [0] * 8
        start = self.start
        for k in range(n):
            t_arg.value = start + k * h
            t0 = clock()
            c_set(ch, c_in, five, x)
            t1 = clock()
            c_do(ch, t_arg, h_arg, last)
            t2 = clock()
            c_get(ch, c_out, one, y)
            t3 = clock()
            p_set(ph, p_in, one, y)
            t4 = clock()
            p_do(ph, t_arg, h_arg, last)
            t5 = clock()
            p_get(ph, p_out, three, xp)
            t6 = clock()
            r_do(rh, t_arg, h_arg, last)
            t7 = clock()
            r_get(rh, r_out, three, x)
            t8 = clock()
            s[0] += t1 - t0
            s[1] += t2 - t1
            s[2] += t3 - t2
            s[3] += t4 - t3
            s[4] += t5 - t4
            s[5] += t6 - t5
            s[6] += t7 - t6
            s[7] += t8 - t7
        names = ("controller fmi2SetReal (5 values)", "controller fmi2DoStep", "controller fmi2GetReal (1)",
                 "plant fmi2SetReal (1)", "plant fmi2DoStep", "plant fmi2GetReal (3)",
                 "reference fmi2DoStep", "reference fmi2GetReal (3)")
        return {name: spent / n for name, spent in zip(names, s)}


_NOOP_C = """
#include <stddef.h>
int noop_values(void *c, const unsigned *vr, size_t n, double *v) { return 0; }
int noop_step(void *c, double t, double h, int last) { return 0; }
"""


def ctypes_floor(n=200000):
    """CPU ns of ctypes calls to a no-op C function, made as the master's Python loop makes the FMI calls.

    Compiles a two-function library with ``gcc`` (None without gcc), views
    it as ``ctypes.PyDLL`` and calls it without ``argtypes`` on prebuilt
    ctypes arguments (the master's way), and, for comparison, as ``CDLL``
    with ``argtypes`` on plain ints and floats (the master's way before it
    called the FMUs' C functions directly). Returns ns per call and ``per_step`` for the 5 set/get and 3
    doStep calls of a paper step.
    """
    with tempfile.TemporaryDirectory(prefix="speed-noop-") as folder:
        source, library = os.path.join(folder, "noop.c"), os.path.join(folder, "libnoop.so")
        with open(source, "w") as f:
            f.write(_NOOP_C)
        try:
            subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-o", library, source], check=True,
                           capture_output=True)
        except (OSError, subprocess.CalledProcessError):
            return None
        buffer = (ctypes.c_double * 4)()
        out = {}
        # the master's Python loop: PyDLL, no argtypes, ctypes objects
        lib = ctypes.PyDLL(library)
        values, step = lib.noop_values, lib.noop_step
        handle, count = ctypes.c_void_p(ctypes.addressof(buffer)), ctypes.c_size_t(3)
        t_arg, h_arg, one = ctypes.c_double(0.0), ctypes.c_double(1e-3), ctypes.c_int(1)
        gc.collect()
        t0 = time.process_time()
        for _ in range(n):
            values(handle, buffer, count, buffer)
        t1 = time.process_time()
        for k in range(n):
            t_arg.value = k * 1e-3
            step(handle, t_arg, h_arg, one)
        t2 = time.process_time()
        out["set/get"], out["doStep"] = 1e9 * (t1 - t0) / n, 1e9 * (t2 - t1) / n
        out["per_step"] = 5 * out["set/get"] + 3 * out["doStep"]
        # the master's earlier way: CDLL (GIL released per call), argtypes converting ints and floats
        old = ctypes.CDLL(library)
        values2, step2 = old.noop_values, old.noop_step
        values2.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
        step2.argtypes = (ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
        address = ctypes.addressof(buffer)
        t0 = time.process_time()
        for _ in range(n):
            values2(address, address, 3, address)
        t1 = time.process_time()
        for k in range(n):
            step2(address, k * 1e-3, 1e-3, 1)
        t2 = time.process_time()
        out["set/get, argtypes + CDLL"] = 1e9 * (t1 - t0) / n
        out["doStep, argtypes + CDLL"] = 1e9 * (t2 - t1) / n
        out["per_step, argtypes + CDLL"] = 5 * out["set/get, argtypes + CDLL"] + 3 * out["doStep, argtypes + CDLL"]
        del values, step, lib, values2, step2, old
        return out


def timer_cost_ns():
    """Cost of one ``perf_counter_ns()`` read [ns] (subtracted from timed splits)."""
    clock = time.perf_counter_ns
    n = 200000
    t0 = clock()
    for _ in range(n):
        clock()
    return (clock() - t0) / n


# -- instruction counts (callgrind) --------------------------------------------------------------

_REGION_C = """
#include <valgrind/callgrind.h>
/* callgrind counts instructions only between the two toggles: inside body() */
void measured_region(void (*body)(void)) { CALLGRIND_TOGGLE_COLLECT; body(); CALLGRIND_TOGGLE_COLLECT; }
"""

#: layer name -> what runs inside the counted region, for ``--instructions``
INSTRUCTION_LAYERS = {
    "cores": "(b) the cores stepped directly",
    "slaves": "the slaves' Python classes stepped through do_step (the hot path's one Python call), no FMI",
    "fmi_calls": "the 8 FMI calls from Python (the Python loop's call style)",
    "python_loop": "the master's Python loop (Master.run, native_loop=False)",
    "c_loop": "the master's C loop (Master.run, the default)",
}


def region_library(folder):
    """Compile :data:`_REGION_C` into ``folder``; the library path, or None (no gcc or no valgrind headers)."""
    source, library = os.path.join(folder, "region.c"), os.path.join(folder, "libregion.so")
    with open(source, "w") as f:
        f.write(_REGION_C)
    try:
        subprocess.run(["gcc", "-O1", "-shared", "-fPIC", "-o", library, source], check=True, capture_output=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return library


def count_layer(layer, seconds, library):
    """Inside ``valgrind --tool=callgrind``: run one layer on the paper loop with only its steps counted."""
    region = ctypes.PyDLL(library).measured_region
    body_type = ctypes.CFUNCTYPE(None)
    system = paper_system(seconds, echo=lambda line: None)
    n, h = system.experiment.n_steps, system.experiment.step
    with Unpacked(system) as unpacked:
        if layer == "cores":
            cores = make_cores(system, RUN)
            region(body_type(lambda: step_cores(cores, n, h) and None))
        elif layer == "slaves":
            slaves = make_slaves(system, RUN)
            region(body_type(lambda: step_slaves(system, slaves, n, h) and None))
        elif layer == "fmi_calls":
            with instantiated(system, unpacked.dirs) as (master, instances, plan):
                calls = FmiCalls(system, master, plan)
                region(body_type(lambda: calls.run(n, h) and None))
        else:
            native = layer == "c_loop"

            def counted(step):
                def stepped(*args):
                    region(body_type(lambda: step(*args) and None))
                return stepped
            if native:
                real_step = master_module.stepping.NativeLoop.step
                master_module.stepping.NativeLoop.step = lambda self, *args: counted(
                    lambda *a: real_step(self, *a))(*args)
            master = Master(system, RUN, unpacked.dirs, native_loop=native)
            if not native:
                master._step = counted(master._step)
            result = master.run()
            if result.status != "ok" or result.stepping != ("C" if native else "Python"):
                raise SystemExit(f"{layer}: {result.status} {result.stepping} {result.message}")


def instruction_counts(seconds=2.0):
    """Instructions per 1 ms step of each :data:`INSTRUCTION_LAYERS` layer, counted by callgrind.

    Each layer runs in a process of its own under ``valgrind --tool=callgrind``
    (``PYTHONHASHSEED=0``) on the first ``seconds`` of the paper loop, with
    only its steps counted (set-up, imports and start-up are outside the
    counted region). Instruction counts do not move with the load of a shared
    machine; they are not times (a cache miss or a GIL hand-over costs more
    than an instruction). None without valgrind, its headers or gcc.
    """
    if shutil.which("valgrind") is None:
        return None
    with tempfile.TemporaryDirectory(prefix="speed-callgrind-") as folder:
        library = region_library(folder)
        if library is None:
            return None
        n = int(round(seconds / paper_system(seconds, echo=lambda line: None).experiment.step))
        counts = {}
        for layer in INSTRUCTION_LAYERS:
            print(f"  callgrind: {layer} ...", flush=True)
            command = ["valgrind", "--tool=callgrind", "--collect-atstart=no",
                       f"--callgrind-out-file={os.path.join(folder, layer + '.out')}",
                       sys.executable, os.path.abspath(__file__),
                       "--count-layer", layer, "--seconds", str(seconds), "--region", library]
            env = dict(os.environ, PYTHONHASHSEED="0")
            done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, env=env)
            match = re.search(r"Collected : (\d+)", done.stderr)
            if done.returncode != 0 or not match:
                raise RuntimeError(f"callgrind run of {layer} failed: {done.stderr.strip()[-500:]}")
            counts[layer] = int(match.group(1)) / n
        return {"instructions_per_step": counts, "simulated_s": seconds, "steps": n}


# -- master variants ---------------------------------------------------------------------------

#: name -> (Master options, GIL kept for pythonfmu FMUs); the first is the master as it runs
VARIANTS = [
    ("the master (C loop, GIL kept: ctypes.PyDLL)", {}, True),
    ("C loop, GIL released around the chunk (ctypes.CDLL)", {}, False),
    ("Python loop, GIL kept (ctypes.PyDLL)", {"native_loop": False}, True),
    ("Python loop, GIL released per FMI call (ctypes.CDLL)", {"native_loop": False}, False),
]


def variants(system, dirs, repeat):
    """CPU per step of the master's stepping loop in each of :data:`VARIANTS` (:func:`chunk_estimate`).

    The GIL policy is switched by replacing ``master._keeps_gil`` (the check
    of the FMU's binary) for the run; each variant's results are checked to
    equal the master's bit for bit.
    """
    reference = run_master(system, dirs)["result"]
    stamps = {name: [] for name, _, _ in VARIANTS}
    same, stepping_of = {}, {}
    real_keeps_gil = master_module._keeps_gil
    with fixed_chunks():
        for i in range(repeat):
            order = VARIANTS if i % 2 == 0 else VARIANTS[::-1]
            for name, options, keeps in order:
                master_module._keeps_gil = real_keeps_gil if keeps else (lambda fmu: False)
                try:
                    out = run_master(system, dirs, **options)
                finally:
                    master_module._keeps_gil = real_keeps_gil
                stamps[name].append(out["stamps"])
                result = out["result"]
                stepping_of[name] = result.stepping
                same[name] = bool(np.array_equal(result.signals["position"], reference.signals["position"])
                                  and np.array_equal(result.data, reference.data, equal_nan=True))
    best, medians = {}, {}
    for name, lists in stamps.items():
        best[name], medians[name] = chunk_estimate(lists)
    return {"cpu_per_step": best, "median_cpu_per_step": medians, "repetitions": repeat, "same_results": same,
            "stepping": stepping_of, "load": load_average()}


# -- the CLI check ---------------------------------------------------------------------------------

def cli_run(stop):
    """``servo-cosim run paper`` (no plots) in a subprocess: wall time and the jobs line it prints."""
    with tempfile.TemporaryDirectory(prefix="speed-cli-") as out:
        command = [sys.executable, "-m", "servo_cosim.scenarios.cli.main", "run", "paper", "--no-plots", "--out", out]
        if stop is not None:
            command += ["--stop-time", str(stop)]
        clock = Clock()
        done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
        wall, _ = clock.stop()
        summary = {}
        path = os.path.join(out, "summary.json")
        if os.path.exists(path):
            with open(path) as f:
                summary = json.load(f)
    jobs_line = next((line for line in done.stdout.splitlines() if re.search(r"\d+ runs? in ", line)), "")
    match = re.search(r"in (\d+) parallel processes", jobs_line)
    return {"command": " ".join(["servo-cosim"] + command[3:]), "returncode": done.returncode,
            "wall": wall, "jobs_line": jobs_line, "parallel_processes": int(match.group(1)) if match else 1,
            "cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
            "run_wall_times": {r["name"]: r["wall_time"] for r in summary.get("runs", [])},
            "run_cpu_times": {r["name"]: r["cpu_time"] for r in summary.get("runs", [])},
            "stderr_tail": done.stderr.strip().splitlines()[-3:]}


# -- the benchmark --------------------------------------------------------------------------------

def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def measure_cut(system, dirs, repeat, scipy_plan):
    """(a), (b) and (c) on one cut, ``repeat`` times back to back.

    Parameters
    ----------
    scipy_plan : dict
        (c) variant name -> ``(repetitions, simulated seconds)``: a variant
        runs in the first ``repetitions`` repetitions, over the first
        ``seconds`` of the cut; a shorter window's times are scaled to the
        whole cut (linear extrapolation, flagged in the output).
    """
    h = system.experiment.step
    n = system.experiment.n_steps
    transient = system.scenario.metrics.transient
    reps = []
    for i in range(repeat):
        rep = {}
        a = run_master(system, dirs)
        rep["a"] = {k: v for k, v in a.items() if k != "result"}
        q_a = a["result"].signals["position"]
        e_a = a["result"].signals["reference"] - q_a
        cores = make_cores(system, RUN)
        clock = Clock()
        q_b, q_ref_b, _ = step_cores(cores, n, h)
        rep["b"] = dict(zip(("wall", "cpu"), clock.stop()))
        rep["max_abs_q_a_minus_q_b"] = float(np.max(np.abs(q_a - q_b)))
        rep["rms_error_a"], rep["rms_error_b"] = rms(e_a), rms(q_ref_b - q_b)
        rep["c"] = {}
        for name, (repetitions, seconds) in scipy_plan.items():
            if i >= repetitions:
                continue
            method, analytic, scale = SCIPY_VARIANTS[name]
            m = min(n, int(round(seconds / h)))
            cores = make_cores(system, RUN)
            loop = ScipyLoop(cores["plant"].parameters, cores["controller"].parameters,
                             cores["reference"].parameters, method, analytic, scale)
            clock = Clock()
            q_c, q_ref_c, fev = loop.run(m, h)
            wall, cpu = clock.stop()
            after = np.arange(m + 1) * h >= transient
            dq_b, dq_a = np.abs(q_c - q_b[:m + 1]), np.abs(q_c - q_a[:m + 1])
            rep["c"][name] = {
                "simulated_s": m * h, "wall": wall * n / m, "cpu": cpu * n / m, "measured_wall": wall,
                "extrapolated": m < n, "rhs_evaluations_per_step": fev,
                "max_abs_q_c_minus_q_b": float(dq_b.max()), "max_abs_q_c_minus_q_a": float(dq_a.max()),
                "max_abs_q_c_minus_q_b_after_transient": float(dq_b[after].max()) if after.any() else None,
                "median_abs_q_c_minus_q_b": float(np.median(dq_b)),
                "fraction_abs_q_c_minus_q_b_over_1e-6": float(np.mean(dq_b > 1e-6)),
                "rms_error_c": rms(q_ref_c - q_c), "rms_error_b_same_window": rms(q_ref_b[:m + 1] - q_b[:m + 1]),
                "max_abs_q_ref_c_minus_q_ref_b": float(np.max(np.abs(q_ref_c - q_ref_b[:m + 1])))}
        rep["load"] = load_average()
        reps.append(rep)
        print(f"  repetition {i + 1}/{repeat}: a {rep['a']['wall']:.2f} s, b {rep['b']['wall']:.2f} s"
              + "".join(f", c[{k}] {v['measured_wall']:.1f} s for {v['simulated_s']:g} s" for k, v in rep["c"].items())
              + f" (wall; load {rep['load']})", flush=True)
    return summarize_cut(reps, n * h, transient)


def summarize_cut(reps, simulated, transient):
    """Best times, real-time factors and within-repetition ratios of one cut."""
    best = lambda key, clock: min(r[key][clock] for r in reps)
    out = {"simulated_s": simulated, "transient_s": transient, "repetitions": reps, "a": {}, "b": {}, "c": {}}
    for key in ("a", "b"):
        out[key] = {"wall": best(key, "wall"), "cpu": best(key, "cpu"), "rtf": simulated / best(key, "wall"),
                    "repetitions": len(reps)}
    out["a"]["stepping"] = reps[0]["a"]["stepping"]
    out["a"]["loop_cpu_per_step"] = min(r["a"]["loop_cpu_per_step"] for r in reps)
    out["a"]["loop_wall_per_step"] = min(r["a"]["loop_wall_per_step"] for r in reps)
    out["a_over_b"] = {clock: median([r["a"][clock] / r["b"][clock] for r in reps]) for clock in ("wall", "cpu")}
    out["max_abs_q_a_minus_q_b"] = max(r["max_abs_q_a_minus_q_b"] for r in reps)
    out["rms_error_a"], out["rms_error_b"] = reps[0]["rms_error_a"], reps[0]["rms_error_b"]
    for name in SCIPY_VARIANTS:
        runs = [r for r in reps if name in r["c"]]
        if not runs:
            continue
        c = {"wall": min(r["c"][name]["wall"] for r in runs), "cpu": min(r["c"][name]["cpu"] for r in runs),
             "repetitions": len(runs)}
        c["rtf"] = simulated / c["wall"]
        c["c_over_a"] = {clock: median([r["c"][name][clock] / r["a"][clock] for r in runs])
                         for clock in ("wall", "cpu")}
        c["c_over_b"] = {clock: median([r["c"][name][clock] / r["b"][clock] for r in runs])
                         for clock in ("wall", "cpu")}
        for key, value in runs[0]["c"][name].items():
            c.setdefault(key, value)
        out["c"][name] = c
    return out


def chunk_estimate(stamp_lists, skip=CHUNK):
    """CPU seconds per step from repeated runs: per chunk of steps, best and median across the runs.

    ``stamp_lists`` holds, for each repetition, ``(steps done, cpu time)``
    stamps. The chunks are those between the steps every repetition stamped,
    from step ``skip`` on (the first chunk carries warm-up and, in a master
    run, the set-up). Bursts of load on a shared machine hit some chunks of
    some repetitions; the sum over the chunks of the minimum across
    repetitions is the cost without them.

    Returns
    -------
    (float, float)
        Best and median estimates [s per step].
    """
    common = sorted(set.intersection(*[{k for k, _ in stamps} for stamps in stamp_lists]))
    bounds = [k for k in common if k >= skip]
    if len(bounds) < 2:
        raise ValueError("the repetitions share no chunk boundaries after the first chunk")
    times = np.array([[dict(stamps)[b] - dict(stamps)[a] for a, b in zip(bounds, bounds[1:])]
                      for stamps in stamp_lists])
    steps = bounds[-1] - bounds[0]
    return float(times.min(axis=0).sum() / steps), float(np.median(times, axis=0).sum() / steps)


def profile(system, dirs, repeat):
    """The layered profile of (a) on one cut (see the module docstring); CPU seconds per step.

    Each layer is run ``repeat`` times, interleaved with the others; its cost
    is :func:`chunk_estimate` over the same 500-step chunks of every layer.
    """
    h, n = system.experiment.step, system.experiment.n_steps
    stamps = {k: [] for k in ("cores", "slaves", "fmi_calls", "python_loop", "c_loop")}
    init = []
    checks = {}
    with fixed_chunks():
        for _ in range(repeat):
            cores = make_cores(system, RUN)
            gc.collect()
            got = []
            q_b = step_cores(cores, n, h, got)[0]
            stamps["cores"].append(got)
            slaves = make_slaves(system, RUN)
            gc.collect()
            got = []
            q_s = step_slaves(system, slaves, n, h, got)
            stamps["slaves"].append(got)
            with instantiated(system, dirs) as (master, instances, plan):
                calls = FmiCalls(system, master, plan)
                gc.collect()
                got = []
                q_f = calls.run(n, h, got)
                stamps["fmi_calls"].append(got)
            python = run_master(system, dirs, native_loop=False)
            stamps["python_loop"].append(python["stamps"])
            a = run_master(system, dirs)
            stamps["c_loop"].append(a["stamps"])
            (k0, c0), (k1, c1) = a["stamps"][0], a["stamps"][-1]
            init.append(a["cpu"] - (c1 - c0) * n / (k1 - k0))
            checks = {"q_end_cores": float(q_b[-1]), "q_end_slaves": float(q_s), "q_end_fmi_calls": float(q_f),
                      "q_end_python_loop": float(python["result"].signals["position"][-1]),
                      "q_end_master": float(a["result"].signals["position"][-1]), "stepping": a["stepping"]}
    best, medians = {}, {}
    for key, lists in stamps.items():
        best[key], medians[key] = chunk_estimate(lists)
    best["master_run"] = best["c_loop"] + min(init) / n
    medians["master_run"] = medians["c_loop"] + median(init) / n
    cores = make_cores(system, RUN)
    core_split = step_cores_timed(cores, n, h)
    with instantiated(system, dirs) as (master, instances, plan):
        call_split = FmiCalls(system, master, plan).run_timed(n, h)
    timer = timer_cost_ns()
    return {"layers_cpu_per_step": best, "layers_median_cpu_per_step": medians, "repetitions": repeat,
            "setup_and_free_cpu_s": init, "core_split_ns": core_split, "call_split_ns": call_split,
            "timer_ns": timer, "ctypes_floor_ns": ctypes_floor(), "checks": checks, "load": load_average()}


# -- printing ----------------------------------------------------------------------------------

def print_cut(title, cut):
    """The a / b / c table of one cut, ratios and the agreement of the trajectories."""
    print(f"\n{title}: {cut['simulated_s']:g} s simulated at 1 ms, run '{RUN}'")
    header = f"{'':47s} {'wall [s]':>9s} {'cpu [s]':>8s} {'x real time':>12s} {'runs':>5s}"
    print(header)
    print("-" * len(header))
    rows = [(f"(a) FMUs through the servo-cosim master ({cut['a']['stepping']} loop)", cut["a"]),
            ("(b) the cores stepped directly", cut["b"])]
    rows += [(f"(c) solve_ivp {name}" + (" **" if c.get("extrapolated") else ""), c) for name, c in cut["c"].items()]
    for name, value in rows:
        print(f"{name:47s} {value['wall']:9.2f} {value['cpu']:8.2f} {value['rtf']:11.1f}x {value['repetitions']:5d}")
    print(f"a/b = {cut['a_over_b']['wall']:.2f} wall, {cut['a_over_b']['cpu']:.2f} cpu (median over the repetitions)")
    for name, c in cut["c"].items():
        print(f"c/a = {c['c_over_a']['wall']:.1f} wall, {c['c_over_a']['cpu']:.1f} cpu   [{name}]")
    extrapolated = [(n, c) for n, c in cut["c"].items() if c.get("extrapolated")]
    for name, c in extrapolated:
        if c.get("from_cut"):
            print(f"** {name}: the 10 s cut's time x {cut['simulated_s'] / 10.0:g} (linear extrapolation, "
                  f"not measured on this length)")
        else:
            print(f"** {name}: measured on the first {c['simulated_s']:g} s, time x "
                  f"{cut['simulated_s'] / c['simulated_s']:g} (linear extrapolation)")
    print(f"agreement: max|q_a - q_b| = {cut['max_abs_q_a_minus_q_b']:.1e} rad (the FMUs run the same cores); "
          f"RMS tracking error a {cut['rms_error_a']:.4e}, b {cut['rms_error_b']:.4e} rad")
    for name, c in cut["c"].items():
        if c.get("from_cut"):
            continue
        print(f"  (c) {name}, first {c['simulated_s']:g} s: max|q_c - q_a| = max|q_c - q_b| = "
              f"{c['max_abs_q_c_minus_q_a']:.1e} rad, median {c['median_abs_q_c_minus_q_b']:.0e}, above 1e-6 rad "
              f"{100 * c['fraction_abs_q_c_minus_q_b_over_1e-6']:.1f} % of the time; RMS error "
              f"{c['rms_error_c']:.5e} vs {c['rms_error_b_same_window']:.5e} rad; "
              f"{c['rhs_evaluations_per_step']:.1f} rhs calls per step")
    if cut["c"]:
        print("  (the differences peak for a few ms at the joint's break-away events, where the closed loop "
              "amplifies the integrators' local errors; see benchmarks/accuracy.py)")


def print_profile(p, label, counts=None):
    """The layered profile table (best and median CPU, instructions when counted) and the per-call table."""
    runs = p["repetitions"]
    columns = {"best": {k: 1e6 * v for k, v in p["layers_cpu_per_step"].items()},
               "median": {k: 1e6 * v for k, v in p["layers_median_cpu_per_step"].items()}}
    ir = None
    if counts:
        ir = {k: 1e-3 * v for k, v in counts["instructions_per_step"].items()}
        ir["master_run"] = float("nan")
    print(f"\nWhere the time of (a) goes ({label}, CPU us per 1 ms step; {runs} interleaved repetitions, "
          f"best and median per {CHUNK}-step chunk" + (f"; k instructions per step, callgrind, first "
                                                      f"{counts['simulated_s']:g} s" if ir else "") + ")")
    header = f"{'layer':72s} {'best':>6s} {'share':>6s} {'median':>7s}" + (f" {'k instr':>8s}" if ir else "")
    print(header)
    print("-" * len(header))
    split, timer = p["core_split_ns"], p["timer_ns"]
    net = {k: max(split[k] - timer, 0.0) for k in ("plant", "controller", "reference")}
    glue = max(split["total"] - sum(net.values()) - 4 * timer, 0.0)
    total = columns["best"]["master_run"]

    def row(name, key_or_fn, indent=2, counted=True):
        value = lambda L: key_or_fn(L) if callable(key_or_fn) else L[key_or_fn]
        best, med = value(columns["best"]), value(columns["median"])
        line = f"{' ' * indent}{name:{72 - indent}s} {best:6.1f} {100 * best / total:5.0f}% {med:7.1f}"
        if ir:
            line += f" {value(ir):8.1f}" if counted else f" {'':8s}"
        print(line)
    # (b) split by the shares of its timed pass (one timer read per core step charged to it)
    for name in ("plant", "controller", "reference"):
        row(f"{name} core: step()", lambda L, name=name: L["cores"] * net[name] / (sum(net.values()) + glue))
    row("(b) glue: copying the inputs, recording 3 signals, the loop",
        lambda L: L["cores"] * glue / (sum(net.values()) + glue))
    row("= (b) cores stepped directly", "cores", 0)
    row("slave wrappers: CoreSlave.do_step around the cores' step (Python)", lambda L: L["slaves"] - L["cores"])
    row("= the slaves' Python classes driven directly, no FMI", "slaves", 0)
    print("  the Python loop (native_loop=False):")
    row("FMI call overhead: the native layer's hot path, ctypes (8 calls)",
        lambda L: L["fmi_calls"] - L["slaves"])
    floor = p.get("ctypes_floor_ns")
    if floor:
        row("of which ctypes alone (8 no-op C calls, the Python loop's call style)",
            lambda L: 1e-3 * floor["per_step"], 4, counted=False)
        row("  (the same 8 calls the earlier way: argtypes, GIL released per call)",
            lambda L: 1e-3 * floor["per_step, argtypes + CDLL"], 4, counted=False)
    row("= the 8 FMI calls from Python (no copies, checks or recording)", "fmi_calls", 0)
    row("Python loop bookkeeping: gather, status checks, snapshot row, the loop",
        lambda L: L["python_loop"] - L["fmi_calls"])
    row("= the master's Python loop", "python_loop", 0)
    print("  the C loop (the default, scenarios/engine/native/stepping.c):")
    row("the native layer's hot path, C loop (8 calls, no ctypes)", lambda L: L["c_loop"] - L["slaves"])
    row("= (a) the master's C loop", "c_loop", 0)
    row("instantiate, initialize, free (once per run; spread over the cut)",
        lambda L: L["master_run"] - L["c_loop"], counted=False)
    row("= (a) Master.run", "master_run", 0, counted=False)
    print("(each '=' row is a closed-loop run of its own; the rows between are differences of them)")
    calls = p["call_split_ns"]
    total_calls = sum(calls.values())
    print(f"\nThe 8 FMI calls of one step from Python (timed pass, wall ns per call, one {timer:.0f} ns timer read "
          f"included)")
    header = f"{'call':40s} {'ns':>8s} {'share':>6s}"
    print(header)
    print("-" * len(header))
    for name, value in calls.items():
        print(f"{name:40s} {value:8.0f} {100 * value / total_calls:5.0f}%")
    print(f"{'sum':40s} {total_calls:8.0f}")
    print("the cores' step() in a timed pass of (b), wall ns: "
          + ", ".join(f"{k} {split[k]:.0f}" for k in ("controller", "plant", "reference")))


def print_modes(costs, label):
    """The controller's step per mode (:func:`mode_step_costs`)."""
    print(f"\nThe controller's step per mode ({label}, (b), wall ns per step, best of the repetitions)")
    print(f"{'mode':4s} {'name':20s} {'controller':>10s} {'whole pass':>10s}")
    for number, row in costs.items():
        print(f"{number:4d} {row['name']:20s} {row['controller_ns']:10.0f} {row['loop_ns']:10.0f}")


def print_variants(v):
    """The master variants table (best and median of the interleaved repetitions)."""
    base_name = VARIANTS[0][0]
    base, base_median = v["cpu_per_step"][base_name], v["median_cpu_per_step"][base_name]
    print(f"\nThe master's stepping loop, by variant (10 s cut, CPU us per step, {v['repetitions']} interleaved "
          f"repetitions, best and median per {CHUNK}-step chunk; cost against the master as it runs)")
    header = f"{'variant':60s} {'best':>6s} {'cost':>7s} {'median':>7s} {'cost':>7s} {'same':>5s}"
    print(header)
    print("-" * len(header))
    for name, _, _ in VARIANTS:
        value, med = v["cpu_per_step"][name], v["median_cpu_per_step"][name]
        print(f"{name:60s} {1e6 * value:6.1f} {100 * (value - base) / base:+6.1f}% {1e6 * med:7.1f} "
              f"{100 * (med - base_median) / base_median:+6.1f}% {'yes' if v['same_results'][name] else 'NO':>5s}")
    print("same: the recorded position signal and the decimated CSV rows equal the master's, bit for bit")


def print_targets(targets):
    print("\nTargets (the master's speed targets, for a 2-core machine)")
    header = f"{'target':92s} {'measured':>18s} {'met':>4s}"
    print(header)
    print("-" * len(header))
    for name, measured, met in targets:
        print(f"{name:92s} {measured:>18s} {('yes' if met else 'NO') if met is not None else '-':>4s}")


def extrapolate_full(full, cut):
    """(c) rows of the full run from the 10 s cut (times x 10) for the variants not run on it."""
    factor = full["simulated_s"] / cut["simulated_s"]
    for name, c in cut["c"].items():
        if name in full["c"]:
            continue
        row = {key: c[key] for key in ("repetitions", "rhs_evaluations_per_step")}
        row.update({"wall": factor * c["wall"], "cpu": factor * c["cpu"], "extrapolated": True, "from_cut": True})
        row["rtf"] = full["simulated_s"] / row["wall"]
        row["c_over_a"] = {clock: row[clock] / full["a"][clock] for clock in ("wall", "cpu")}
        row["c_over_b"] = {clock: row[clock] / full["b"][clock] for clock in ("wall", "cpu")}
        full["c"][name] = row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="the 10 s cut only (about 1 minute)")
    mode.add_argument("--full", action="store_true",
                      help="also (c) on the full 100 s and servo-cosim run paper in full (long)")
    parser.add_argument("--repeat", type=int, default=3, help="repetitions of the 10 s cut (best of; default 3)")
    parser.add_argument("--out", default=os.path.join(RESULTS, "speed.json"), help="JSON output file")
    parser.add_argument("--instructions", action="store_true",
                        help="also count the instructions per step of each profile layer with valgrind's "
                             "callgrind (about 3 minutes more; needs valgrind and its headers)")
    # the callgrind worker (see instruction_counts): run one layer inside the counted region
    parser.add_argument("--count-layer", choices=list(INSTRUCTION_LAYERS), help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, default=2.0, help=argparse.SUPPRESS)
    parser.add_argument("--region", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.count_layer:
        count_layer(args.count_layer, args.seconds, args.region)
        return 0
    started = Clock()
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    info = {"python": platform.python_version(), "machine": platform.machine(), "cpus": cpus,
            "load_at_start": load_average(), "mode": "quick" if args.quick else ("full" if args.full else "default"),
            "command": "python benchmarks/speed.py" + (" --quick" if args.quick else " --full" if args.full else "")
                       + (" --instructions" if args.instructions else ""),
            "sources": source_fingerprint()}
    print(f"servo-cosim speed benchmark ({info['mode']}): Python {info['python']}, {cpus} CPUs, "
          f"load average {info['load_at_start']} at start")
    print("sources: " + ", ".join(f"{k} {v}" for k, v in info["sources"].items()))
    out = {"info": info}
    lsoda, radau, radau_fd = SCIPY_VARIANTS
    if args.quick:
        plan = {lsoda: (max(1, args.repeat - 1), CUT), radau: (1, 2.0)}
    else:
        plan = {lsoda: (args.repeat, CUT), radau: (1, CUT), radau_fd: (1, 2.0)}
    repeat_profile = 4 if args.quick else 9

    cut_system = paper_system(CUT)
    info["fmus"] = fmu_fingerprint(cut_system)
    print("FMUs: " + ", ".join(f"{k} {v['sha256']}" + (" (native layer)" if v["native_layer"] else "")
                               for k, v in info["fmus"].items()))
    with Unpacked(cut_system) as unpacked:
        print(f"\n10 s cut: {args.repeat} repetitions of a, b, c back to back", flush=True)
        out["cut"] = measure_cut(cut_system, unpacked.dirs, args.repeat, plan)
        print("profile of (a) ...", flush=True)
        out["profile"] = profile(cut_system, unpacked.dirs, repeat_profile)
        print("controller modes ...", flush=True)
        out["modes"] = mode_step_costs(cut_system, cut_system.experiment.n_steps, 2 if args.quick else 3)
        print("master variants ...", flush=True)
        out["variants"] = variants(cut_system, unpacked.dirs, repeat_profile)
    if args.instructions:
        print("instruction counts (callgrind) ...", flush=True)
        out["instructions"] = instruction_counts()
    if not args.quick:
        full_system = paper_system(FULL)
        with Unpacked(full_system) as unpacked:
            full_plan = {lsoda: (1, FULL), radau: (1, FULL)} if args.full else {}
            print("\nfull 100 s: 2 repetitions of a, b" + (", c once (LSODA, Radau)" if args.full else ""),
                  flush=True)
            out["full"] = measure_cut(full_system, unpacked.dirs, 2, full_plan)
        extrapolate_full(out["full"], out["cut"])
    print("\nservo-cosim run paper" + ("" if args.full else " --stop-time 10") + " --no-plots ...", flush=True)
    out["cli"] = cli_run(None if args.full else CUT)
    info["load_at_end"] = load_average()
    info["benchmark_wall_s"] = started.stop()[0]

    # -- report ------------------------------------------------------------------------------
    print_cut("10 s cut", out["cut"])
    if "full" in out:
        print_cut("Full paper run", out["full"])
    print_profile(out["profile"], "10 s cut", out.get("instructions"))
    print_modes(out["modes"], "10 s cut")
    if args.instructions and out["instructions"] is None:
        print("(no instruction counts: valgrind, its headers (valgrind/callgrind.h) or gcc is missing)")
    print_variants(out["variants"])
    cli = out["cli"]
    print(f"\n{cli['command']}: {cli['wall']:.1f} s wall, exit status {cli['returncode']}, "
          f"{cli['cpus']} CPUs; it printed: \"{cli['jobs_line'].strip()}\"")
    if cli["run_wall_times"]:
        print("  each run (wall / cpu s): " + ", ".join(
            f"{k} {v:.1f}/{cli['run_cpu_times'][k]:.1f}" for k, v in cli["run_wall_times"].items()))

    cut = out["cut"]
    full_a = out["full"]["a"] if "full" in out else {"wall": 10.0 * cut["a"]["wall"], "cpu": 10.0 * cut["a"]["cpu"]}
    targets = [
        ("(a) full 100 s run in <= 8 s wall" + ("" if "full" in out else " [10 s cut x 10]"),
         f"{full_a['wall']:.1f} s ({FULL / full_a['wall']:.1f}x rt)", full_a["wall"] <= 8.0),
        ("(a) full 100 s run in <= 8 s, cpu time", f"{full_a['cpu']:.1f} s", full_a["cpu"] <= 8.0),
    ]
    for label, ratios in (("10 s cut", cut), ("100 s run", out.get("full"))):
        for clock in ("wall", "cpu") if ratios else ():
            value = ratios["a_over_b"][clock]
            targets.append((f"(a) <= {A_OVER_B_TARGET:g} (b): a/b {clock}, {label}", f"{value:.2f}",
                            value <= A_OVER_B_TARGET))
    for name in SCIPY_VARIANTS:
        if name in cut["c"]:
            value = cut["c"][name]["c_over_a"]["wall"]
            targets.append((f"(c) >= 50 (a): c/a wall, 10 s cut, {name}", f"{value:.1f}", value >= 50.0))
            bound = cut["c"][name]["c_over_b"]["wall"]
            targets.append((f"  c/b, what c/a would be with a master that cost nothing, {name}", f"{bound:.1f}",
                            None))
    targets.append(("servo-cosim run paper: parallel processes", f"{cli['parallel_processes']} of {cli['cpus']} CPUs",
                    cli["parallel_processes"] == min(5, cli["cpus"])))
    print_targets(targets)
    out["targets"] = [{"target": t, "measured": m, "met": ok} for t, m, ok in targets]
    print(f"\nload average {info['load_at_start']} at start, {info['load_at_end']} at the end "
          f"({cpus} CPUs); the benchmark took {info['benchmark_wall_s']:.0f} s")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=2, default=_json_default)
    print("wrote", os.path.relpath(args.out, os.getcwd()))
    return 0


def _json_default(value):
    if isinstance(value, np.ndarray):
        return None  # the recorded arrays stay out of the JSON
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return str(value)


if __name__ == "__main__":
    sys.exit(main())
