"""The joint as a stateful object: a thin shell around :mod:`plant.friction` and
:mod:`plant.integrator`, with the interface the FMU wrapper (``fmu_src``) expects.

Standard library only: this module runs inside the FMU.
"""
import copy
import math

from . import integrator
from .integrator import lugre_advance as _lugre_advance
from .friction import BRISTLE_RATES, static_friction
from .parameters import DAHL, GMS, LOCAL_TS, LUGRE, STATIC, JointParameters
from .sensing import STATE_LENGTH as _SENSING_LENGTH, Sensing

_STATE_VERSION = 3  # first entry of get_state(): layout version of the tuple
_STATE_HEAD = 13  # entries of get_state() before the GMS element forces

_FIRST_SUBSTEP = 1e-4  # first sub-step after reset [s]; the controller adapts it at once

# Largest communication step [s] a joint accepts: a servo loop samples at 1 kHz or so,
# and a step of seconds is a mistake (a time in ms given as s) rather than a request.
MAX_COMMUNICATION_STEP = 1.0
_INF = math.inf


class FrictionJoint:
    """One robot joint ``J q'' = tau + tau_load - F`` with a selectable friction law.

    Set the inputs ``tau`` and ``tau_load`` [N.m] (plain float attributes), call
    :meth:`step`; afterwards the outputs ``q``, ``qd``, ``qdd``, ``friction_torque``,
    ``bristle_state`` and ``q_measured`` belong to the end of the step.
    ``parameters`` (a :class:`JointParameters`) may be edited; changes take effect at
    the next :meth:`reset`.

    ``bristle_state`` is z [rad] for Dahl, LuGre and local TS, ``(sum F_i) / sigma0``
    [rad] for GMS (the displacement a single spring of stiffness sigma0 would need
    for the same elastic force), and 0 for the static law.

    Diagnostics (not FMU outputs): ``n_substeps`` and ``n_rejected``, the accepted and
    rejected internal sub-steps of the last :meth:`step`.
    """

    MAX_COMMUNICATION_STEP = MAX_COMMUNICATION_STEP  # [s], the largest step accepted
    INPUTS = (
        ("tau", "N.m", "Motor torque applied to the joint", 0.0),
        ("tau_load", "N.m", "External load torque", 0.0),
    )
    OUTPUTS = (
        ("q", "rad", "Joint position"),
        ("qd", "rad/s", "Joint velocity"),
        ("qdd", "rad/s2", "Joint acceleration with the inputs held"),
        ("friction_torque", "N.m", "Friction torque F (opposes motion; J qdd = tau + tau_load - F)"),
        ("bristle_state", "rad", "Bristle deflection z (GMS: sum of element forces / sigma0; 0 for the static law)"),
        ("q_measured", "rad", "Encoder reading: q plus position noise, quantized to encoder_resolution (nearest "
                              "multiple)"),
        ("qd_measured", "rad/s", "Velocity reading: qd plus velocity noise"),
    )

    def __init__(self, parameters: JointParameters | None = None):
        self.parameters = parameters if parameters is not None else JointParameters()
        self.tau = 0.0
        self.tau_load = 0.0
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Validate the parameters, set the state from q0, qd0, z0 and compute the outputs."""
        self.parameters.validate()
        # A private copy: edits of self.parameters take effect at the next reset only.
        p = self._p = copy.deepcopy(self.parameters)
        self._law = p.friction_model
        self._constants = integrator.bristle_constants(p)
        self._q = float(p.q0)
        self._v = float(p.qd0)
        self._z = float(p.z0)
        self._h_sub = _FIRST_SUBSTEP
        self._stribeck = None  # LuGre: the kernel's Stribeck term at the end of the last step
        self._sensing = Sensing(p.encoder_resolution, p.position_noise_std, p.velocity_noise_std, p.noise_seed)
        # Velocities where the bristle right-hand side bends (see integrator.bristle_advance).
        self._kinks = (tuple(p.ts_rule_velocity[:p.ts_n_rules]) if self._law == LOCAL_TS else (0.0,))
        # Hybrid laws.
        self._stuck = False
        self._direction = 0  # static law: side of the last motion (+1 / -1), 0 = none yet
        n = p.gms_n_elements
        self._forces = [0.0] * n
        self._slipping = [False] * n
        if self._law == STATIC:
            self._z = 0.0
            if self._v == 0.0:
                self._stuck = True
            self._direction = 1 if self._v > 0.0 else (-1 if self._v < 0.0 else 0)
        elif self._law == GMS:
            g0 = min(p.Fs_pos, p.Fs_neg)
            for i in range(n):
                limit = p.gms_fraction[i] * g0
                self._forces[i] = max(-limit, min(limit, p.gms_stiffness[i] * p.z0))
        self.n_substeps = 0
        self.n_rejected = 0
        self._update_outputs()
        self.q_measured, self.qd_measured = self._sensing.read(self._q, self._v)

    def get_state(self) -> tuple:
        """Everything needed to continue exactly, as a flat JSON-serializable tuple.

        Layout: layout version (2), friction_model, q [rad], qd [rad/s], z [rad],
        h_sub (next internal sub-step [s]), stuck (static law), direction (static law:
        +1 / -1 / 0), tau, tau_load [N.m], qdd [rad/s2] and friction_torque [N.m] as
        the last step left them (they depend on the inputs of that step, which the
        host may have changed since), n (GMS elements), the n element forces [N.m],
        the n element slipping flags, then the sensing state
        (:meth:`plant.sensing.Sensing.get_state`: the last readings and the noise
        generator). Only ints, floats and bools.
        """
        return ((_STATE_VERSION, self._law, self._q, self._v, self._z, self._h_sub, self._stuck,
                 self._direction, self.tau, self.tau_load, self.qdd, self.friction_torque, len(self._forces))
                + tuple(self._forces) + tuple(self._slipping) + self._sensing.get_state())

    def set_state(self, state: tuple) -> None:
        """Restore a state from :meth:`get_state` (same parameters), outputs included."""
        state = tuple(state)
        if len(state) < _STATE_HEAD or state[0] != _STATE_VERSION:
            raise ValueError(f"not a FrictionJoint state (version {_STATE_VERSION}): {state[:1]!r}")
        if state[1] != self._law:
            raise ValueError(f"state of friction_model {state[1]} given to a joint with friction_model {self._law}")
        n = int(state[_STATE_HEAD - 1])
        if len(state) != _STATE_HEAD + 2 * n + _SENSING_LENGTH or n != len(self._forces):
            raise ValueError(f"state has {n} GMS elements, the joint {len(self._forces)}")
        self._sensing.set_state(state[_STATE_HEAD + 2 * n:])  # first: it may refuse its part
        (_, _, q, v, z, h_sub, stuck, direction, tau, tau_load, qdd, friction, _) = state[:_STATE_HEAD]
        self._q, self._v, self._z, self._h_sub = float(q), float(v), float(z), float(h_sub)
        self._stuck, self._direction = bool(stuck), int(direction)
        self.tau, self.tau_load = float(tau), float(tau_load)
        self._forces = [float(x) for x in state[_STATE_HEAD:_STATE_HEAD + n]]
        self._slipping = [bool(x) for x in state[_STATE_HEAD + n:_STATE_HEAD + 2 * n]]
        self._update_outputs()
        self.qdd, self.friction_torque = float(qdd), float(friction)
        self.q_measured, self.qd_measured = self._sensing.q_measured, self._sensing.qd_measured

    # ------------------------------------------------------------------- step
    def step(self, h: float) -> None:
        """Advance from t to t + h with tau and tau_load held.

        Afterwards the outputs belong to t + h; qdd is the acceleration at t + h with
        the held inputs. A step is all or nothing: when it raises, the joint is left
        exactly as it was before the call.

        Parameters
        ----------
        h : float
            Communication step [s], 0 < h <= MAX_COMMUNICATION_STEP (internal
            sub-steps adapt).

        Raises
        ------
        ValueError
            If h or the inputs are out of range (not finite).
        FloatingPointError
            If the integration fails: the numbers overflow, or more than
            ``integrator.MAX_SUBSTEPS`` sub-steps are needed (a diverged loop).
        """
        if not 0.0 < h <= MAX_COMMUNICATION_STEP:
            raise ValueError(f"h = {h!r} is out of range: the communication step must be > 0 and "
                             f"<= {MAX_COMMUNICATION_STEP} s")
        tau_app = self.tau + self.tau_load
        if not -_INF < tau_app < _INF:
            raise ValueError(f"tau + tau_load = {tau_app!r} is out of range: the inputs must be finite")
        if self._law == LUGRE:
            q, v, z, h_sub, n_substeps, n_rejected, F, qdd, stribeck = _lugre_advance(
                self._q, self._v, self._z, self._h_sub, h, tau_app, self._constants, self._stribeck)
            if not -_INF < qdd < _INF:  # F is finite when qdd is
                raise FloatingPointError(f"the joint's acceleration overflows at v = {v!r} rad/s, "
                                         f"tau + tau_load = {tau_app!r} N.m")
            # Commit: nothing above changed the joint.
            self._q = self.q = q
            self._v = self.qd = v
            self._z = self.bristle_state = z
            self._h_sub = h_sub
            self._stribeck = stribeck
            self.n_substeps = n_substeps
            self.n_rejected = n_rejected
            self.qdd = qdd
            self.friction_torque = F
            self.q_measured, self.qd_measured = self._sensing.read(q, v)
            return
        saved = self.get_state()  # outputs included
        diagnostics = self.n_substeps, self.n_rejected
        try:
            if self._law in (DAHL, LOCAL_TS):
                (self._q, self._v, self._z, self._h_sub, self.n_substeps,
                 self.n_rejected, _, _) = integrator.bristle_advance(
                    self._q, self._v, self._z, self._h_sub, h, tau_app, BRISTLE_RATES[self._law], self._p,
                    self._kinks)
            elif self._law == STATIC:
                (self._q, self._v, self._stuck, self._direction, self._h_sub, self.n_substeps,
                 self.n_rejected) = integrator.static_advance(
                    self._q, self._v, self._stuck, self._direction, self._h_sub, h, tau_app, self._p)
            else:
                (self._q, self._v, self._h_sub, self.n_substeps,
                 self.n_rejected) = integrator.gms_advance(
                    self._q, self._v, self._forces, self._slipping, self._h_sub, h, tau_app, self._p)
            self._update_outputs()
            if not -math.inf < self.qdd < math.inf or not -math.inf < self.bristle_state < math.inf:
                raise FloatingPointError(f"the joint's acceleration overflows at v = {self._v!r} rad/s, "
                                         f"tau + tau_load = {tau_app!r} N.m")
        except ArithmeticError:
            self.set_state(saved)
            self.n_substeps, self.n_rejected = diagnostics
            raise
        self.q_measured, self.qd_measured = self._sensing.read(self._q, self._v)

    # ---------------------------------------------------------------- outputs
    def _friction_now(self, tau_app):
        """Friction torque [N.m] at the current state with the applied torque tau_app."""
        p = self._p
        v = self._v
        if self._law in BRISTLE_RATES:
            return BRISTLE_RATES[self._law](v, self._z, tau_app, p)[6]
        if self._law == STATIC:
            return static_friction(v, self._stuck, self._direction, tau_app, p)
        return math.fsum(self._forces) + p.sigma2 * v

    def _update_outputs(self):
        p = self._p
        tau_app = self.tau + self.tau_load
        F = self._friction_now(tau_app)
        self.q = self._q
        self.qd = self._v
        self.qdd = 0.0 if (self._law == STATIC and self._stuck) else (tau_app - F) / p.J
        self.friction_torque = F
        if self._law == GMS:
            self.bristle_state = math.fsum(self._forces) / p.sigma0
        elif self._law == STATIC:
            self.bristle_state = 0.0
        else:
            self.bristle_state = self._z
