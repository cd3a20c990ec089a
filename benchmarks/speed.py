"""Speed of the paper's closed loop three ways, measured side by side in one run.

The loop is the paper scenario (``scenarios/paper.toml``: eq. 13 at 1 ms, LuGre
joint with z0 = 3e-5 rad, the controller's identified parameters, run
``fuzzy_observer``), stepped as

(a) the three FMUs of ``dist/`` through the servo-cosim master
    (:class:`scenarios.master.Master`, the code ``servo-cosim run`` runs for
    each run), one run in this process;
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

Profile of (a), by layers, each a closed-loop run of the 10 s cut with the
same data flow, the layers interleaved and repeated; a layer's cost is the
sum over its 500-step chunks of the chunk's smallest CPU time across the
repetitions (:func:`chunk_estimate`; the median is printed beside it):

* (b), split between the cores by a pass with a timer around each ``step``;
* the slaves: the FMUs' Python classes (``fmu_src``, ``CoreSlave``)
  instantiated in this process and driven through ``set_real`` / ``do_step``
  / ``get_real`` with fresh argument lists, no FMI: (slaves - cores) is the
  Python side of the FMI calls;
* the FMI calls only: the FMUs loaded and instantiated by the master, the
  eight ``fmi2SetReal`` / ``fmi2DoStep`` / ``fmi2GetReal`` calls of a step made
  the master's way, the outputs written straight where the next
  ``fmi2SetReal`` reads them (no copies, checks or recording): (FMI calls -
  slaves) is pythonfmu's C++ layer (and the native layer) plus ctypes; a
  no-op C function called the same way (:func:`ctypes_floor`) gives the
  ctypes part;
* the master's loop (timed from its progress callbacks): (master loop - FMI
  calls) is the master's bookkeeping (gather, status checks, recording);
* ``Master.run`` as a whole: the rest is instantiation, set-up and freeing.

Prototypes of changes to the master (``scenarios/master.py``) and the slave
(``fmu_src/core_slave.py``), replayed here without editing them, each
checked to record exactly what the master records: FMI functions called
without ``argtypes`` on prebuilt ctypes arguments, ``PyDLL`` handles that keep
the GIL, one-row snapshot recording, a cached fast path in the slaves'
get/set, and the Gauss-Seidel loop in C (:data:`_C_LOOP`, compiled with gcc,
one ctypes call per 500 steps).

Run ``python benchmarks/speed.py`` (about 1 minute on a quiet 2-core machine,
2-4 when it is loaded), ``--quick`` (the 10 s cut only) or ``--full`` (adds
(c) on 100 s and ``servo-cosim run paper`` in full, several minutes more). It
prints aligned tables and writes ``benchmarks/results/speed.json``. Nothing
asserts on timing.
"""
import argparse
from contextlib import contextmanager
import ctypes
import functools
import gc
import hashlib
import json
import math
import operator
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
import zipfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from scipy.integrate import solve_ivp  # noqa: E402

import build_fmus  # noqa: E402
from controller import ControllerParameters, FuzzyFrictionController, ReferenceTrajectory  # noqa: E402
from controller import TrajectoryParameters  # noqa: E402
from fmu_src.core_slave import variable_specs  # noqa: E402
from plant import FrictionJoint, JointParameters  # noqa: E402
from scenarios import master as master_module  # noqa: E402
from scenarios.fmus import Unpacked, load_system  # noqa: E402
from scenarios.master import Master, _Recorder  # noqa: E402
from scenarios.scenario import load  # noqa: E402

RESULTS = os.path.join(ROOT, "benchmarks", "results")
RUN = "fuzzy_observer"
FULL = 100.0
CUT = 10.0
CHUNK = 500  # steps between the CPU stamps of the profile (the master's progress interval)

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
    """Short SHA-256 of the sources the numbers depend on (cores, slave, master), to tell runs apart."""
    groups = {"plant": ["plant"], "controller": ["controller"], "fmu_src/core_slave.py": ["fmu_src/core_slave.py"],
              "scenarios/master.py": ["scenarios/master.py"]}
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
        raise SystemExit("scenarios/paper.toml no longer has the wiring this benchmark hard-codes; update it")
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
    (:func:`fmu_src.core_slave.variable_specs`).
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

    ``stamps``, a list, receives the CPU time at every :data:`CHUNK` steps.
    """
    c, p, r = cores["controller"], cores["plant"], cores["reference"]
    q, q_ref, qd_ref = np.empty(n + 1), np.empty(n + 1), np.empty(n + 1)
    q[0], q_ref[0], qd_ref[0] = p.q, r.q_ref, r.qd_ref
    c_step, p_step, r_step = c.step, p.step, r.step
    stamp = (stamps if stamps is not None else []).append
    for k0 in range(0, n, CHUNK):
        stamp(time.process_time())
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
    stamp(time.process_time())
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

def run_master(system, dirs, run=RUN):
    """(a): one ``Master.run``; wall/CPU of the whole run and of its stepping loop alone.

    The loop is timed between the master's progress callbacks (every 500
    steps): ``loop_*`` are per step, ``setup_*`` the time before the first
    step (instantiation, parameters, initialization), ``teardown_*`` after
    the last (freeing the instances).
    """
    stamps = []
    clock = Clock()
    result = Master(system, run, dirs).run(
        progress=lambda fraction: stamps.append((time.perf_counter(), time.process_time())))
    wall, cpu = clock.stop()
    if result.status != "ok":
        raise RuntimeError(result.message)
    n = result.n_steps
    first = min(500, n)
    steps = n - first
    loop_wall = (stamps[-1][0] - stamps[0][0]) / steps if steps else wall / n
    loop_cpu = (stamps[-1][1] - stamps[0][1]) / steps if steps else cpu / n
    return {"wall": wall, "cpu": cpu, "loop_wall_per_step": loop_wall, "loop_cpu_per_step": loop_cpu,
            "setup_wall": stamps[0][0] - clock.wall - first * loop_wall,
            "setup_cpu": stamps[0][1] - clock.cpu - first * loop_cpu,
            "teardown_wall": clock.wall + wall - stamps[-1][0], "teardown_cpu": clock.cpu + cpu - stamps[-1][1],
            "cpu_stamps": [cpu_stamp for _, cpu_stamp in stamps], "result": result}


@contextmanager
def instantiated(system, dirs, run=RUN):
    """The master's FMU instances and per-step plan, initialized, outputs at t0 read; freed on exit.

    Uses the master's own set-up methods (``_layout``, ``_instantiate``,
    ``_plan``), so the instances are exactly those of a run.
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
            if entry[14]:
                entry[4](entry[1], entry[11], entry[14], entry[12])
        yield master, instances, plan
    finally:
        master._free(instances, initialized, {})
        master_module._active_master = previous


# -- profile layers ----------------------------------------------------------------------------

def _vr(system, ref):
    component, variable = ref.split(".")
    return system.components[component].variables[variable].value_reference


def make_slaves(system, run):
    """The FMUs' Python slave classes instantiated in this process, set up as in a run (no FMI)."""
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
        slaves[name] = slave
    return slaves


def step_slaves(system, slaves, n, h, stamps=None):
    """``n`` closed-loop steps through the slaves' ``set_real`` / ``do_step`` / ``get_real``.

    The calls and their arguments are those of a master step (fresh lists of
    value references and values, as pythonfmu's C++ layer builds them).
    """
    vr = lambda *refs: [_vr(system, ref) for ref in refs]
    c_in = vr("controller.q_ref", "controller.qd_ref", "controller.qdd_ref", "controller.q", "controller.qd")
    c_out, p_in = vr("controller.tau"), vr("plant.tau")
    p_out = vr("plant.q_measured", "plant.qd", "plant.q")
    r_out = vr("reference.q_ref", "reference.qd_ref", "reference.qdd_ref")
    c, p, r = slaves["controller"], slaves["plant"], slaves["reference"]
    ref_values, plant_values = r.get_real(list(r_out)), p.get_real(list(p_out))
    start = system.experiment.start
    stamp = (stamps if stamps is not None else []).append
    for k0 in range(0, n, CHUNK):
        stamp(time.process_time())
        for k in range(k0, min(k0 + CHUNK, n)):
            t = start + k * h
            c.set_real(list(c_in), ref_values + plant_values[:2])
            c.do_step(t, h)
            tau = c.get_real(list(c_out))
            p.set_real(list(p_in), tau)
            p.do_step(t, h)
            plant_values = p.get_real(list(p_out))
            r.do_step(t, h)
            ref_values = r.get_real(list(r_out))
    stamp(time.process_time())
    return plant_values[2]


class FmiCalls:
    """The eight FMI calls of a master step, with the outputs written where the next set reads them.

    ``x`` holds ``[q_ref, qd_ref, qdd_ref, q_measured, qd, q]``: the
    reference's ``fmi2GetReal`` fills ``x[0:3]``, the plant's ``x[3:6]`` and
    the controller's ``fmi2SetReal`` reads ``x[0:5]``; ``y = [tau]`` goes from
    the controller's get to the plant's set. The functions are the master's
    (``plan`` entries: ``argtypes`` with ``void*`` addresses).
    """

    def __init__(self, system, plan):
        def array(kind, values):
            return (kind * len(values))(*values)
        self.x = (ctypes.c_double * 6)()
        self.y = (ctypes.c_double * 1)()
        self.vrs = [array(ctypes.c_uint, [_vr(system, ref) for ref in refs]) for refs in (
            ("controller.q_ref", "controller.qd_ref", "controller.qdd_ref", "controller.q", "controller.qd"),
            ("controller.tau",), ("plant.tau",), ("plant.q_measured", "plant.qd", "plant.q"),
            ("reference.q_ref", "reference.qd_ref", "reference.qdd_ref"))]
        self.plan = plan
        self.start = system.experiment.start

    def run(self, n, h, stamps=None):
        """``n`` steps; returns ``q`` at the end (``stamps``: CPU time every :data:`CHUNK` steps)."""
        c, p, r = self.plan
        x, y = ctypes.addressof(self.x), ctypes.addressof(self.y)
        c_in, c_out, p_in, p_out, r_out = (ctypes.addressof(a) for a in self.vrs)
        ch, c_do, c_set, c_get = c[1], c[2], c[3], c[4]
        ph, p_do, p_set, p_get = p[1], p[2], p[3], p[4]
        rh, r_do, r_get = r[1], r[2], r[4]
        r_get(rh, r_out, 3, x)
        p_get(ph, p_out, 3, x + 24)
        start = self.start
        stamp = (stamps if stamps is not None else []).append
        for k0 in range(0, n, CHUNK):
            stamp(time.process_time())
            for k in range(k0, min(k0 + CHUNK, n)):
                t = start + k * h
                c_set(ch, c_in, 5, x)
                c_do(ch, t, h, 1)
                c_get(ch, c_out, 1, y)
                p_set(ph, p_in, 1, y)
                p_do(ph, t, h, 1)
                p_get(ph, p_out, 3, x + 24)
                r_do(rh, t, h, 1)
                r_get(rh, r_out, 3, x)
        stamp(time.process_time())
        return self.x[5]

    def run_timed(self, n, h):
        """As :meth:`run` with a ``perf_counter_ns`` timer around each call: ns per call."""
        c, p, r = self.plan
        x, y = ctypes.addressof(self.x), ctypes.addressof(self.y)
        c_in, c_out, p_in, p_out, r_out = (ctypes.addressof(a) for a in self.vrs)
        ch, c_do, c_set, c_get = c[1], c[2], c[3], c[4]
        ph, p_do, p_set, p_get = p[1], p[2], p[3], p[4]
        rh, r_do, r_get = r[1], r[2], r[4]
        r_get(rh, r_out, 3, x)
        p_get(ph, p_out, 3, x + 24)
        clock = time.perf_counter_ns
        s = [0] * 8
        start = self.start
        for k in range(n):
            t = start + k * h
            t0 = clock()
            c_set(ch, c_in, 5, x)
            t1 = clock()
            c_do(ch, t, h, 1)
            t2 = clock()
            c_get(ch, c_out, 1, y)
            t3 = clock()
            p_set(ph, p_in, 1, y)
            t4 = clock()
            p_do(ph, t, h, 1)
            t5 = clock()
            p_get(ph, p_out, 3, x + 24)
            t6 = clock()
            r_do(rh, t, h, 1)
            t7 = clock()
            r_get(rh, r_out, 3, x)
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
    """CPU ns of a ctypes call to a no-op C function declared as the master declares the FMI ones.

    Compiles a two-function library with ``gcc`` (None without gcc). Returns
    ``{"set/get": ns, "doStep": ns, "per_step": ns}`` with ``per_step`` for
    the 5 set/get and 3 doStep calls of a paper step.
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
        lib = ctypes.CDLL(library)
        values, step = lib.noop_values, lib.noop_step
        values.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
        step.argtypes = (ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
        values.restype = step.restype = ctypes.c_int
        buffer = (ctypes.c_double * 4)()
        address = ctypes.addressof(buffer)
        gc.collect()
        t0 = time.process_time()
        for _ in range(n):
            values(address, address, 3, address)
        t1 = time.process_time()
        for k in range(n):
            step(address, k * 1e-3, 1e-3, 1)
        t2 = time.process_time()
        out = {"set/get": 1e9 * (t1 - t0) / n, "doStep": 1e9 * (t2 - t1) / n}
        out["per_step"] = 5 * out["set/get"] + 3 * out["doStep"]
        # the same calls without argtypes, on prebuilt ctypes arguments (the first prototype)
        plain = ctypes.CDLL(library)
        values2, step2 = plain.noop_values, plain.noop_step
        handle, count = ctypes.c_void_p(address), ctypes.c_size_t(3)
        t_arg, h_arg, one = ctypes.c_double(0.0), ctypes.c_double(1e-3), ctypes.c_int(1)
        t0 = time.process_time()
        for _ in range(n):
            values2(handle, buffer, count, buffer)
        t1 = time.process_time()
        for k in range(n):
            t_arg.value = k * 1e-3
            step2(handle, t_arg, h_arg, one)
        t2 = time.process_time()
        out["set/get, no argtypes"] = 1e9 * (t1 - t0) / n
        out["doStep, no argtypes"] = 1e9 * (t2 - t1) / n
        out["per_step, no argtypes"] = 5 * out["set/get, no argtypes"] + 3 * out["doStep, no argtypes"]
        del values, step, lib, values2, step2, plain
        return out


def timer_cost_ns():
    """Cost of one ``perf_counter_ns()`` read [ns] (subtracted from timed splits)."""
    clock = time.perf_counter_ns
    n = 200000
    t0 = clock()
    for _ in range(n):
        clock()
    return (clock() - t0) / n


# -- prototypes of master / slave changes --------------------------------------------------------

def _call_arguments(instances, plan, master, h, objects, pydll):
    """Per component: the FMI functions and their arguments in the style of a prototype.

    ``objects``: functions without ``argtypes``, called with prebuilt ctypes
    objects (``c_void_p`` handle, the value-reference and value arrays,
    ``c_size_t`` counts, one ``c_double`` for the time updated per step).
    ``pydll``: the functions taken from a ``ctypes.PyDLL`` view of the same
    library, so the GIL is kept across the call (pythonfmu takes it anyway).
    """
    entries = []
    for (index, handle, do_step, set_real, get_real, in_refs, in_view, in_values, n_in, gather, delayed,
         out_refs, out_values, n_every, n_all), name in zip(plan, master.order):
        fmu = instances[name]
        if objects or pydll:
            library = (ctypes.PyDLL if pydll else ctypes.CDLL)(fmu.dll._name, handle=fmu.dll._handle)
            do_step, set_real, get_real = library.fmi2DoStep, library.fmi2SetReal, library.fmi2GetReal
            for function in (do_step, set_real, get_real):
                function.restype = ctypes.c_int
            if not objects:
                address = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
                set_real.argtypes = get_real.argtypes = address
                do_step.argtypes = (ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
        if objects:
            handle = ctypes.c_void_p(handle)
            in_refs = (ctypes.c_uint * max(n_in, 1)).from_address(in_refs)
            in_values = (ctypes.c_double * n_in).from_address(in_values) if n_in else None
            out_refs = (ctypes.c_uint * max(n_all, 1)).from_address(out_refs)
            out_values = (ctypes.c_double * max(n_all, 1)).from_address(out_values)
            n_in_arg, n_every_arg, n_all_arg = ctypes.c_size_t(n_in), ctypes.c_size_t(n_every), ctypes.c_size_t(n_all)
        else:
            n_in_arg, n_every_arg, n_all_arg = n_in, n_every, n_all
        entries.append((index, handle, do_step, set_real, get_real, in_refs, in_view, in_values, n_in, n_in_arg,
                        gather, delayed, out_refs, out_values, n_every, n_all, n_every_arg, n_all_arg))
    return entries


def prototype_loop(system, dirs, n, objects=False, pydll=False, snapshot=False, chunk=500):
    """The master's Gauss-Seidel loop and recording, replayed with the given changes.

    Without changes it is the loop of ``Master._step_gauss_seidel`` plus
    ``_Recorder.record`` (same plan, gather, status checks, recording).
    ``snapshot``: instead of three ``np.take`` calls per step, one row copy
    of the whole value store per step into a chunk buffer, the signal
    columns and the decimated rows extracted from it once per chunk.

    Returns
    -------
    dict
        ``cpu_per_step``, ``wall_per_step`` [s] and the recorded position
        signal and decimated rows (to check they equal the master's).
    """
    h, start = system.experiment.step, system.experiment.start
    d = system.scenario.decimation
    with instantiated(system, dirs) as (master, instances, plan):
        recorder = _Recorder(master, n, d)
        recorder.initial()
        entries = _call_arguments(instances, plan, master, h, objects, pydll)
        store, store_np = master.store, master.store_np
        time_arg = ctypes.c_double(start) if objects else None
        h_arg = ctypes.c_double(h) if objects else h
        one = ctypes.c_int(1) if objects else 1
        if snapshot:
            rows = np.empty((chunk, len(store_np)))
        clock = Clock()
        stamps = []
        for k0 in range(0, n, chunk):
            stamps.append(time.process_time())
            k1 = min(k0 + chunk, n)
            for k in range(k0, k1):
                t = start + k * h
                if objects:
                    time_arg.value = t
                    t_arg = time_arg
                else:
                    t_arg = t
                row = (k + 1) % d == 0
                for (index, handle, do_step, set_real, get_real, in_refs, in_view, in_values, n_in, n_in_arg,
                     gather, delayed, out_refs, out_values, n_every, n_all, n_every_arg, n_all_arg) in entries:
                    if n_in:
                        in_view[:] = gather(store)
                        for slot, line in delayed:
                            line.append(store[slot])
                            store[slot] = line[0]
                        status = set_real(handle, in_refs, n_in_arg, in_values)
                        if status > 1:
                            raise RuntimeError(f"fmi2SetReal returned {status}")
                    status = do_step(handle, t_arg, h_arg, one)
                    if status > 1:
                        raise RuntimeError(f"fmi2DoStep returned {status}")
                    if n_all if row else n_every:
                        status = get_real(handle, out_refs, n_all_arg if row else n_every_arg, out_values)
                        if status > 1:
                            raise RuntimeError(f"fmi2GetReal returned {status}")
                if snapshot:
                    rows[k - k0] = store_np
                else:
                    recorder.record(k)
            if snapshot:
                _extract_rows(recorder, rows, k0, k1)
        stamps.append(time.process_time())
        wall, cpu = clock.stop()
        columns, data, signals = recorder.results(system.experiment, n)
    return {"cpu_per_step": cpu / n, "wall_per_step": wall / n, "stamps": stamps, "position": signals["position"],
            "data": data}


def _extract_rows(recorder, rows, k0, k1):
    """Snapshot recording: copy one chunk's rows into the recorder's arrays (what ``record`` would)."""
    d, m = recorder.d, k1 - k0
    block = rows[:m]
    if recorder.has_sig:
        recorder.signals[k0 + 1:k1 + 1] = block[:, recorder.sig_idx]
    ks = np.arange(k0, k1)
    if recorder.has_in:
        sel = ks % d == 0
        recorder.rec_in[ks[sel] // d] = block[sel][:, recorder.in_idx]
    if recorder.has_out:
        sel = (ks + 1) % d == 0
        recorder.rec_out[(ks[sel] + 1) // d] = block[sel][:, recorder.out_idx]


_C_LOOP = r"""
#include <stddef.h>
#include <string.h>

typedef int (*values_fn)(void *, const unsigned *, size_t, double *);
typedef int (*step_fn)(void *, double, double, int);

typedef struct {
    void *handle;
    step_fn do_step;
    values_fn set_real;
    values_fn get_real;
    const unsigned *in_vr;
    size_t n_in;
    double *in_values;
    const long *in_src;
    const unsigned *out_vr;
    size_t n_every;
    size_t n_all;
    double *out_values;
} component;

/* Gauss-Seidel steps k0 .. k1-1 over the master's value store, as Master._step_gauss_seidel does;
   after step k the store is copied to rows[k - k0]. Returns k1 when done, else the failing step k
   with *where = 3 * component + (0 fmi2SetReal, 1 fmi2DoStep, 2 fmi2GetReal) and *status. */
long gauss_seidel(component *c, int n, double *store, size_t n_store, double start, double h,
                  long k0, long k1, long d, double *rows, int *where, int *status)
{
    for (long k = k0; k < k1; k++) {
        double t = start + k * h;
        int row = (k + 1) % d == 0;
        for (int i = 0; i < n; i++) {
            component *x = &c[i];
            int s;
            if (x->n_in) {
                for (size_t j = 0; j < x->n_in; j++)
                    x->in_values[j] = store[x->in_src[j]];
                s = x->set_real(x->handle, x->in_vr, x->n_in, x->in_values);
                if (s > 1) { *where = 3 * i; *status = s; return k; }
            }
            s = x->do_step(x->handle, t, h, 1);
            if (s > 1) { *where = 3 * i + 1; *status = s; return k; }
            size_t m = row ? x->n_all : x->n_every;
            if (m) {
                s = x->get_real(x->handle, x->out_vr, m, x->out_values);
                if (s > 1) { *where = 3 * i + 2; *status = s; return k; }
            }
        }
        memcpy(rows + (size_t)(k - k0) * n_store, store, n_store * sizeof(double));
    }
    return k1;
}
"""


class _Component(ctypes.Structure):
    _fields_ = [("handle", ctypes.c_void_p), ("do_step", ctypes.c_void_p), ("set_real", ctypes.c_void_p),
                ("get_real", ctypes.c_void_p), ("in_vr", ctypes.c_void_p), ("n_in", ctypes.c_size_t),
                ("in_values", ctypes.c_void_p), ("in_src", ctypes.c_void_p), ("out_vr", ctypes.c_void_p),
                ("n_every", ctypes.c_size_t), ("n_all", ctypes.c_size_t), ("out_values", ctypes.c_void_p)]


_C_LIBRARY = {}


def c_loop_library(pydll):
    """The compiled :data:`_C_LOOP` (``gcc``), loaded as CDLL or PyDLL; None without gcc."""
    if pydll in _C_LIBRARY:
        return _C_LIBRARY[pydll]
    folder = tempfile.mkdtemp(prefix="speed-cloop-")
    source, library = os.path.join(folder, "loop.c"), os.path.join(folder, "libloop.so")
    with open(source, "w") as f:
        f.write(_C_LOOP)
    try:
        subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-o", library, source], check=True, capture_output=True)
    except (OSError, subprocess.CalledProcessError):
        _C_LIBRARY[pydll] = None
        return None
    lib = (ctypes.PyDLL if pydll else ctypes.CDLL)(library)
    function = lib.gauss_seidel
    function.argtypes = (ctypes.POINTER(_Component), ctypes.c_int, ctypes.c_void_p, ctypes.c_size_t,
                         ctypes.c_double, ctypes.c_double, ctypes.c_long, ctypes.c_long, ctypes.c_long,
                         ctypes.c_void_p, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int))
    function.restype = ctypes.c_long
    _C_LIBRARY[pydll] = function
    return function


def c_loop(system, dirs, n, pydll=True, chunk=500):
    """Prototype: the Gauss-Seidel loop in C (:data:`_C_LOOP`), one ctypes call per ``chunk`` steps.

    Same plan, store and recording as the master (snapshot rows extracted per
    chunk as in :func:`prototype_loop`); no delayed connections (the paper has
    none). Returns as :func:`prototype_loop`, or None without gcc.
    """
    function = c_loop_library(pydll)
    if function is None:
        return None
    h, start, d = system.experiment.step, system.experiment.start, system.scenario.decimation
    with instantiated(system, dirs) as (master, instances, plan):
        recorder = _Recorder(master, n, d)
        recorder.initial()
        components = (_Component * len(plan))()
        keep = []
        for entry, (index, handle, do_step, set_real, get_real, in_refs, in_view, in_values, n_in, gather,
                    delayed, out_refs, out_values, n_every, n_all), name in zip(components, plan, master.order):
            if delayed:
                raise ValueError("the C loop prototype has no delay lines")
            dll = instances[name].dll
            sources = np.array([master.position[(c.source.component, c.source.variable)]
                                for c in master.inputs[name]] or [0], dtype=np.int64)
            keep.append(sources)
            entry.handle, entry.n_in, entry.n_every, entry.n_all = handle, n_in, n_every, n_all
            entry.do_step, entry.set_real, entry.get_real = (ctypes.cast(dll[f], ctypes.c_void_p).value for f in
                                                             ("fmi2DoStep", "fmi2SetReal", "fmi2GetReal"))
            entry.in_vr, entry.in_values, entry.in_src = in_refs, in_values or None, sources.ctypes.data
            entry.out_vr, entry.out_values = out_refs, out_values
        store_np = master.store_np
        rows = np.empty((chunk, len(store_np)))
        where, status = ctypes.c_int(0), ctypes.c_int(0)
        clock = Clock()
        stamps = []
        for k0 in range(0, n, chunk):
            stamps.append(time.process_time())
            k1 = min(k0 + chunk, n)
            done = function(components, len(plan), ctypes.addressof(master.store), len(store_np), start, h,
                            k0, k1, d, rows.ctypes.data, ctypes.byref(where), ctypes.byref(status))
            if done != k1:
                raise RuntimeError(f"component {where.value // 3} returned {status.value} at step {done}")
            _extract_rows(recorder, rows, k0, k1)
        stamps.append(time.process_time())
        wall, cpu = clock.stop()
        columns, data, signals = recorder.results(system.experiment, n)
    return {"cpu_per_step": cpu / n, "wall_per_step": wall / n, "stamps": stamps, "position": signals["position"],
            "data": data}


@contextmanager
def fast_slave_accessors():
    """Patch ``CoreSlave.get_real`` / ``set_real`` (the class the FMU instances use) with a cached path.

    Per tuple of value references: ``get_real`` keeps one
    ``operator.attrgetter`` of the core attributes, ``set_real`` the
    attribute names and writes them with one ``dict.update`` on the core's
    ``__dict__``; anything else (parameters, unknown references) takes the
    original methods. Restored on exit.
    """
    module = sys.modules.get("core_slave")
    if module is None:
        raise RuntimeError("no FMU slave module is loaded yet")
    cls = module.CoreSlave
    original_get, original_set = cls.get_real, cls.set_real

    def core_attribute(accessor, core, function):
        """The core attribute ``accessor`` (``partial(getattr|setattr, core, name)``) reaches, else None."""
        plain = (isinstance(accessor, functools.partial) and accessor.func is function
                 and len(accessor.args) == 2 and accessor.args[0] is core)
        if not plain or isinstance(getattr(type(core), accessor.args[1], None), property):
            return None
        return accessor.args[1]

    def get_real(self, vrs):
        key = tuple(vrs)
        try:
            getter, many = self.__dict__["_bench_get"][key]
        except KeyError:
            cache = self.__dict__.setdefault("_bench_get", {})
            getters = self._getters["Real"]
            names = [core_attribute(getters.get(vr), self.core, getattr) for vr in key]
            if not key or None in names:
                return original_get(self, vrs)
            getter, many = cache[key] = (operator.attrgetter(*names), len(names) > 1)
        return list(getter(self.core)) if many else [getter(self.core)]

    def set_real(self, vrs, values):
        key = tuple(vrs)
        try:
            names = self.__dict__["_bench_set"][key]
        except KeyError:
            cache = self.__dict__.setdefault("_bench_set", {})
            setters = self._setters["Real"]
            names = [core_attribute(setters.get(vr), self.core, setattr) for vr in key]
            if None in names:
                return original_set(self, vrs, values)
            names = cache[key] = tuple(names)
        self.core.__dict__.update(zip(names, values))

    cls.get_real, cls.set_real = get_real, set_real
    try:
        yield
    finally:
        cls.get_real, cls.set_real = original_get, original_set


def slave_call_costs(system, n=100000, repeat=3):
    """CPU ns per call of a slave's Python ``get_real`` / ``set_real`` (controller), original and fast path.

    Best of ``repeat`` interleaved rounds; the argument lists are fresh for
    every call, as pythonfmu's C++ layer passes them.
    """
    slaves = make_slaves(system, RUN)
    c = slaves["controller"]
    c_in = [_vr(system, r) for r in ("controller.q_ref", "controller.qd_ref", "controller.qdd_ref",
                                     "controller.q", "controller.qd")]
    c_out = [_vr(system, "controller.tau")]
    values = [0.0, 0.0, 0.0, 0.0, 0.0]

    def measure():
        gc.collect()
        t0 = time.process_time()
        for _ in range(n):
            c.get_real(list(c_out))
        t1 = time.process_time()
        for _ in range(n):
            c.set_real(list(c_in), list(values))
        t2 = time.process_time()
        return {"get_real (1 value)": 1e9 * (t1 - t0) / n, "set_real (5 values)": 1e9 * (t2 - t1) / n}
    rounds = {"original": [], "fast": []}
    for _ in range(repeat):
        rounds["original"].append(measure())
        with fast_slave_accessors():
            rounds["fast"].append(measure())
    best = lambda runs: {key: min(r[key] for r in runs) for key in runs[0]}
    return best(rounds["original"]), best(rounds["fast"])


# -- the CLI check ---------------------------------------------------------------------------------

def cli_run(stop):
    """``servo-cosim run paper`` (no plots) in a subprocess: wall time and the jobs line it prints."""
    with tempfile.TemporaryDirectory(prefix="speed-cli-") as out:
        command = [sys.executable, "-m", "scenarios.cli", "run", "paper", "--no-plots", "--out", out]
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
        for key, value in runs[0]["c"][name].items():
            c.setdefault(key, value)
        out["c"][name] = c
    return out


def chunk_estimate(stamp_lists):
    """CPU seconds per step from repeated runs: per chunk of :data:`CHUNK` steps, best and median.

    ``stamp_lists`` holds, for each repetition, the CPU stamps taken at the
    chunk boundaries (from the end of the first chunk on). Bursts of load on
    a shared machine hit some chunks of some repetitions; the sum over the
    chunks of the minimum across repetitions is the cost without them.

    Returns
    -------
    (float, float)
        Best and median estimates [s per step].
    """
    times = np.array([np.diff(stamps) for stamps in stamp_lists])
    steps = times.shape[1] * CHUNK
    return float(times.min(axis=0).sum() / steps), float(np.median(times, axis=0).sum() / steps)


def profile(system, dirs, repeat):
    """The layered profile of (a) on one cut (see the module docstring); CPU seconds per step.

    Each layer is run ``repeat`` times, interleaved with the others; its cost
    is :func:`chunk_estimate` over the chunks after the first (the master's
    first chunk includes its set-up).
    """
    h, n = system.experiment.step, system.experiment.n_steps
    stamps = {k: [] for k in ("cores", "slaves", "fmi_calls", "master_loop")}
    init = []
    checks = {}
    for _ in range(repeat):
        cores = make_cores(system, RUN)
        gc.collect()
        got = []
        q_b = step_cores(cores, n, h, got)[0]
        stamps["cores"].append(got[1:])
        slaves = make_slaves(system, RUN)
        gc.collect()
        got = []
        q_s = step_slaves(system, slaves, n, h, got)
        stamps["slaves"].append(got[1:])
        with instantiated(system, dirs) as (master, instances, plan):
            calls = FmiCalls(system, plan)
            gc.collect()
            got = []
            q_f = calls.run(n, h, got)
            stamps["fmi_calls"].append(got[1:])
        a = run_master(system, dirs)
        stamps["master_loop"].append(a["cpu_stamps"])
        init.append(a["cpu"] - (a["cpu_stamps"][-1] - a["cpu_stamps"][0]) * n / (n - CHUNK))
        checks = {"q_end_cores": float(q_b[-1]), "q_end_slaves": float(q_s), "q_end_fmi_calls": float(q_f),
                  "q_end_master": float(a["result"].signals["position"][-1])}
    best, medians = {}, {}
    for key, lists in stamps.items():
        best[key], medians[key] = chunk_estimate(lists)
    best["master_run"] = best["master_loop"] + min(init) / n
    medians["master_run"] = medians["master_loop"] + median(init) / n
    cores = make_cores(system, RUN)
    core_split = step_cores_timed(cores, n, h)
    with instantiated(system, dirs) as (master, instances, plan):
        call_split = FmiCalls(system, plan).run_timed(n, h)
    timer = timer_cost_ns()
    return {"layers_cpu_per_step": best, "layers_median_cpu_per_step": medians, "repetitions": repeat,
            "setup_and_free_cpu_s": init, "core_split_ns": core_split, "call_split_ns": call_split,
            "timer_ns": timer, "ctypes_floor_ns": ctypes_floor(), "checks": checks, "load": load_average()}


def prototypes(system, dirs, repeat):
    """CPU per step of the master loop replayed with each proposed change (:func:`chunk_estimate`)."""
    n = system.experiment.n_steps
    variants = [
        ("replica of the current loop", {}),
        ("FMI functions without argtypes, prebuilt ctypes arguments", {"objects": True}),
        ("+ PyDLL handles (GIL kept across the call)", {"objects": True, "pydll": True}),
        ("snapshot recording (one row copy per step)", {"snapshot": True}),
        ("all three master changes", {"objects": True, "pydll": True, "snapshot": True}),
        ("all three + slave fast get/set path", {"objects": True, "pydll": True, "snapshot": True,
                                                 "fast_slave": True}),
        ("stepping loop in C (gcc), one call per 500 steps, CDLL", {"c_loop": True, "pydll": False}),
        ("stepping loop in C (gcc), one call per 500 steps, PyDLL", {"c_loop": True, "pydll": True}),
    ]
    reference = run_master(system, dirs)["result"]
    stamps = {name: [] for name, _ in variants}
    stamps["the master itself (Master.run)"] = []
    same = {}
    for i in range(repeat):
        order = variants if i % 2 == 0 else variants[::-1]
        for name, options in order:
            options = dict(options)
            fast = options.pop("fast_slave", False)
            loop = c_loop if options.pop("c_loop", False) else prototype_loop
            if fast:
                with fast_slave_accessors():
                    out = loop(system, dirs, n, **options)
            else:
                out = loop(system, dirs, n, **options)
            if out is None:  # no gcc
                continue
            stamps[name].append(out["stamps"][1:])
            same[name] = bool(np.array_equal(out["position"], reference.signals["position"])
                              and np.array_equal(out["data"], reference.data, equal_nan=True))
        stamps["the master itself (Master.run)"].append(run_master(system, dirs)["cpu_stamps"])
    same["the master itself (Master.run)"] = True
    best, medians = {}, {}
    for name, lists in stamps.items():
        if lists:
            best[name], medians[name] = chunk_estimate(lists)
    return {"cpu_per_step": best, "median_cpu_per_step": medians, "repetitions": repeat, "same_results": same,
            "load": load_average()}


# -- printing ----------------------------------------------------------------------------------

def print_cut(title, cut):
    """The a / b / c table of one cut, ratios and the agreement of the trajectories."""
    print(f"\n{title}: {cut['simulated_s']:g} s simulated at 1 ms, run '{RUN}'")
    header = f"{'':47s} {'wall [s]':>9s} {'cpu [s]':>8s} {'x real time':>12s} {'runs':>5s}"
    print(header)
    print("-" * len(header))
    rows = [("(a) FMUs through the servo-cosim master", cut["a"]), ("(b) the cores stepped directly", cut["b"])]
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


def print_profile(p, label):
    """The layered profile table (best and median of the repetitions) and the per-call table."""
    runs = p["repetitions"]
    columns = {"best": {k: 1e6 * v for k, v in p["layers_cpu_per_step"].items()},
               "median": {k: 1e6 * v for k, v in p["layers_median_cpu_per_step"].items()}}
    print(f"\nWhere the time of (a) goes ({label}, CPU us per 1 ms step; {runs} interleaved repetitions, "
          f"best and median per {CHUNK}-step chunk)")
    header = f"{'layer':72s} {'best':>6s} {'share':>6s} {'median':>7s}"
    print(header)
    print("-" * len(header))
    split, timer = p["core_split_ns"], p["timer_ns"]
    net = {k: max(split[k] - timer, 0.0) for k in ("plant", "controller", "reference")}
    glue = max(split["total"] - sum(net.values()) - 4 * timer, 0.0)

    def row(name, key_or_fn, indent=2):
        values = [key_or_fn(L) if callable(key_or_fn) else L[key_or_fn] for L in columns.values()]
        total = columns["best"]["master_run"]
        print(f"{' ' * indent}{name:{72 - indent}s} {values[0]:6.1f} {100 * values[0] / total:5.0f}% {values[1]:7.1f}")
    # (b) split by the shares of its timed pass (one timer read per core step charged to it)
    for name in ("plant", "controller", "reference"):
        row(f"{name} core: step()", lambda L, name=name: L["cores"] * net[name] / (sum(net.values()) + glue))
    row("(b) glue: copying the inputs, recording 3 signals, the loop",
        lambda L: L["cores"] * glue / (sum(net.values()) + glue))
    row("= (b) cores stepped directly", "cores", 0)
    row("slave wrappers: CoreSlave set_real / do_step / get_real (Python)", lambda L: L["slaves"] - L["cores"])
    row("FMI call overhead: pythonfmu's C++ layer + ctypes (8 calls)", lambda L: L["fmi_calls"] - L["slaves"])
    floor = p.get("ctypes_floor_ns")
    if floor:
        row("of which ctypes alone (8 calls of a no-op C function, same declarations)",
            lambda L: 1e-3 * floor["per_step"], 4)
        row("  (the same 8 no-op calls without argtypes, prebuilt ctypes arguments)",
            lambda L: 1e-3 * floor["per_step, no argtypes"], 4)
    row("= the 8 FMI calls only (no copies, checks or recording)", "fmi_calls", 0)
    row("master bookkeeping: gather, status checks, recording, loop", lambda L: L["master_loop"] - L["fmi_calls"])
    row("= (a) master loop", "master_loop", 0)
    row("instantiate, initialize, free (once per run; spread over the cut)",
        lambda L: L["master_run"] - L["master_loop"])
    row("= (a) Master.run", "master_run", 0)
    print("(each layer is a closed-loop run of its own; the rows between two '=' lines are differences of them)")
    calls = p["call_split_ns"]
    total_calls = sum(calls.values())
    print(f"\nThe 8 FMI calls of one step (timed pass, wall ns per call, one {timer:.0f} ns timer read included)")
    header = f"{'call':40s} {'ns':>8s} {'share':>6s}"
    print(header)
    print("-" * len(header))
    for name, value in calls.items():
        print(f"{name:40s} {value:8.0f} {100 * value / total_calls:5.0f}%")
    print(f"{'sum':40s} {total_calls:8.0f}")
    print("the cores' step() in a timed pass of (b), wall ns: "
          + ", ".join(f"{k} {split[k]:.0f}" for k in ("controller", "plant", "reference")))


def print_prototypes(proto, slave_costs):
    """The prototypes table (best and median of the interleaved repetitions)."""
    master = "the master itself (Master.run)"
    base, base_median = proto["cpu_per_step"][master], proto["median_cpu_per_step"][master]
    print(f"\nPrototypes of the changes (the master's stepping loop and recording on the 10 s cut, CPU us per "
          f"step, {proto['repetitions']} interleaved repetitions, best and median per {CHUNK}-step chunk; "
          f"gains against the master itself)")
    header = f"{'variant':60s} {'best':>6s} {'gain':>6s} {'median':>7s} {'gain':>6s} {'same':>5s}"
    print(header)
    print("-" * len(header))
    names = [master] + [name for name in proto["cpu_per_step"] if name != master]
    for name in names:
        value, med = proto["cpu_per_step"][name], proto["median_cpu_per_step"][name]
        print(f"{name:60s} {1e6 * value:6.1f} {100 * (base - value) / base:5.1f}% {1e6 * med:7.1f} "
              f"{100 * (base_median - med) / base_median:5.1f}% {'yes' if proto['same_results'][name] else 'NO':>5s}")
    print("same: the recorded position signal and the decimated CSV rows equal the master's, bit for bit")
    original, fast = slave_costs
    print("slave accessors alone (Python, ns per call, original -> fast path): " + ", ".join(
        f"{k} {original[k]:.0f} -> {fast[k]:.0f}" for k in original))


def print_targets(targets):
    print("\nTargets (issue 7; a 2-core machine)")
    header = f"{'target':68s} {'measured':>18s} {'met':>4s}"
    print(header)
    print("-" * len(header))
    for name, measured, met in targets:
        print(f"{name:68s} {measured:>18s} {('yes' if met else 'NO') if met is not None else '-':>4s}")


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
        full["c"][name] = row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="the 10 s cut only (about 1 minute)")
    mode.add_argument("--full", action="store_true",
                      help="also (c) on the full 100 s and servo-cosim run paper in full (long)")
    parser.add_argument("--repeat", type=int, default=3, help="repetitions of the 10 s cut (best of; default 3)")
    parser.add_argument("--out", default=os.path.join(RESULTS, "speed.json"), help="JSON output file")
    args = parser.parse_args(argv)
    started = Clock()
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    info = {"python": platform.python_version(), "machine": platform.machine(), "cpus": cpus,
            "load_at_start": load_average(), "mode": "quick" if args.quick else ("full" if args.full else "default"),
            "command": "python benchmarks/speed.py" + (" --quick" if args.quick else " --full" if args.full else ""),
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
        print("prototypes ...", flush=True)
        out["prototypes"] = prototypes(cut_system, unpacked.dirs, repeat_profile)
        out["slave_call_ns"] = slave_call_costs(cut_system)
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
    print_profile(out["profile"], "10 s cut")
    print_prototypes(out["prototypes"], out["slave_call_ns"])
    cli = out["cli"]
    print(f"\n{cli['command']}: {cli['wall']:.1f} s wall, exit status {cli['returncode']}, "
          f"{cli['cpus']} CPUs; it printed: \"{cli['jobs_line'].strip()}\"")
    if cli["run_wall_times"]:
        print("  each run (wall / cpu s): " + ", ".join(
            f"{k} {v:.1f}/{cli['run_cpu_times'][k]:.1f}" for k, v in cli["run_wall_times"].items()))

    cut = out["cut"]
    full_a = out["full"]["a"] if "full" in out else {"wall": 10.0 * cut["a"]["wall"], "cpu": 10.0 * cut["a"]["cpu"]}
    ratios = out.get("full", cut)
    targets = [
        ("(a) full 100 s run in <= 8 s wall" + ("" if "full" in out else " [10 s cut x 10]"),
         f"{full_a['wall']:.1f} s ({FULL / full_a['wall']:.1f}x rt)", full_a["wall"] <= 8.0),
        ("(a) full 100 s run in <= 8 s, cpu time", f"{full_a['cpu']:.1f} s", full_a["cpu"] <= 8.0),
        ("(a) <= 2 (b): a/b wall", f"{ratios['a_over_b']['wall']:.2f}", ratios["a_over_b"]["wall"] <= 2.0),
        ("(a) <= 2 (b): a/b cpu", f"{ratios['a_over_b']['cpu']:.2f}", ratios["a_over_b"]["cpu"] <= 2.0),
    ]
    for name in SCIPY_VARIANTS:
        if name in cut["c"]:
            value = cut["c"][name]["c_over_a"]["wall"]
            targets.append((f"(c) >= 50 (a): c/a wall, 10 s cut, {name}", f"{value:.1f}", value >= 50.0))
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
