"""The plant FMU on a virtual test bench: the identification co-simulations and the levels they measure.

A :class:`Rig` runs the presliding torque triangle and the constant-velocity
segments (``docs/method.md#identification``) as co-simulations of the plant
FMU with the project's reference and controller FMUs, and reads only what a
test rig measures: the encoder position and the commanded torque.
"""
from dataclasses import dataclass
from pathlib import Path
import re

import numpy as np

from servo_cosim.controller.parameters import PD_ONLY
from servo_cosim.controller.trajectory import MAX_SEGMENTS
from servo_cosim.scenarios.engine.fmus import Unpacked, load_system, locate, read_fmu
from servo_cosim.scenarios.engine.master import Master
from servo_cosim.scenarios.language.errors import ScenarioError
from servo_cosim.scenarios.language.scenario import Component, Connection, Experiment, Run, Scenario, VariableRef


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
        servo_cosim.scenarios.language.errors.ScenarioError
            The FMU lacks a variable, a value has the wrong type, or the FMU
            rejected its set-up (before the first step); the key is the
            ``servo-cosim identify`` option that gave the value.
        RuntimeError
            The co-simulation failed while stepping (the message names the FMU and time).
        """
        table = {}
        for name, fmu, parameters in components:
            if name == "plant":
                fmu, parameters = self.plant, {**self.plant_parameters, **parameters}
            table[name] = Component(name, fmu, dict(parameters))
        scenario = _scenario(table, connections, record, stop, step)
        try:
            system = load_system(scenario, fmu_dir=self.fmu_dir)
        except ScenarioError as error:  # the internal scenario's key -> the option the user gave
            raise ScenarioError(None, self._option_of(error.key, connections, record), error.message) from None
        paths = [component.fmu_path for component in system.components.values()]
        if any(path not in self._dirs for path in paths):
            unpacked = Unpacked(system)
            self._unpacked.append(unpacked)
            for path, folder in unpacked.dirs.items():
                self._dirs.setdefault(path, folder)
        result = Master(system, "experiment", self._dirs).run()
        if result.status != "ok" and result.phase == "setup":  # e.g. a --plant-param value the FMU refuses
            what = result.failure.describe() if result.failure is not None else result.message
            raise ScenarioError(None, "--plant-param" if self.plant_parameters else "--plant",
                                f"the identification co-simulation could not start: {what}")
        if result.status != "ok":
            raise RuntimeError(f"identification co-simulation failed: {result.message}")
        return {name: result.data[:, i] for i, name in enumerate(result.columns)}

    def _option_of(self, key, connections, record):
        """The ``servo-cosim identify`` option behind ``key``, a key of the internal scenario.

        The plant's parameters are ``--plant-param NAME``, its FMU ``--plant``,
        the plant variables of a connection or a recorded signal the option
        that names them (``--torque-input``...); any other key is kept.
        """
        options = {self.torque_input: "--torque-input", self.position_output: "--position-output",
                   self.velocity_output: "--velocity-output"}
        prefix = "components.plant.parameters."
        if key is None:
            return None
        if key.startswith(prefix):
            return f"--plant-param {key[len(prefix):]}"
        if key.startswith("components.plant."):
            return "--plant"
        match = (re.fullmatch(r"connections\[(\d+)\]\.(from|to)", key)
                 or re.fullmatch(r"record\.variables\[(\d+)\]", key))
        if match:
            if key.startswith("connections"):
                name = connections[int(match.group(1)) - 1][0 if match.group(2) == "from" else 1]
            else:
                name = record[int(match.group(1)) - 1]
            component, _, variable = name.partition(".")
            if component == "plant" and variable in options:
                return options[variable]
        return key

    def describe_plant(self):
        """Read the plant FMU's variables (names -> causality); sets ``plant_fmu_path``."""
        if self.plant_variables is None:
            scenario = _scenario({"plant": Component("plant", self.plant, {})}, stop=1.0, step=1.0)
            try:
                path = locate(scenario, fmu_dir=self.fmu_dir)["plant"]
            except ScenarioError as error:
                raise ScenarioError(None, self._option_of(error.key, (), ()), error.message) from None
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


def _ref(text):
    component, _, variable = text.partition(".")
    return VariableRef(component, variable)


def _scenario(components, connections=(), record=(), stop=1.0, step=1.0):
    """The identification co-simulation as a scenario with one run, ``"experiment"`` (start 0, no metrics).

    It has no file; its ``path`` is a name in the working directory, so that
    a relative ``--plant`` path resolves as the user typed it.
    """
    return Scenario(
        name="identify", path=Path.cwd() / "identify.toml", description="identification experiment",
        experiment=Experiment(0.0, stop, step), components=components,
        connections=[Connection(_ref(a), _ref(b), 0, f"connections[{i + 1}]") for i, (a, b) in enumerate(connections)],
        record=[_ref(name) for name in record], decimation=1, metrics=None,
        runs=[Run("experiment")], principal_run="experiment")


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
    controller = {"mode": PD_ONLY, "J": settings.inertia, "K": settings.pd_gain, "lambda": settings.pd_lambda,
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
