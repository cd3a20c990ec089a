"""Sampled fuzzy friction observer-compensator (docs/method.md#observer-and-control).

``step(h)`` at time ``t`` samples the inputs, forms ``v(t)``, ``e(t)`` and
``r(t)``, computes the torque ``tau(t)`` to hold over ``[t, t + h]`` from
these samples and the estimate ``z_hat(t)``, and advances the observer to
``z_hat(t + h)``; the outputs and their values before the first step are
the timing contract of docs/timing.md#the-controllers-sample-and-hold.

The five modes (:data:`~controller.parameters.PD_ONLY` ...
:data:`~controller.parameters.LUGRE_OBSERVER`) share ``K`` and ``lambda``
(docs/method.md#controller-modes); in modes 1 and 4 the observer is not run
and ``z_hat`` stays at ``z_hat0``. With ``tau_max > 0`` the torque is
clipped to ``[-tau_max, tau_max]``. The observer's exact zero-order-hold
update (``observer_discretization = 1``), its ramp-input option (2), the
velocity filter (``velocity_source = 2``) and the step-size limit of the
sampled loop are in docs/method.md#sampling.

With ``disturbance_observer = 1`` (any mode) the extended-state observer of
:mod:`controller.disturbance` is corrected with ``q`` at each sample, its
disturbance estimate ``d_hat`` is subtracted from the mode's torque before the
clipping, and it is predicted with the torque applied; ``velocity_source = 3``
uses its ``v_hat`` (docs/method.md#disturbance-estimate).

Standard library only: this module runs inside the controller FMU.
"""
from bisect import bisect_right
import math

from . import disturbance
from .laws import ramp_filter_step, ramp_weight
from .parameters import (FUZZY_MODEL, FUZZY_OBSERVER, LUGRE_OBSERVER, STATIC_FEEDFORWARD,
                         ControllerParameters)

# Largest communication step [s] the controller accepts: it is a 1 kHz servo law, and
# a step of seconds is a mistake (a time in ms given as s) rather than a request.
MAX_COMMUNICATION_STEP = 1.0

__all__ = ["FuzzyFrictionController"]

_STATE_VERSION = 2
_STATE_LENGTH = 23


class FuzzyFrictionController:
    """Stateful shell around the laws of :mod:`controller.laws`.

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
        """Validate the parameters and precompute what depends only on them."""
        p = self.parameters
        p.validate()
        n = int(p.n_rules)
        self._mode = int(p.mode)
        self._J = float(p.J)
        self._K = float(p.K)
        self._lambda = float(p.lambda_)
        self._sigma0 = float(p.sigma0)
        self._d0 = float(p.d0)
        self._n = n
        velocity = [float(x) for x in p.rule_velocity[:n]]
        alpha = [float(x) for x in p.rule_alpha[:n]]
        gain = [0.0] * n if self._mode == FUZZY_MODEL else [float(x) for x in p.rule_gain[:n]]
        self._rule_velocity = velocity
        self._rule_alpha = alpha
        self._rule_gain = gain
        # Per-interval slopes so that scheduling is one bisect and two fused
        # multiply-adds per step.
        self._inv_width = [1.0 / (velocity[i + 1] - velocity[i]) for i in range(n - 1)]
        self._alpha_slope = [alpha[i + 1] - alpha[i] for i in range(n - 1)]
        self._gain_slope = [gain[i + 1] - gain[i] for i in range(n - 1)]
        self._sigma1 = float(p.sigma1)
        self._sigma2 = float(p.sigma2)
        self._Fc_pos = float(p.Fc_pos)
        self._dF_pos = float(p.Fs_pos) - float(p.Fc_pos)
        self._Fc_neg = float(p.Fc_neg)
        self._dF_neg = float(p.Fs_neg) - float(p.Fc_neg)
        self._inv_vs = 1.0 / float(p.vs)
        self._delta = float(p.stribeck_exponent)
        self._lugre_gain = float(p.lugre_gain)
        self._tau_max = float(p.tau_max)
        self._velocity_source = int(p.velocity_source)
        self._ramp = int(p.observer_discretization) == 2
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
        self._z_next = z_hat0
        self._filter_x = 0.0
        self._q_prev = 0.0
        self._h_prev = 0.0
        self._filter_started = False
        self._u_prev = 0.0
        self._ramp_gain = 0.0
        self._eso_state = None  # (q_hat, v_hat, d_hat) predicted for the next sample; None before the first
        self._eso_gain_step = 0.0  # the step [s] the gains below were computed for (0: none yet)
        self._eso_gain = (0.0, 0.0, 0.0)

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

    def _stribeck(self, v):
        """Controller's own Stribeck level g(v) [N.m]."""
        if v >= 0.0:
            return self._Fc_pos + self._dF_pos * math.exp(-(v * self._inv_vs) ** self._delta)
        return self._Fc_neg + self._dF_neg * math.exp(-(-v * self._inv_vs) ** self._delta)

    def step(self, h):
        """Sample the inputs at t, output tau for [t, t+h], advance the estimate to t+h.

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
        # A sum is finite only when every term is (a NaN or an inf term propagates).
        if not -math.inf < self.q_ref + self.qd_ref + self.qdd_ref + self.q + self.qd < math.inf:
            raise ValueError(self._non_finite_input())
        if not self._configured:
            self.reset()
        q = self.q
        # Internal state is computed into locals and committed at the end.
        filter_x, filter_started = self._filter_x, self._filter_started
        u_prev, ramp_gain, z_next = self._u_prev, self._ramp_gain, self._z_next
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

        e = self.q_ref - q
        r = self.qd_ref - v + self._lambda * e
        tau = self._J * self.qdd_ref + self._K * r
        mode = self._mode
        if mode == FUZZY_OBSERVER or mode == FUZZY_MODEL or mode == LUGRE_OBSERVER:
            # Observer z_hat' = a z_hat + u: fuzzy (a = alpha(v), u = v + L(v) r)
            # or LuGre (a = -sigma0 |v| / g(v), u = v + k r).
            if mode == LUGRE_OBSERVER:
                a = -self._sigma0 * abs(v) / self._stribeck(v)
                u = v + self._lugre_gain * r
            else:
                velocity = self._rule_velocity
                k = bisect_right(velocity, v) - 1
                if k < 0:
                    a = self._rule_alpha[0]
                    gain = self._rule_gain[0]
                elif k >= self._n - 1:
                    a = self._rule_alpha[-1]
                    gain = self._rule_gain[-1]
                else:
                    w = (v - velocity[k]) * self._inv_width[k]
                    a = self._rule_alpha[k] + w * self._alpha_slope[k]
                    gain = self._rule_gain[k] + w * self._gain_slope[k]
                u = v + gain * r
            z_hat = z_next
            if self._ramp:
                # Complete the previous step for an input linear between samples.
                z_hat += ramp_gain * (u - u_prev)
                u_prev = u
            x = a * h
            if x == 0.0:
                em1 = 0.0
                phi = h
            else:
                em1 = math.expm1(x)
                phi = em1 / a
            z_next = z_hat + em1 * z_hat + phi * u
            if self._ramp:
                # Compensate the model's mean friction over the hold interval.
                c2 = h * ramp_weight(x)
                ramp_gain = c2
                z_comp = (phi / h) * z_hat + c2 * u
                rate = (z_next - z_hat) / h
            else:
                ramp_gain = 0.0
                z_comp = z_hat
                rate = a * z_hat + u
            if mode == LUGRE_OBSERVER:
                friction = self._sigma0 * z_comp + self._sigma1 * rate + self._sigma2 * v
            else:
                friction = self._sigma0 * z_comp + self._d0 * v
        elif mode == STATIC_FEEDFORWARD:
            z_hat = z_next
            v_ref = self.qd_ref
            if v_ref > 0.0:
                friction = self._stribeck(v_ref) + self._sigma2 * v_ref
            elif v_ref < 0.0:
                friction = -self._stribeck(v_ref) + self._sigma2 * v_ref
            else:
                friction = 0.0
        else:  # mode 1
            z_hat = z_next
            friction = 0.0
        tau += friction
        if self._eso:
            tau -= eso_state[2]  # the lumped disturbance estimate d_hat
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
        # tau may be clipped to tau_max: the other outputs and the filter are checked too
        if not -math.inf < tau + z_next + z_hat + friction + e + v + filter_x < math.inf:
            raise FloatingPointError(
                f"the controller's torque or friction estimate overflows (tau = {tau!r} N.m, "
                f"z_hat = {z_hat!r} rad) at q = {q!r} rad, q_ref = {self.q_ref!r} rad: the inputs "
                f"or the gains are far out of scale")
        # Commit: nothing above changed the controller.
        self._filter_x, self._filter_started = filter_x, filter_started
        if self._velocity_source != 1:
            self._q_prev = q
            self._h_prev = h
        self._u_prev, self._ramp_gain, self._z_next = u_prev, ramp_gain, z_next
        if self._eso:
            self._eso_state, self._eso_gain, self._eso_gain_step = eso_next, eso_gain, h
        self.velocity = v
        self.tau = tau
        self.z_hat = z_hat
        self.friction_estimate = friction
        self.tracking_error = e

    # -- state --------------------------------------------------------------

    def get_state(self):
        """Everything needed to continue exactly, as a flat JSON-serializable tuple.

        Contains inputs, outputs and internal state (not the parameters, which
        the owner keeps; :meth:`set_state` re-reads them).
        """
        return (
            _STATE_VERSION,
            self.q_ref, self.qd_ref, self.qdd_ref, self.q, self.qd,
            self.tau, self.z_hat, self.friction_estimate, self.tracking_error, self.velocity,
            self._z_next, self._filter_x, self._q_prev, self._h_prev, int(self._filter_started),
            self._u_prev, self._ramp_gain,
            int(self._eso_state is not None), *(self._eso_state or (0.0, 0.0, 0.0)), self._eso_gain_step,
        )

    def set_state(self, state):
        """Restore a state from :meth:`get_state` (parameters are taken as they are now).

        Raises
        ------
        ValueError
            If ``state`` has the wrong length or version, or a parameter is invalid.
        """
        state = tuple(state)
        if len(state) != _STATE_LENGTH or state[0] != _STATE_VERSION:
            raise ValueError(f"not a FuzzyFrictionController state (version {_STATE_VERSION}, "
                             f"{_STATE_LENGTH} entries): {state!r}")
        self._configure()
        (self.q_ref, self.qd_ref, self.qdd_ref, self.q, self.qd,
         self.tau, self.z_hat, self.friction_estimate, self.tracking_error, self.velocity,
         self._z_next, self._filter_x, self._q_prev, self._h_prev) = (float(x) for x in state[1:15])
        self._filter_started = bool(state[15])
        self._u_prev, self._ramp_gain = float(state[16]), float(state[17])
        self._eso_state = tuple(float(x) for x in state[19:22]) if state[18] else None
        self._eso_gain_step = float(state[22])
        if self._eso and self._eso_gain_step > 0.0:
            self._eso_gain = disturbance.gains(self._eso_bandwidth, self._eso_gain_step, self._J)
