"""``servo-cosim identify``: the paper's identification experiments on a plant FMU (method.md section 5).

The paper (section 2, steps 1-3) identifies its local friction models on the
joint with three classic experiments. This module runs them as
co-simulations of a plant FMU (ours, ``dist/FrictionJoint.fmu``, or any FMU
with a torque input and a position output) with the project's
``ReferenceTrajectory`` and ``FuzzyFrictionController`` FMUs, and reads only
what a test rig measures: the encoder position (``q_measured``) and the
commanded torque; the bristle state is never read.

Experiments
-----------
1. **Presliding (Dahl curve, paper Fig. 1).** The reference FMU's torque
   triangle (profile 4) drives the plant's torque input directly, staying
   below break-away (``presliding_fraction`` of the break-away level measured
   by experiment 2, 0.8 by default, each direction in its own run from rest).
   The virgin loading curve (from rest, ``z = 0``, up to the triangle's peak)
   is fitted, on every sample, with the Dahl presliding curve

       q(tau) = q_off - (F_b / sigma0) ln(1 - tau / F_b)      (tau >= 0; mirrored for tau < 0)

   which is what a bristle model with ``z' = v - sigma0 |v| z / F_b`` gives
   quasi-statically: its slope at the origin is ``1 / sigma0`` and it bends
   as ``tau`` approaches the break-away level ``F_b``. Fitting the bend rather
   than a straight line on the first few samples is what makes the estimate
   survive encoder quantization: the virgin curve spans only 15-25 counts of
   a 20-bit encoder, but thousands of samples. The positive run continues
   for a full hysteresis loop (the figure); only the virgin part is fitted
   (LuGre's reversal branches start steeper than ``sigma0``).
2. **Slow motion (Stribeck curve, paper Fig. 2).** A PD position loop (the
   controller FMU in mode 1) follows constant-velocity segments of the
   reference FMU (profile 3) over a velocity grid, each direction from rest
   in its own runs. In steady sliding ``J q'' = 0`` and the commanded torque
   equals the friction; the level at each velocity is the mean torque over
   the last ``window_fraction`` of the segment, the velocity the encoder's
   mean slope over the same window. A segment is *steady* when that
   velocity is within ``velocity_tolerance`` (3 %) of the command, the torque
   ripple (standard deviation / mean) is below ``ripple_limit`` (0.25: the
   encoder's quantization noise through the loop's P term stays below 0.05
   with a 20-bit encoder, while stick-slip gives 0.3 and more) and the two
   halves of the window agree within ``drift_limit`` (3 %); levels from
   unsteady segments are reported and left out of the fits.
3. **Viscous regime.** ``d0`` is the slope of the level against ``|v|`` at
   ``|v| >= viscous_from`` (a straight-line fit, one intercept per side, one
   common slope).

Gains of the identification loop: the paper speaks of a "low-gain" PD loop;
with the controller's tracking gains (K = 0.1 N.m.s/rad, lambda = 25 1/s)
the joint does not slide steadily at all on the default plant: at 1e-3 rad/s
it takes ``Fs / (K lambda v) = 24 s`` of tracking error to build the
break-away torque, and between 0.01 and 0.03 rad/s the negative Stribeck
slope (up to 2.6 N.m.s/rad) beats the loop's damping ``K``, so the joint
stick-slips and the mean torque is not the friction level. The defaults
here are ``K = 3`` N.m.s/rad (above the steepest negative slope) and
``lambda = 50`` 1/s, at a 0.5 ms step (``K h / J = 1.5 < 2``, the sampled
derivative limit). The position stiffness ``K lambda = 150`` N.m/rad is still
low against the bristle stiffness ``sigma0 ~ 1000`` N.m/rad. The loop uses
the plant's velocity output when it has one (``qd``: a tachometer or the
drive's velocity estimate); with the encoder alone (``velocity_source = 2``,
filtered differentiation) the derivative lag makes this loop stick-slip in
the Stribeck region.

Derived quantities
------------------
* ``sigma0`` from experiment 1; ``d0`` from experiment 3.
* The Stribeck level ``g(v) = F(v) - d0 |v|`` at every measured velocity,
  and at the rule velocities by interpolation in ``log |v|`` on each side;
  ``alpha_i = -sigma0 |v_i| / g(v_i)`` (:func:`controller.fuzzy.alphas_from_levels`;
  the project reads the paper's levels as Stribeck levels without the
  viscous part, so this is method.md's ``-sigma0 |v_i| / (F_i - d0 |v_i|)``).
* A Stribeck curve ``g(v) = Fc + (Fs - Fc) exp(-|v / vs|^delta)`` per side
  (common ``vs`` and ``delta``, the controller's parameter set) by least
  squares on the relative error, for controller modes 4 and 5, with
  ``sigma2 = d0``. ``sigma1`` cannot be identified from these experiments:
  the file gets ``sigma1 = sqrt(sigma0 J)``, a presliding damping ratio of 0.5
  with the known inertia ``J``.

Output
------
``<out>/identified.toml`` (see :func:`write_parameter_file`; read it with
:func:`load_parameter_file`), ``<out>/presliding.png`` (Fig. 1) and
``<out>/stribeck.png`` (Fig. 2).
"""
import argparse
from dataclasses import dataclass, field
import datetime
import math
from pathlib import Path
import sys
import tomllib

import numpy as np

from controller.fuzzy import PAPER_RULE_VELOCITY, alphas_from_levels
from controller.parameters import MAX_RULES, ControllerParameters
from controller.trajectory import MAX_SEGMENTS

from controller.parameter_file import CONTROLLER_TABLE, load_parameter_file

from scenarios.output.results import atomic_write, check_output_folder, save_figure
from scenarios.engine.fmus import Unpacked, load_system, locate, read_fmu
from scenarios.engine.master import Master
from scenarios.spec.errors import ScenarioError
from scenarios.spec.scenario import Component, Connection, Experiment, Run, Scenario, VariableRef

__all__ = [
    "DEFAULT_SLOW_VELOCITIES",
    "DEFAULT_FAST_VELOCITIES",
    "ENCODER_20_BIT",
    "Settings",
    "Rig",
    "SegmentLevel",
    "PreslidingFit",
    "StribeckFit",
    "Identification",
    "IdentificationError",
    "run_presliding",
    "run_stribeck",
    "fit_presliding",
    "fit_viscous",
    "fit_stribeck",
    "levels_at",
    "identify",
    "controller_values",
    "write_parameter_file",
    "plot_presliding",
    "plot_stribeck",
    "add_arguments",
    "run",
]

#: Velocity magnitudes [rad/s] of the slow segments (long segments: the joint
#: must build up the break-away torque through the loop's tracking error).
DEFAULT_SLOW_VELOCITIES = (0.001, 0.002, 0.003, 0.005, 0.007, 0.01, 0.014, 0.02, 0.03)
#: Velocity magnitudes [rad/s] of the fast segments.
DEFAULT_FAST_VELOCITIES = (0.05, 0.07, 0.1, 0.2, 0.5, 1.0)

#: Resolution of a 20-bit encoder on the joint [rad] (2 pi / 2^20, about 6.0e-6 rad).
ENCODER_20_BIT = 2.0 * math.pi / 2 ** 20

#: Key of the controller table in a parameter file.


@dataclass
class Settings:
    """How the identification experiments are run and evaluated.

    Attributes
    ----------
    slow_velocities, fast_velocities : tuple of float
        Velocity magnitudes [rad/s] of the constant-velocity segments, run in
        both directions; each set is one run per direction (at most 16
        segments each), in the order given.
    slow_segment_duration, fast_segment_duration : float
        Segment length [s] of the slow and of the fast runs.
    transition_time : float
        Smooth velocity transition at the start of each segment [s].
    window_fraction : float
        Last fraction of each segment averaged for the level [1].
    stribeck_step : float
        Communication step of the constant-velocity runs [s].
    pd_gain, pd_lambda : float
        ``K`` [N.m.s/rad] and ``lambda`` [1/s] of the identification PD loop.
    velocity_tolerance, ripple_limit, drift_limit : float
        Steadiness tests of a segment [1] (see the module documentation).
    viscous_from : float
        Smallest ``|v|`` [rad/s] used for the viscous slope ``d0``.
    presliding_fraction : float
        Peak of the torque triangle as a fraction of the break-away level
        (the level at the slowest measured velocity of that side) [1].
    presliding_period : float
        Period of the torque triangle [s]; the virgin curve lasts a quarter.
    presliding_step : float
        Communication step of the presliding runs [s].
    inertia : float
        Joint inertia ``J`` [kg.m2], known (nameplate / CAD), not identified;
        it goes into the parameter file and sets ``sigma1``.
    rule_velocity : tuple of float
        Rule velocities ``v_i`` [rad/s] of the fuzzy model (paper's by default).
    """

    slow_velocities: tuple = DEFAULT_SLOW_VELOCITIES
    fast_velocities: tuple = DEFAULT_FAST_VELOCITIES
    slow_segment_duration: float = 2.5
    fast_segment_duration: float = 1.0
    transition_time: float = 0.2
    window_fraction: float = 0.5
    stribeck_step: float = 5e-4
    pd_gain: float = 3.0
    pd_lambda: float = 50.0
    velocity_tolerance: float = 0.03
    ripple_limit: float = 0.25
    drift_limit: float = 0.03
    viscous_from: float = 0.2
    presliding_fraction: float = 0.8
    presliding_period: float = 20.0
    presliding_step: float = 1e-3
    inertia: float = 0.001
    rule_velocity: tuple = PAPER_RULE_VELOCITY

    def check(self):
        """Raise ValueError naming the first setting out of range."""
        def bad(name, rule):
            raise ValueError(f"identification setting {name} = {getattr(self, name)!r} is invalid: {rule}")

        for name in ("slow_velocities", "fast_velocities"):
            values = getattr(self, name)
            if len(values) > MAX_SEGMENTS:
                bad(name, f"at most {MAX_SEGMENTS} velocities per run (the reference FMU's segment_velocity)")
            if any(not (v > 0.0 and math.isfinite(v)) for v in values):
                bad(name, "velocity magnitudes must be finite and > 0 rad/s")
        if not self.slow_velocities and not self.fast_velocities:
            bad("slow_velocities", "at least one velocity is needed")
        for name in ("slow_segment_duration", "fast_segment_duration", "stribeck_step", "pd_gain",
                     "pd_lambda", "presliding_period", "presliding_step", "inertia", "viscous_from"):
            if not getattr(self, name) > 0.0:
                bad(name, "must be > 0")
        if not 0.0 < self.window_fraction < 1.0:
            bad("window_fraction", "must be in (0, 1)")
        if not 0.0 < self.presliding_fraction < 1.0:
            bad("presliding_fraction", "must be in (0, 1): the triangle must stay below break-away")
        for name in ("slow_segment_duration", "fast_segment_duration"):
            if not self.transition_time < (1.0 - self.window_fraction) * getattr(self, name):
                bad("transition_time", f"the transition must end before the averaging window of {name}")
        v = list(self.rule_velocity)
        if not 2 <= len(v) <= MAX_RULES or any(b <= a for a, b in zip(v, v[1:])):
            bad("rule_velocity", f"2..{MAX_RULES} strictly increasing velocities")


# -- the rig: co-simulations on the plant FMU ---------------------------------------------------

class Rig:
    """The plant FMU on a virtual test bench: runs the identification co-simulations.

    Parameters
    ----------
    plant : str or pathlib.Path
        ``"FrictionJoint"`` (the servo-cosim joint, ``dist/``, built when
        stale) or the path of a co-simulation FMU.
    plant_parameters : dict, optional
        Plant parameter values ``{FMI name: value}`` (e.g. ``encoder_resolution``).
    torque_input : str
        The plant's motor torque input [N.m].
    position_output : str
        The plant's measured position output [rad] (the encoder).
    velocity_output : str or None
        The plant's velocity output [rad/s] used by the identification loop,
        or None to differentiate the position in the controller
        (``velocity_source = 2``). Ignored when the FMU has no such output.
    fmu_dir : str or pathlib.Path, optional
        Folder of the servo-cosim FMUs (default ``dist/``).
    """

    def __init__(self, plant="FrictionJoint", plant_parameters=None, torque_input="tau",
                 position_output="q_measured", velocity_output="qd", fmu_dir=None):
        plant = str(plant)
        if plant.endswith(".fmu"):
            plant = str(Path(plant).resolve())
        self.plant = plant
        self.plant_parameters = dict(plant_parameters or {})
        self.torque_input = torque_input
        self.position_output = position_output
        self.velocity_output = velocity_output
        self.fmu_dir = fmu_dir
        self._unpacked = []
        self._dirs = {}
        self.plant_fmu_path = None
        self.plant_variables = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        """Remove the extracted FMUs."""
        for unpacked in self._unpacked:
            unpacked.close()
        self._unpacked, self._dirs = [], {}

    def simulate(self, components, connections, record, stop, step):
        """Run one co-simulation and return the recorded signals at every step.

        Parameters
        ----------
        components : list of tuple
            ``(name, fmu, parameters)`` in Gauss-Seidel order; the plant is
            ``("plant", None, extra)``: this rig's FMU and parameters updated
            with ``extra``.
        connections : list of tuple
            ``("component.output", "component.input")``.
        record : list of str
            ``"component.variable"`` names to return.
        stop, step : float
            Stop time and communication step [s] (start 0).

        Returns
        -------
        dict
            ``"time"`` and each recorded name -> numpy array.

        Raises
        ------
        scenarios.spec.errors.ScenarioError
            The FMU lacks a variable, a value has the wrong type, or the FMU
            rejected its set-up (before the first step).
        RuntimeError
            The co-simulation failed while stepping (the message names the FMU and time).
        """
        def ref(text):
            component, _, variable = text.partition(".")
            return VariableRef(component, variable)

        table = {}
        for name, fmu, parameters in components:
            if name == "plant":
                fmu, parameters = self.plant, {**self.plant_parameters, **parameters}
            table[name] = Component(name, fmu, dict(parameters))
        scenario = Scenario(
            name="identify", path=Path.cwd() / "identify.toml", description="identification experiment",
            experiment=Experiment(0.0, stop, step), components=table,
            connections=[Connection(ref(a), ref(b), 0, f"connections[{i + 1}]")
                         for i, (a, b) in enumerate(connections)],
            record=[ref(name) for name in record], decimation=1, metrics=None,
            runs=[Run("experiment")], principal_run="experiment")
        system = load_system(scenario, fmu_dir=self.fmu_dir)
        paths = [component.fmu_path for component in system.components.values()]
        if any(path not in self._dirs for path in paths):
            unpacked = Unpacked(system)
            self._unpacked.append(unpacked)
            for path, folder in unpacked.dirs.items():
                self._dirs.setdefault(path, folder)
        result = Master(system, "experiment", self._dirs).run()
        if result.status != "ok" and result.phase == "setup":  # e.g. a --plant-param value the FMU refuses
            raise ScenarioError(None, None, f"the identification co-simulation could not start: {result.message}")
        if result.status != "ok":
            raise RuntimeError(f"identification co-simulation failed: {result.message}")
        return {name: result.data[:, i] for i, name in enumerate(result.columns)}

    def describe_plant(self):
        """Read the plant FMU's variables (names -> causality); sets ``plant_fmu_path``."""
        if self.plant_variables is None:
            scenario = Scenario("identify", Path.cwd() / "identify.toml", "", Experiment(0.0, 1.0, 1.0),
                                {"plant": Component("plant", self.plant, {})}, [], [], 1, None,
                                [Run("experiment")], "experiment")
            path = locate(scenario, fmu_dir=self.fmu_dir)["plant"]
            description = read_fmu(path, None, "--plant")
            self.plant_fmu_path = path
            self.plant_variables = {v.name: v.causality for v in description.modelVariables}
        return self.plant_variables

    @property
    def loop_velocity(self):
        """Plant velocity output the identification loop uses, or None (differentiate the position)."""
        if self.velocity_output and self.describe_plant().get(self.velocity_output) == "output":
            return self.velocity_output
        return None


# -- experiment 2 and 3: constant-velocity segments --------------------------------------------

@dataclass
class SegmentLevel:
    """Friction level measured on one constant-velocity segment.

    Attributes
    ----------
    command : float
        Commanded velocity [rad/s] (signed).
    velocity : float
        Mean velocity over the window from the encoder, ``Delta q / Delta t`` [rad/s].
    level : float
        Mean commanded torque over the window [N.m] (signed: friction opposes motion,
        so it has the sign of the velocity in steady sliding).
    ripple : float
        Torque standard deviation / ``|level|`` over the window [1].
    drift : float
        Relative difference of the two half-window means [1].
    steady : bool
        The segment passed the steadiness tests.
    """

    command: float
    velocity: float
    level: float
    ripple: float
    drift: float
    steady: bool


def _segment_levels(data, position, velocities, duration, settings):
    t = data["time"]
    q = data[f"plant.{position}"]
    tau = data["controller.tau"]
    levels = []
    for k, command in enumerate(velocities):
        end = (k + 1) * duration
        inside = (t >= end - settings.window_fraction * duration - 1e-12) & (t <= end + 1e-12)
        window_t, window_q = t[inside], q[inside]
        # the torque at row j is the one held over the step that ends at t_j
        window_tau = tau[inside][1:]
        velocity = float((window_q[-1] - window_q[0]) / (window_t[-1] - window_t[0]))
        level = float(np.mean(window_tau))
        half = window_tau.size // 2
        drift = float(abs(np.mean(window_tau[:half]) - np.mean(window_tau[half:])) / max(abs(level), 1e-300))
        ripple = float(np.std(window_tau) / max(abs(level), 1e-300))
        steady = (abs(velocity - command) <= settings.velocity_tolerance * abs(command)
                  and ripple <= settings.ripple_limit and drift <= settings.drift_limit
                  and level * command > 0.0)
        levels.append(SegmentLevel(command, velocity, level, ripple, drift, bool(steady)))
    return levels


def run_stribeck(rig, velocities, duration, settings):
    """Constant-velocity segments under the identification PD loop, from rest.

    Parameters
    ----------
    rig : Rig
    velocities : sequence of float
        Signed segment velocities [rad/s], at most 16, run in this order.
    duration : float
        Segment duration [s].
    settings : Settings

    Returns
    -------
    list of SegmentLevel
        One per segment, in order.
    """
    velocities = [float(v) for v in velocities]
    if not 1 <= len(velocities) <= MAX_SEGMENTS:
        raise ValueError(f"1..{MAX_SEGMENTS} segments per run, got {len(velocities)}")
    loop_velocity = rig.loop_velocity
    controller = {"mode": 1, "J": settings.inertia, "K": settings.pd_gain, "lambda": settings.pd_lambda,
                  "velocity_source": 1 if loop_velocity else 2}
    reference = {"profile": 3, "n_segments": len(velocities),
                 "segment_velocity": velocities + [0.0] * (MAX_SEGMENTS - len(velocities)),
                 "segment_duration": duration, "transition_time": settings.transition_time}
    connections = [("reference.q_ref", "controller.q_ref"), ("reference.qd_ref", "controller.qd_ref"),
                   ("reference.qdd_ref", "controller.qdd_ref"),
                   (f"plant.{rig.position_output}", "controller.q"),
                   ("controller.tau", f"plant.{rig.torque_input}")]
    if loop_velocity:
        connections.append((f"plant.{loop_velocity}", "controller.qd"))
    stop = duration * len(velocities)
    data = rig.simulate([("controller", "FuzzyFrictionController", controller), ("plant", None, {}),
                         ("reference", "ReferenceTrajectory", reference)],
                        connections, [f"plant.{rig.position_output}", "controller.tau"],
                        stop, settings.stribeck_step)
    return _segment_levels(data, rig.position_output, velocities, duration, settings)


# -- experiment 1: presliding ------------------------------------------------------------------

def run_presliding(rig, amplitude, settings, periods=0.25):
    """Torque triangle on the plant's torque input, from rest.

    Parameters
    ----------
    rig : Rig
    amplitude : float
        Peak torque [N.m]; negative starts the triangle downwards.
    settings : Settings
        ``presliding_period`` and ``presliding_step``.
    periods : float
        Length of the run in triangle periods (0.25: the virgin curve only).

    Returns
    -------
    dict
        ``"time"`` [s], ``"torque"`` [N.m] (the torque applied over the step
        that ends at each time, i.e. the torque the displacement responds
        to) and ``"position"`` [rad] (the encoder), numpy arrays.
    """
    step = settings.presliding_step
    stop = round(periods * settings.presliding_period / step) * step
    reference = {"profile": 4, "torque_amplitude": float(amplitude), "torque_period": settings.presliding_period}
    data = rig.simulate([("plant", None, {}), ("reference", "ReferenceTrajectory", reference)],
                        [("reference.tau_ref", f"plant.{rig.torque_input}")],
                        [f"plant.{rig.position_output}", "reference.tau_ref"], stop, step)
    # The plant steps first: over [t_k, t_k+1] it holds tau_ref(t_k), the reference's output at row k.
    torque = np.concatenate([[0.0], data["reference.tau_ref"][:-1]])
    return {"time": data["time"], "torque": torque, "position": data[f"plant.{rig.position_output}"]}


@dataclass
class PreslidingFit:
    """Dahl presliding curve fitted to the virgin loading curves.

    Attributes
    ----------
    sigma0 : float
        Presliding stiffness, the slope of torque against displacement at the origin [N.m/rad].
    breakaway_pos, breakaway_neg : float
        Asymptotic levels ``F_b`` of the positive and negative virgin curves [N.m] (magnitudes).
    offset_pos, offset_neg : float
        Position offsets ``q_off`` [rad].
    secant_sigma0 : float
        Straight-line slope over the first quarter of each virgin curve's
        torque range (a cross-check, biased low by the bend) [N.m/rad].
    rms_residual : float
        RMS position residual of the fit [rad].
    samples : int
        Number of samples fitted.
    """

    sigma0: float
    breakaway_pos: float
    breakaway_neg: float
    offset_pos: float
    offset_neg: float
    secant_sigma0: float
    rms_residual: float
    samples: int


def _dahl_position(torque, sigma0, breakaway, offset):
    """Displacement [rad] of the virgin Dahl curve at torque [N.m] (sign of the torque)."""
    ratio = np.abs(torque) / breakaway
    return offset - np.sign(torque) * (breakaway / sigma0) * np.log1p(-ratio)


def fit_presliding(curves):
    """Fit the Dahl virgin curve with one ``sigma0`` to every given virgin curve.

    Parameters
    ----------
    curves : list of (numpy.ndarray, numpy.ndarray)
        ``(torque, position)`` samples of each virgin loading curve [N.m, rad],
        torque of one sign per curve (the first positive and the second
        negative curve, or a single curve of either sign).

    Returns
    -------
    PreslidingFit
    """
    from scipy.optimize import least_squares

    if not curves:
        raise ValueError("fit_presliding needs at least one virgin curve")
    signs = [float(np.sign(np.median(torque))) for torque, _ in curves]
    peaks = [float(np.max(np.abs(torque))) for torque, _ in curves]
    secants = []
    for (torque, position), peak in zip(curves, peaks):
        small = np.abs(torque) <= 0.25 * peak
        slope = np.polyfit(torque[small], position[small], 1)[0]
        secants.append(1.0 / slope)
    sigma_guess = float(np.median(secants))

    def unpack(x):
        return x[0], x[1:1 + len(curves)], x[1 + len(curves):]

    def residuals(x):
        sigma0, breakaways, offsets = unpack(x)
        return np.concatenate([_dahl_position(torque, sigma0, b, o) - position
                               for (torque, position), b, o in zip(curves, breakaways, offsets)])

    x0 = np.concatenate([[sigma_guess], [p / 0.8 for p in peaks], [position[0] for _, position in curves]])
    lower = np.concatenate([[sigma_guess * 0.05], [p * (1.0 + 1e-6) for p in peaks], [-np.inf] * len(curves)])
    upper = np.concatenate([[sigma_guess * 20.0], [p * 100.0 for p in peaks], [np.inf] * len(curves)])
    scale = np.concatenate([[sigma_guess], peaks, [max(abs(p[-1] - p[0]), 1e-12) for _, p in curves]])
    solution = least_squares(residuals, x0, bounds=(lower, upper), x_scale=scale, method="trf",
                             xtol=1e-12, ftol=1e-12, gtol=1e-12)
    sigma0, breakaways, offsets = unpack(solution.x)
    by_sign = {s: (b, o) for s, b, o in zip(signs, breakaways, offsets)}
    nan = (math.nan, math.nan)
    return PreslidingFit(
        sigma0=float(sigma0),
        breakaway_pos=float(by_sign.get(1.0, nan)[0]), breakaway_neg=float(by_sign.get(-1.0, nan)[0]),
        offset_pos=float(by_sign.get(1.0, nan)[1]), offset_neg=float(by_sign.get(-1.0, nan)[1]),
        secant_sigma0=float(np.median(secants)),
        rms_residual=float(np.sqrt(np.mean(solution.fun ** 2))),
        samples=int(solution.fun.size))


def virgin_curve(record, amplitude):
    """The rising part of a torque-triangle record: ``(torque, position)`` up to the peak.

    The displacement is relative to the first sample (the encoder's zero is arbitrary).
    """
    torque, position = record["torque"], record["position"]
    peak = int(np.argmax(np.abs(torque) >= abs(amplitude) * (1.0 - 1e-9)))
    if peak == 0:
        peak = torque.size - 1
    return torque[1:peak + 1], position[1:peak + 1] - position[0]


# -- fits of the sliding levels ----------------------------------------------------------------

def fit_viscous(levels, viscous_from):
    """Viscous slope ``d0`` and the Coulomb-side intercepts from the high-velocity levels.

    Fits ``|F| = F_side + d0 |v|`` on the steady segments with ``|v| >= viscous_from``,
    one intercept per side present, one common slope.

    Returns
    -------
    d0 : float
        [N.m.s/rad]
    intercepts : dict
        ``{+1: F_pos, -1: F_neg}`` [N.m] for the sides with data.
    """
    fast = [s for s in levels if s.steady and abs(s.velocity) >= viscous_from]
    sides = sorted({1 if s.velocity > 0 else -1 for s in fast}, reverse=True)
    if len(fast) < len(sides) + 1 or not sides:
        raise ValueError(f"fitting d0 needs at least two steady levels at |v| >= {viscous_from} rad/s "
                         f"on one side (got {len(fast)}); add faster segments or lower viscous_from")
    rows = [[abs(s.velocity)] + [1.0 if (s.velocity > 0) == (side > 0) else 0.0 for side in sides] for s in fast]
    solution, *_ = np.linalg.lstsq(np.array(rows), np.array([abs(s.level) for s in fast]), rcond=None)
    return float(solution[0]), {side: float(c) for side, c in zip(sides, solution[1:])}


@dataclass
class StribeckFit:
    """``g(v) = Fc + (Fs - Fc) exp(-|v / vs|^delta)`` per side, common ``vs`` and ``delta`` [N.m, rad/s, 1]."""

    Fc_pos: float
    Fs_pos: float
    Fc_neg: float
    Fs_neg: float
    vs: float
    delta: float
    rms_relative_error: float

    def level(self, v):
        """``g(v)`` [N.m] (magnitude) at velocity ``v`` [rad/s] (array or scalar)."""
        v = np.asarray(v, float)
        fc = np.where(v >= 0.0, self.Fc_pos, self.Fc_neg)
        fs = np.where(v >= 0.0, self.Fs_pos, self.Fs_neg)
        return fc + (fs - fc) * np.exp(-np.abs(v / self.vs) ** self.delta)


def fit_stribeck(velocity, stribeck_level):
    """Least-squares Stribeck curve on the relative level error.

    Parameters
    ----------
    velocity : array
        Signed velocities [rad/s], both signs present.
    stribeck_level : array
        Stribeck level magnitudes ``g(v) = |F(v)| - d0 |v|`` [N.m].

    Returns
    -------
    StribeckFit
    """
    from scipy.optimize import least_squares

    v = np.asarray(velocity, float)
    g = np.asarray(stribeck_level, float)
    pos, neg = v > 0, v < 0
    if pos.sum() < 2 or neg.sum() < 2:
        raise ValueError("the Stribeck fit needs at least two steady levels on each side")

    def side_guess(mask):
        fast, slow = np.argmax(np.abs(v) * mask), np.argmin(np.where(mask, np.abs(v), np.inf))
        return g[fast], max(g[slow], g[fast] * 1.001)

    fc_p, fs_p = side_guess(pos)
    fc_n, fs_n = side_guess(neg)
    # vs guess: where the level has dropped by 63 % of its drop, on the positive side
    order = np.argsort(np.abs(v[pos]))
    drop = (g[pos][order] - fc_p) / max(fs_p - fc_p, 1e-12)
    crossing = np.argmax(drop < math.exp(-1.0)) if np.any(drop < math.exp(-1.0)) else len(order) - 1
    vs0 = float(np.abs(v[pos])[order][crossing])

    def model(x):
        fit = StribeckFit(*x, math.nan)
        return fit.level(v)

    def residuals(x):
        return model(x) / g - 1.0

    x0 = np.array([fc_p, fs_p, fc_n, fs_n, vs0, 2.0])
    lower = np.array([0.0, 0.0, 0.0, 0.0, 1e-6, 0.3])
    upper = np.array([np.inf, np.inf, np.inf, np.inf, 10.0, 8.0])
    solution = least_squares(residuals, np.clip(x0, lower, upper), bounds=(lower, upper),
                             x_scale=np.array([fc_p, fs_p, fc_n, fs_n, vs0, 1.0]), xtol=1e-12, ftol=1e-12)
    x = solution.x
    return StribeckFit(*(float(a) for a in x), float(np.sqrt(np.mean(solution.fun ** 2))))


def levels_at(rule_velocity, velocity, stribeck_level):
    """Stribeck levels at the rule velocities, interpolated in ``log |v|`` on each side.

    Parameters
    ----------
    rule_velocity : sequence of float
        Rule velocities [rad/s]; 0 gets level 0 (unused: alpha = 0 there).
    velocity, stribeck_level : array
        Measured signed velocities [rad/s] and Stribeck level magnitudes [N.m].

    Returns
    -------
    list of float
        Levels [N.m]; outside the measured range of a side the nearest
        measured level is used.
    """
    v = np.asarray(velocity, float)
    g = np.asarray(stribeck_level, float)
    levels = []
    for rule in rule_velocity:
        if rule == 0.0:
            levels.append(0.0)
            continue
        side = (v > 0) if rule > 0 else (v < 0)
        if not side.any():
            raise ValueError(f"no steady level measured on the side of rule velocity {rule} rad/s")
        order = np.argsort(np.abs(v[side]))
        x = np.log(np.abs(v[side])[order])
        levels.append(float(np.interp(math.log(abs(rule)), x, g[side][order])))
    return levels


# -- the workflow ------------------------------------------------------------------------------

class IdentificationError(RuntimeError):
    """The experiments ran but their data do not support a fit (the message says what is missing)."""


@dataclass
class Identification:
    """Everything :func:`identify` measured and derived (units as in the module documentation)."""

    settings: Settings
    plant: str
    plant_parameters: dict
    loop_velocity: object
    segments: list  # of SegmentLevel, every run in order
    d0: float
    viscous_intercepts: dict
    stribeck: StribeckFit
    presliding: PreslidingFit
    presliding_amplitudes: tuple  # (positive, negative) [N.m]
    presliding_records: list  # the raw records (positive run with its loop, negative virgin run)
    rule_velocity: list
    rule_level: list
    rule_alpha: list
    wall_time: float = 0.0
    warnings: list = field(default_factory=list)

    @property
    def steady(self):
        """The steady segments."""
        return [s for s in self.segments if s.steady]

    def stribeck_levels(self):
        """``(velocity, |F|, g)`` arrays of the steady segments: ``g = |F| - d0 |v|``."""
        steady = self.steady
        v = np.array([s.velocity for s in steady])
        total = np.array([abs(s.level) for s in steady])
        return v, total, total - self.d0 * np.abs(v)


def _display_path(path):
    """``path`` relative to the working directory when it is inside it."""
    path = Path(path)
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def identify(rig, settings=None, echo=None):
    """Run the three identification experiments on ``rig`` and derive the fuzzy model.

    Parameters
    ----------
    rig : Rig
    settings : Settings, optional
    echo : callable, optional
        Receives one progress line per experiment.

    Returns
    -------
    Identification
    """
    import time

    started = time.perf_counter()
    settings = settings or Settings()
    settings.check()
    echo = echo or (lambda line: None)
    warnings = []
    segments = []
    for sign in (1.0, -1.0):
        for velocities, duration in ((settings.slow_velocities, settings.slow_segment_duration),
                                     (settings.fast_velocities, settings.fast_segment_duration)):
            if not velocities:
                continue
            signed = [sign * v for v in velocities]
            echo(f"constant-velocity segments {signed[0]:+g} .. {signed[-1]:+g} rad/s "
                 f"({len(signed)} x {duration:g} s at {settings.stribeck_step * 1e3:g} ms)")
            segments += run_stribeck(rig, signed, duration, settings)
    for s in segments:
        if not s.steady:
            warnings.append(f"segment at {s.command:+g} rad/s is not steady (mean velocity {s.velocity:+.4g} "
                            f"rad/s, torque ripple {s.ripple:.2f}, drift {s.drift:.3f}); left out of the fits")
    steady = [s for s in segments if s.steady]
    for sign, name in ((1.0, "positive"), (-1.0, "negative")):
        slow = [s for s in steady if s.velocity * sign > 0 and abs(s.velocity) < settings.viscous_from]
        if len(slow) < 2:
            raise IdentificationError(
                f"only {len(slow)} steady segment(s) below {settings.viscous_from:g} rad/s on the {name} side: "
                f"the joint does not slide steadily there under the identification loop (stick-slip or "
                f"not settled; raise --loop-gain, lengthen --slow-duration)")
    try:
        d0, intercepts = fit_viscous(steady, settings.viscous_from)
        v = np.array([s.velocity for s in steady])
        g = np.array([abs(s.level) for s in steady]) - d0 * np.abs(v)
        stribeck = fit_stribeck(v, g)
    except ValueError as error:
        raise IdentificationError(str(error)) from None
    for rule in settings.rule_velocity:
        side = np.abs(v[(v > 0) if rule > 0 else (v < 0)]) if rule != 0.0 else None
        tolerance = 1.0 + settings.velocity_tolerance
        if side is not None and side.size and not side.min() / tolerance <= abs(rule) <= side.max() * tolerance:
            warnings.append(f"rule velocity {rule:g} rad/s is outside the measured range of its side "
                            f"({side.min():g} .. {side.max():g} rad/s): its level is the nearest measured one")

    amplitudes = []
    for sign in (1.0, -1.0):
        side = [s for s in steady if s.velocity * sign > 0]
        if not side:
            raise IdentificationError(f"no steady constant-velocity segment on the {'positive' if sign > 0 else 'negative'} "
                                      f"side; the joint does not slide steadily under the identification loop "
                                      f"(raise --loop-gain, lengthen --slow-duration)")
        slowest = min(side, key=lambda s: abs(s.velocity))
        amplitudes.append(sign * settings.presliding_fraction * (abs(slowest.level) - d0 * abs(slowest.velocity)))
    echo(f"presliding torque triangles {amplitudes[0]:+.4g} N.m (one loop) and {amplitudes[1]:+.4g} N.m "
         f"(virgin curve), period {settings.presliding_period:g} s")
    records = [run_presliding(rig, amplitudes[0], settings, periods=1.25),
               run_presliding(rig, amplitudes[1], settings, periods=0.25)]
    presliding = fit_presliding([virgin_curve(r, a) for r, a in zip(records, amplitudes)])

    rule_velocity = [float(x) for x in settings.rule_velocity]
    try:
        rule_level = levels_at(rule_velocity, v, g)
    except ValueError as error:
        raise IdentificationError(str(error)) from None
    rule_alpha = alphas_from_levels(rule_velocity, rule_level, presliding.sigma0)
    return Identification(settings=settings, plant=_display_path(rig.plant_fmu_path or rig.plant),
                          plant_parameters=dict(rig.plant_parameters), loop_velocity=rig.loop_velocity,
                          segments=segments, d0=d0, viscous_intercepts=intercepts, stribeck=stribeck,
                          presliding=presliding, presliding_amplitudes=tuple(amplitudes),
                          presliding_records=records, rule_velocity=rule_velocity, rule_level=rule_level,
                          rule_alpha=rule_alpha, wall_time=time.perf_counter() - started, warnings=warnings)


# -- the parameter file ------------------------------------------------------------------------

def controller_values(result, rule_gain=None):
    """The controller parameters an identification gives, by FMI name (arrays as lists).

    Parameters
    ----------
    result : Identification
    rule_gain : sequence of float, optional
        Injection gains ``L_i``. By default none is written: the gains are
        chosen by ``servo-cosim design`` (which treats a file's ``rule_gain``
        as a given schedule to check), and until then the controller keeps
        its own defaults (designed for the paper's 7 rules).

    Returns
    -------
    dict
    """
    n = len(result.rule_velocity)
    defaults = ControllerParameters()
    J = result.settings.inertia
    s = result.stribeck
    values = {
        "J": J, "K": defaults.K, "lambda": defaults.lambda_,
        "sigma0": result.presliding.sigma0, "d0": result.d0,
        "n_rules": n,
        "rule_velocity": list(result.rule_velocity),
        "rule_alpha": list(result.rule_alpha),
    }
    if rule_gain is not None:
        values["rule_gain"] = [float(x) for x in rule_gain]
    values.update({
        "sigma1": math.sqrt(result.presliding.sigma0 * J), "sigma2": result.d0,
        "Fc_pos": s.Fc_pos, "Fs_pos": s.Fs_pos, "Fc_neg": s.Fc_neg, "Fs_neg": s.Fs_neg,
        "vs": s.vs, "stribeck_exponent": s.delta,
    })
    return values


def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in value) + "]"
    raise TypeError(f"cannot write {value!r} to TOML")


#: Comments written after the controller parameters (units and where they come from).
CONTROLLER_COMMENTS = {
    "J": "kg.m2, known inertia (not identified)",
    "K": "N.m.s/rad, tracking gain (design choice, paper Appendix A)",
    "lambda": "1/s, error filter corner (design choice, paper Appendix A)",
    "sigma0": "N.m/rad, presliding stiffness (Dahl curve)",
    "d0": "N.m.s/rad, viscous slope",
    "n_rules": "number of fuzzy rules",
    "rule_velocity": "rad/s, rule velocities v_i",
    "rule_alpha": "1/s, alpha_i = -sigma0 |v_i| / g(v_i)",
    "rule_gain": "1, observer injection gains L_i, chosen by servo-cosim design",
    "sigma1": "N.m.s/rad, not identifiable here: sqrt(sigma0 J), presliding damping ratio 0.5",
    "sigma2": "N.m.s/rad, = d0",
    "Fc_pos": "N.m, Stribeck fit (modes 4, 5)",
    "Fs_pos": "N.m",
    "Fc_neg": "N.m (magnitude)",
    "Fs_neg": "N.m (magnitude)",
    "vs": "rad/s",
    "stribeck_exponent": "1 (delta)",
}


def write_parameter_file(path, header, tables, comments=None):
    """Write a parameter file: comment lines, then TOML tables.

    Parameters
    ----------
    path : str or pathlib.Path
    header : list of str
        Comment lines at the top (without ``#``).
    tables : dict
        ``{table name: {key: value}}``; values are numbers, strings, booleans
        or lists of them. The ``controller`` table holds FuzzyFrictionController
        parameters by FMI name (arrays as lists of ``n_rules`` entries).
    comments : dict, optional
        ``{table name: {key: comment}}`` written after the values.
    """
    comments = comments or {}
    lines = [f"# {line}".rstrip() for line in header]
    for name, table in tables.items():
        lines += ["", f"[{name}]"]
        notes = comments.get(name, {})
        for key, value in table.items():
            line = f"{key} = {_toml_value(value)}"
            if key in notes:
                line += f"  # {notes[key]}"
            lines.append(line)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)  # never write a file the loaders cannot read
    with atomic_write(path) as handle:
        handle.write(text)


def identification_tables(result, rule_gain=None):
    """``(header, tables, comments)`` of the parameter file of an identification."""
    s = result.settings
    v, total, g = result.stribeck_levels()
    p = result.presliding
    plant_settings = ", ".join(f"{k} = {val!r}" for k, val in result.plant_parameters.items()) or "defaults"
    header = [
        f"identified by servo-cosim identify on {result.plant}, "
        f"{datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"plant parameters: {plant_settings}",
        "[controller]: FuzzyFrictionController parameters by FMI name (arrays: the first n_rules entries);",
        "[identification]: what was measured (method.md section 5), for plots and design.",
    ]
    identification = {
        "sigma0": p.sigma0,
        "sigma0_secant": p.secant_sigma0,
        "presliding_breakaway_pos": p.breakaway_pos,
        "presliding_breakaway_neg": p.breakaway_neg,
        "presliding_amplitude": list(result.presliding_amplitudes),
        "presliding_period": s.presliding_period,
        "presliding_rms_residual": p.rms_residual,
        "presliding_samples": p.samples,
        "d0": result.d0,
        "viscous_from": s.viscous_from,
        "stribeck_rms_relative_error": result.stribeck.rms_relative_error,
        "velocity": [float(x) for x in v],
        "friction_level": [float(x) for x in total],
        "stribeck_level": [float(x) for x in g],
        "rule_velocity": list(result.rule_velocity),
        "rule_level": list(result.rule_level),
        "unsteady_velocity": [s.command for s in result.segments if not s.steady],
        "loop_gain": s.pd_gain,
        "loop_lambda": s.pd_lambda,
        "loop_step": s.stribeck_step,
        "loop_velocity": result.loop_velocity or "differentiated position",
    }
    notes = {
        "sigma0": "N.m/rad, Dahl virgin-curve fit, both directions",
        "sigma0_secant": "N.m/rad, straight line on the first quarter of the virgin curves (cross-check)",
        "presliding_breakaway_pos": "N.m, asymptote of the positive virgin curve",
        "presliding_breakaway_neg": "N.m, magnitude",
        "presliding_amplitude": "N.m, torque triangle peaks (positive run: one loop, negative: virgin curve)",
        "d0": "N.m.s/rad, slope of |F| against |v| for |v| >= viscous_from",
        "velocity": "rad/s, mean velocity of each steady segment (encoder)",
        "friction_level": "N.m, |mean torque| = g(v) + d0 |v| in steady sliding",
        "stribeck_level": "N.m, friction_level - d0 |v|",
        "rule_level": "N.m, Stribeck level at the rule velocities (log-|v| interpolation; 0 at v = 0, unused)",
        "unsteady_velocity": "rad/s, segments left out (stick-slip or not settled)",
    }
    return header, {CONTROLLER_TABLE: controller_values(result, rule_gain), "identification": identification}, \
        {CONTROLLER_TABLE: CONTROLLER_COMMENTS, "identification": notes}


# -- figures -----------------------------------------------------------------------------------

def plot_presliding(result, path):
    """Paper Fig. 1: torque against micro-displacement, with the fitted Dahl curves."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = result.presliding
    figure, axis = plt.subplots(figsize=(7.5, 5.5), layout="constrained")
    positive, negative = result.presliding_records
    axis.plot(1e6 * (positive["position"] - positive["position"][0]), positive["torque"], color="black",
              linewidth=0.8, label=f"torque triangle +-{abs(result.presliding_amplitudes[0]):.3g} N.m (one loop)")
    axis.plot(1e6 * (negative["position"] - negative["position"][0]), negative["torque"], color="0.5",
              linewidth=0.8, label=f"virgin curve to {result.presliding_amplitudes[1]:.3g} N.m")
    for amplitude, breakaway, offset in ((result.presliding_amplitudes[0], p.breakaway_pos, p.offset_pos),
                                         (result.presliding_amplitudes[1], p.breakaway_neg, p.offset_neg)):
        torque = np.linspace(0.0, amplitude, 200)
        axis.plot(1e6 * _dahl_position(torque, p.sigma0, breakaway, offset), torque, color="tab:red",
                  linewidth=1.2, linestyle="--")
    span = 0.5 * min(abs(a) for a in result.presliding_amplitudes)
    axis.plot(1e6 * np.array([-span, span]) / p.sigma0, [-span, span], color="tab:blue", linewidth=1.0,
              label=f"slope sigma0 = {p.sigma0:.4g} N.m/rad at the origin")
    axis.plot([], [], color="tab:red", linestyle="--",
              label=f"Dahl fit, breakaway {p.breakaway_pos:.3g} / {p.breakaway_neg:.3g} N.m")
    axis.set_xlabel("micro-displacement q - q(0) [micro-rad]")
    axis.set_ylabel("applied torque [N.m]")
    axis.set_title("Presliding (Dahl) curve below break-away (paper Fig. 1)", fontsize=10)
    axis.axhline(0.0, color="0.8", linewidth=0.5)
    axis.axvline(0.0, color="0.8", linewidth=0.5)
    axis.grid(True, linewidth=0.3)
    axis.legend(fontsize=8, loc="lower right")
    save_figure(figure, path, dpi=110)
    plt.close(figure)


def plot_stribeck(result, path):
    """Paper Fig. 2: friction levels around the velocity reversal, both signs (asymmetry)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    v, total, _ = result.stribeck_levels()
    signed = np.sign(v) * total
    s = result.stribeck
    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 5), layout="constrained")
    curve_v = np.concatenate([-np.geomspace(1.0, 1e-4, 300), np.geomspace(1e-4, 1.0, 300)])
    curve = np.sign(curve_v) * (s.level(curve_v) + result.d0 * np.abs(curve_v))
    rules = np.array(result.rule_velocity)
    rule_levels = np.sign(rules) * (np.array(result.rule_level) + result.d0 * np.abs(rules))
    unsteady = [x for x in result.segments if not x.steady]
    for axis, linear in ((left, False), (right, True)):
        axis.plot(curve_v, curve, color="tab:red", linewidth=1.0, label="Stribeck fit + d0 v")
        axis.plot(v, signed, "o", color="black", markersize=4, label="measured (steady segments)")
        if unsteady:
            axis.plot([x.velocity for x in unsteady], [x.level for x in unsteady], "x", color="0.5",
                      label="not steady (left out)")
        axis.plot(rules[rules != 0], rule_levels[rules != 0], "s", markerfacecolor="none", color="tab:blue",
                  markersize=8, label="rule levels F_i")
        axis.axhline(0.0, color="0.8", linewidth=0.5)
        axis.axvline(0.0, color="0.8", linewidth=0.5)
        axis.set_xlabel("velocity v [rad/s]")
        axis.set_ylabel("friction level F (mean torque in steady sliding) [N.m]")
        axis.grid(True, linewidth=0.3)
        if linear:
            limit = 0.1
            axis.set_xlim(-limit, limit)
            axis.set_title("(b) around the velocity reversal, linear axis", fontsize=10)
        else:
            axis.set_xscale("symlog", linthresh=1e-3)
            axis.set_title("(a) whole grid, symmetric log axis", fontsize=10)
            axis.legend(fontsize=8, loc="upper left")
    figure.suptitle(f"Friction levels (paper Fig. 2): Fs+ {s.Fs_pos:.3g}, Fs- {s.Fs_neg:.3g}, "
                    f"Fc+ {s.Fc_pos:.3g}, Fc- {s.Fc_neg:.3g} N.m, vs {s.vs:.3g} rad/s, d0 {result.d0:.3g} N.m.s/rad",
                    fontsize=10)
    save_figure(figure, path, dpi=110)
    plt.close(figure)


# -- command line ------------------------------------------------------------------------------

def _parse_assignment(text):
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    value = value.strip()
    try:
        number = int(value)
    except ValueError:
        try:
            number = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name.strip()}: expected a number, got {value!r}") from None
    return name.strip(), number


def _velocity_list(text):
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    return values


def add_arguments(parser):
    """Add the ``identify`` options to ``parser`` (an ``argparse.ArgumentParser``)."""
    defaults = Settings()
    parser.add_argument("--plant", default="FrictionJoint", metavar="FMU",
                        help="plant FMU: a path to a .fmu, or FrictionJoint (dist/, default)")
    parser.add_argument("--out", default="results/identify", metavar="DIR",
                        help="output folder (default results/identify)")
    parser.add_argument("--plant-param", action="append", default=[], type=_parse_assignment, metavar="NAME=VALUE",
                        help="set a plant parameter, e.g. encoder_resolution=5.99e-6 (repeatable)")
    parser.add_argument("--encoder-bits", type=int, metavar="N",
                        help="shortcut: encoder_resolution = 2 pi / 2^N (servo-cosim joint)")
    parser.add_argument("--torque-input", default="tau", help="plant torque input (default tau)")
    parser.add_argument("--position-output", default="q_measured",
                        help="plant measured position output (default q_measured)")
    parser.add_argument("--velocity-output", default="qd",
                        help="plant velocity output for the identification loop (default qd; 'none' "
                             "differentiates the position)")
    parser.add_argument("--inertia", type=float, default=defaults.inertia, metavar="J",
                        help=f"known joint inertia [kg.m2] (default {defaults.inertia})")
    parser.add_argument("--loop-gain", type=float, default=defaults.pd_gain, metavar="K",
                        help=f"identification PD gain K [N.m.s/rad] (default {defaults.pd_gain})")
    parser.add_argument("--loop-lambda", type=float, default=defaults.pd_lambda, metavar="LAMBDA",
                        help=f"identification PD corner lambda [1/s] (default {defaults.pd_lambda})")
    parser.add_argument("--loop-step", type=float, default=defaults.stribeck_step, metavar="H",
                        help=f"communication step of the velocity runs [s] (default {defaults.stribeck_step})")
    parser.add_argument("--slow-velocities", type=_velocity_list, default=defaults.slow_velocities,
                        metavar="V,V,...", help="slow segment speeds [rad/s], both directions")
    parser.add_argument("--fast-velocities", type=_velocity_list, default=defaults.fast_velocities,
                        metavar="V,V,...", help="fast segment speeds [rad/s], both directions")
    parser.add_argument("--viscous-from", type=float, default=defaults.viscous_from, metavar="V",
                        help=f"smallest speed of the viscous fit [rad/s] (default {defaults.viscous_from})")
    parser.add_argument("--rule-velocities", type=_velocity_list, default=defaults.rule_velocity,
                        metavar="V,V,...", help="rule velocities of the fuzzy model (default the paper's)")
    parser.add_argument("--slow-duration", type=float, default=defaults.slow_segment_duration, metavar="S",
                        help=f"slow segment duration [s] (default {defaults.slow_segment_duration:g})")
    parser.add_argument("--fast-duration", type=float, default=defaults.fast_segment_duration, metavar="S",
                        help=f"fast segment duration [s] (default {defaults.fast_segment_duration:g})")
    parser.add_argument("--presliding-fraction", type=float, default=defaults.presliding_fraction, metavar="X",
                        help="torque triangle peak / break-away level (default 0.8)")
    parser.add_argument("--presliding-period", type=float, default=defaults.presliding_period, metavar="S",
                        help=f"torque triangle period [s] (default {defaults.presliding_period:g})")
    parser.add_argument("--fmu-dir", help="folder of the servo-cosim FMUs (default dist/)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")


def run(args):
    """Run ``servo-cosim identify``; returns the exit status (0 ok, 1 simulation failed, 2 usage error)."""
    plant_parameters = dict(args.plant_param)
    if args.encoder_bits is not None:
        if not 1 <= args.encoder_bits <= 40:
            print(f"servo-cosim identify: error: --encoder-bits {args.encoder_bits}: expected 1..40",
                  file=sys.stderr)
            return 2
        plant_parameters["encoder_resolution"] = 2.0 * math.pi / 2 ** args.encoder_bits
    settings = Settings(slow_velocities=tuple(args.slow_velocities), fast_velocities=tuple(args.fast_velocities),
                        stribeck_step=args.loop_step, pd_gain=args.loop_gain, pd_lambda=args.loop_lambda,
                        slow_segment_duration=args.slow_duration, fast_segment_duration=args.fast_duration,
                        viscous_from=args.viscous_from, presliding_fraction=args.presliding_fraction,
                        presliding_period=args.presliding_period,
                        inertia=args.inertia, rule_velocity=tuple(args.rule_velocities))
    velocity_output = None if args.velocity_output.lower() == "none" else args.velocity_output
    try:
        check_output_folder(args.out)  # before the identification runs, not after
        settings.check()
        with Rig(args.plant, plant_parameters, args.torque_input, args.position_output, velocity_output,
                 args.fmu_dir) as rig:
            result = identify(rig, settings, echo=print)
    except IdentificationError as error:
        print(f"servo-cosim identify: identification failed: {error}", file=sys.stderr)
        return 1
    except (ScenarioError, ValueError) as error:
        print(f"servo-cosim identify: error: {error}", file=sys.stderr)
        return 2
    except RuntimeError as error:
        print(f"servo-cosim identify: {error}", file=sys.stderr)
        return 1
    out = Path(args.out)
    header, tables, comments = identification_tables(result)
    write_parameter_file(out / "identified.toml", header, tables, comments)
    written = [out / "identified.toml"]
    if not args.no_plots:
        plot_presliding(result, out / "presliding.png")
        plot_stribeck(result, out / "stribeck.png")
        written += [out / "presliding.png", out / "stribeck.png"]
    print(summary_text(result))
    for warning in result.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    print(f"wrote {', '.join(str(p) for p in written)} in {result.wall_time:.1f} s")
    return 0


def summary_text(result):
    """The table printed by ``servo-cosim identify``."""
    p, s = result.presliding, result.stribeck
    lines = [
        f"sigma0 = {p.sigma0:.5g} N.m/rad (Dahl fit on {p.samples} samples; straight-line cross-check "
        f"{p.secant_sigma0:.5g}); presliding break-away {p.breakaway_pos:.4g} / {p.breakaway_neg:.4g} N.m",
        f"d0 = {result.d0:.5g} N.m.s/rad (|v| >= {result.settings.viscous_from:g} rad/s)",
        f"Stribeck fit: Fc+ {s.Fc_pos:.4g}, Fs+ {s.Fs_pos:.4g}, Fc- {s.Fc_neg:.4g}, Fs- {s.Fs_neg:.4g} N.m, "
        f"vs {s.vs:.4g} rad/s, delta {s.delta:.3g} (RMS relative error {s.rms_relative_error:.2%})",
        f"{'velocity [rad/s]':>17s} {'|F| [N.m]':>11s} {'g = |F|-d0|v|':>14s}  steady",
    ]
    for seg in result.segments:
        g = abs(seg.level) - result.d0 * abs(seg.velocity)
        lines.append(f"{seg.velocity:17.5g} {abs(seg.level):11.5g} {g:14.5g}  {'yes' if seg.steady else 'NO'}")
    lines.append(f"{'rule v_i [rad/s]':>17s} {'F_i [N.m]':>11s} {'alpha_i [1/s]':>14s}")
    for v, level, alpha in zip(result.rule_velocity, result.rule_level, result.rule_alpha):
        lines.append(f"{v:17.5g} {level:11.5g} {alpha:14.6g}")
    return "\n".join(lines)


def main(argv=None):
    """``python -m scenarios.workflows.identify``: the same as ``servo-cosim identify``."""
    parser = argparse.ArgumentParser(prog="servo-cosim identify", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
