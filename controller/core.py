"""Sampled fuzzy friction observer-compensator (docs/method.md#observer-and-control).

``step(h)`` at time ``t`` samples the inputs, forms ``v(t)``, ``e(t)`` and
``r(t)``, computes the torque ``tau(t)`` to hold over ``[t, t + h]`` from
these samples and the mode's friction estimate, and advances the mode's
state to ``t + h``; the outputs and their values before the first step are
the timing contract of docs/timing.md#the-controllers-sample-and-hold.

Every mode (the registry :data:`servo_cosim.controller.modes.MODES`) shares ``K`` and
``lambda`` (docs/method.md#controller-modes): the controller computes
``J q_r'' + K r`` and the mode adds its friction compensation; in modes
without an observer ``z_hat`` stays at ``z_hat0``. With ``tau_max > 0`` the
torque is clipped to ``[-tau_max, tau_max]``. The observer's exact
zero-order-hold update (``observer_discretization = 1``), its ramp-input
option (2), the velocity filter (``velocity_source = 2``) and the step-size
limit of the sampled loop are in docs/method.md#sampling.

With ``disturbance_observer = 1`` (any mode) the extended-state observer of
:mod:`servo_cosim.controller.disturbance` is corrected with ``q`` at each sample, its
disturbance estimate ``d_hat`` is subtracted from the mode's torque before the
clipping, and it is predicted with the torque applied; ``velocity_source = 3``
uses its ``v_hat`` (docs/method.md#disturbance-estimate).

Standard library only: this module runs inside the controller FMU.
"""
import math

from . import disturbance
from .laws import ramp_filter_step
from .modes import MODES
from .parameters import ControllerParameters
from .state import StateField, StateLayout

# Largest communication step [s] the controller accepts: it is a 1 kHz servo law, and
# a step of seconds is a mistake (a time in ms given as s) rather than a request.
MAX_COMMUNICATION_STEP = 1.0

__all__ = ["FuzzyFrictionController"]

#: Layout version of :meth:`FuzzyFrictionController.get_state`; raise it when a field changes.
STATE_VERSION = 3  # 3: the disturbance observer's fields

#: The controller's own saved state; the mode's follows it (its ``Compensation.STATE``).
_STATE = (
    StateField("q_ref"), StateField("qd_ref"), StateField("qdd_ref"), StateField("q"), StateField("qd"),
    StateField("tau"), StateField("z_hat"), StateField("friction_estimate"), StateField("tracking_error"),
    StateField("velocity"),
    StateField("filter_x", "_filter_x"), StateField("q_prev", "_q_prev"), StateField("h_prev", "_h_prev"),
    StateField("filter_started", "_filter_started", bool),
    # the disturbance observer: its prediction for the next sample, and the step its gains are for
    StateField("eso_started", "_eso_started", bool), StateField("eso_q_hat", "_eso_q_hat"),
    StateField("eso_v_hat", "_eso_v_hat"), StateField("eso_d_hat", "_eso_d_hat"),
    StateField("eso_gain_step", "_eso_gain_step"),
)


class FuzzyFrictionController:
    """Stateful shell: the velocity source, the PD law and the mode's step (:mod:`servo_cosim.controller.modes`).

    Parameters
    ----------
    parameters : ControllerParameters, optional
        Defaults to the paper's design (mode 3). Read on :meth:`reset`.

    Attributes
    ----------
    q_ref, qd_ref, qdd_ref, q, qd : float
        Inputs [rad, rad/s, rad/s2, rad, rad/s], sampled by :meth:`step`.
    tau, z_hat, friction_estimate, tracking_error : float
        Outputs [N.m, rad, N.m, rad] (see the module's timing contract).
    velocity : float
        Velocity used in the last step [rad/s] (diagnostic, not an FMU output).
    """

    MAX_COMMUNICATION_STEP = MAX_COMMUNICATION_STEP  # [s], the largest step accepted
    INPUTS = (
        ("q_ref", "rad", "Reference position", 0.0),
        ("qd_ref", "rad/s", "Reference velocity", 0.0),
        ("qdd_ref", "rad/s2", "Reference acceleration", 0.0),
        ("q", "rad", "Measured joint position", 0.0),
        ("qd", "rad/s", "Measured joint velocity", 0.0),
    )
    OUTPUTS = (
        ("tau", "N.m", "Motor torque to hold over the next communication step"),
        ("z_hat", "rad", "Friction state estimate used for tau"),
        ("friction_estimate", "N.m", "Friction compensation term inside tau"),
        ("tracking_error", "rad", "Tracking error e = q_ref - q that produced tau"),
    )

    def __init__(self, parameters=None):
        self.parameters = parameters if parameters is not None else ControllerParameters()
        for name, _unit, _description, start in self.INPUTS:
            setattr(self, name, float(start))
        self._configured = False
        self._initial_state(float(self.parameters.z_hat0))

    # -- set-up -------------------------------------------------------------

    def _configure(self):
        """Validate the parameters, pick the mode's step logic and precompute what depends only on them."""
        p = self.parameters
        p.validate()
        self._mode = int(p.mode)
        self._compensation = MODES[self._mode].compensation(p)
        self._compensate = self._compensation.compensate
        self._J = float(p.J)
        self._K = float(p.K)
        self._lambda = float(p.lambda_)
        self._tau_max = float(p.tau_max)
        self._velocity_source = int(p.velocity_source)
        self._wc = 2.0 * math.pi * float(p.velocity_filter_cutoff)
        self._eso = int(p.disturbance_observer) == 1
        self._eso_bandwidth = float(p.disturbance_bandwidth)
        self._configured = True

    def _initial_state(self, z_hat0):
        self.tau = 0.0
        self.z_hat = z_hat0
        self.friction_estimate = 0.0
        self.tracking_error = 0.0
        self.velocity = 0.0
        self._filter_x = 0.0
        self._q_prev = 0.0
        self._h_prev = 0.0
        self._filter_started = False
        self._eso_state = None  # (q_hat, v_hat, d_hat) predicted for the next sample; None before the first
        self._eso_gain_step = 0.0  # the step [s] the gains below were computed for (0: none yet)
        self._eso_gain = (0.0, 0.0, 0.0)
        self._mode_state = self._compensation.initial_state(z_hat0) if self._configured else (z_hat0,)

    def reset(self):
        """Validate the parameters and return to the initial state (outputs as before a first step).

        Raises
        ------
        ValueError
            If a parameter is invalid (see :meth:`ControllerParameters.validate`).
        """
        self._configure()
        self._initial_state(float(self.parameters.z_hat0))

    # -- one sample ---------------------------------------------------------

    def _non_finite_input(self):
        """The message for inputs whose sum is not finite (see :meth:`step`)."""
        values = [(name, getattr(self, name)) for name, *_ in self.INPUTS]
        bad = [f"{name} = {value!r}" for name, value in values if not math.isfinite(value)]
        if not bad:  # all finite, but their sum overflows
            bad = [f"{name} = {value!r}" for name, value in values]
        return f"{', '.join(bad)}: out of range, the inputs must be finite"

    def step(self, h):
        """Sample the inputs at t, output tau for [t, t+h], advance the estimate to t+h.

        The step in stages: (1) the samples, the velocity ``v``, the errors ``e``
        and ``r``; (2) the mode's friction compensation (``MODES[mode]``), added
        to ``J q_r'' + K r``; (3) from that torque to the applied torque ``tau``
        (the saturation); (4) the overflow check; (5) the commit of every
        stage's new state. Nothing before (5) changes the controller.

        Parameters
        ----------
        h : float
            Communication step [s], 0 < h <= MAX_COMMUNICATION_STEP.

        Raises
        ------
        ValueError
            If h or an input is out of range (not finite).
        FloatingPointError
            If the torque or the estimate overflows. A step is all or nothing: when
            it raises, the controller is left exactly as it was before the call.
        """
        if not 0.0 < h <= MAX_COMMUNICATION_STEP:
            raise ValueError(f"h = {h!r} is out of range: the communication step must be > 0 and "
                             f"<= {MAX_COMMUNICATION_STEP} s")
        q_ref, qd_ref, qdd_ref, q = self.q_ref, self.qd_ref, self.qdd_ref, self.q
        # A sum is finite only when every term is (a NaN or an inf term propagates).
        if not -math.inf < q_ref + qd_ref + qdd_ref + q + self.qd < math.inf:
            raise ValueError(self._non_finite_input())
        if not self._configured:
            self.reset()

        # (1) The samples at t. Internal state is computed into locals and committed in (5).
        filter_x, filter_started = self._filter_x, self._filter_started
        eso_state = None
        if self._eso:
            # Disturbance observer: correct the prediction with the position innovation.
            if self._eso_state is None:
                eso_state = disturbance.start(q)
            else:
                eso_state = disturbance.correct(self._eso_state, q, self._eso_gain)
        if self._velocity_source == 1:
            v = self.qd
        elif self._velocity_source == 3:
            v = eso_state[1]
        else:
            wc = self._wc
            if filter_started:
                if self._h_prev > 0.0:
                    filter_x = ramp_filter_step(filter_x, self._q_prev, q, wc, self._h_prev)
            else:
                filter_x = q  # start at rest
                filter_started = True
            v = wc * (q - filter_x)
        e = q_ref - q
        r = qd_ref - v + self._lambda * e

        # (2) The mode: its friction compensation and its state at t + h.
        friction, z_hat, mode_state = self._compensate(self._mode_state, v, r, qd_ref, h)
        tau = self._J * qdd_ref + self._K * r
        tau += friction
        if self._eso:
            tau -= eso_state[2]  # the lumped disturbance estimate d_hat

        # (3) The applied torque: what the mode asks for, saturated; the disturbance observer
        # predicts with it.
        tau_max = self._tau_max
        if tau_max > 0.0:
            if tau > tau_max:
                tau = tau_max
            elif tau < -tau_max:
                tau = -tau_max
        eso_next, eso_gain = None, self._eso_gain
        if self._eso:
            if h != self._eso_gain_step:  # the gains of this step, computed once (again if the step changes)
                eso_gain = disturbance.gains(self._eso_bandwidth, h, self._J)
            eso_next = disturbance.predict(eso_state, tau, friction, h, self._J)
            if not -math.inf < sum(eso_next) < math.inf:
                raise FloatingPointError(
                    f"the disturbance observer overflows (d_hat = {eso_state[2]!r} N.m) at q = {q!r} rad: "
                    f"the inputs, the gains or disturbance_bandwidth are far out of scale")

        # (4) tau may be clipped to tau_max: the other outputs and the states are checked too.
        if not -math.inf < tau + mode_state[0] + z_hat + friction + e + v + filter_x < math.inf:
            raise FloatingPointError(
                f"the controller's torque or friction estimate overflows (tau = {tau!r} N.m, "
                f"z_hat = {z_hat!r} rad) at q = {q!r} rad, q_ref = {q_ref!r} rad: the inputs "
                f"or the gains are far out of scale")

        # (5) Commit: nothing above changed the controller.
        if self._velocity_source != 1:  # the measured velocity leaves the filter as it is
            self._filter_x, self._filter_started = filter_x, filter_started
            self._q_prev = q
            self._h_prev = h
        self._mode_state = mode_state
        if self._eso:
            self._eso_state, self._eso_gain, self._eso_gain_step = eso_next, eso_gain, h
        self.velocity = v
        self.tau = tau
        self.z_hat = z_hat
        self.friction_estimate = friction
        self.tracking_error = e

    # -- state --------------------------------------------------------------

    @staticmethod
    def _state_layout(mode):
        """The layout of the state in ``mode`` (a registry entry): the controller's fields, then the mode's."""
        return StateLayout({"state_of": "FuzzyFrictionController", "version": STATE_VERSION, "mode": mode.number},
                           _STATE + tuple(StateField(name) for name in mode.compensation.STATE))

    def get_state(self):
        """Everything needed to continue exactly, as a dict of named JSON values.

        Contains inputs, outputs, the velocity filter and the mode's state (not
        the parameters, which the owner keeps; :meth:`set_state` re-reads them).
        A controller never reset is reset first, as its first step would.
        """
        if not self._configured:
            self.reset()
        self._eso_started = self._eso_state is not None
        self._eso_q_hat, self._eso_v_hat, self._eso_d_hat = self._eso_state or (0.0, 0.0, 0.0)
        values = [getattr(self, field.attribute) for field in _STATE] + list(self._mode_state)
        return self._state_layout(MODES[self._mode]).save(values)

    def set_state(self, state):
        """Restore a state from :meth:`get_state` (parameters are taken as they are now).

        Raises
        ------
        ValueError
            If a parameter is invalid, or ``state`` is not a state of this
            controller's mode and layout version (an entry missing, foreign or
            not of its kind); then nothing has changed.
        """
        self.parameters.validate()
        values = self._state_layout(MODES[int(self.parameters.mode)]).restore(state)
        self._configure()
        own = len(_STATE)
        for field, value in zip(_STATE, values[:own]):
            setattr(self, field.attribute, value)
        self._mode_state = tuple(values[own:])
        self._eso_state = (self._eso_q_hat, self._eso_v_hat, self._eso_d_hat) if self._eso_started else None
        if self._eso and self._eso_gain_step > 0.0:
            self._eso_gain = disturbance.gains(self._eso_bandwidth, self._eso_gain_step, self._J)
