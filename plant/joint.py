"""The joint as a stateful object: a thin shell around the friction laws of
:mod:`servo_cosim.plant.laws`, with the interface the FMU wrapper (``fmu_src``) expects.

Standard library only: this module runs inside the FMU.
"""
import copy
import math

from ..common.state import Field, StateLayout
from .laws import friction_law
from .parameters import JointParameters
from .sensing import STATE_LENGTH as _SENSING_LENGTH, Sensing

#: Layout version of :meth:`FrictionJoint.get_state` (4: each law saves its own fields).
STATE_VERSION = 4
#: The saved fields every law has before its own, as (field, joint attribute).
_COMMON_STATE = (
    ("q", "_q"),  # position [rad]
    ("qd", "_v"),  # velocity [rad/s]
    ("h_sub", "_h_sub"),  # next internal sub-step [s]
    ("tau", "tau"),  # inputs [N.m] and the outputs below as the last step left them: they
    ("tau_load", "tau_load"),  # depend on that step's inputs, which the host may have changed since
    ("qdd", "qdd"),  # [rad/s2]
    ("friction_torque", "friction_torque"),  # [N.m]
)

_STEP_ATTRIBUTES = ("_q", "_v", "_h_sub", "n_substeps", "n_rejected",
                    "q", "qd", "qdd", "friction_torque", "bristle_state")

_FIRST_SUBSTEP = 1e-4  # first sub-step after reset [s]; the controller adapts it at once

# Largest communication step [s] a joint accepts: a servo loop samples at 1 kHz or so,
# and a step of seconds is a mistake (a time in ms given as s) rather than a request.
MAX_COMMUNICATION_STEP = 1.0
_INF = math.inf


def state_layout(p):
    """The layout of a joint's saved state with parameters ``p``.

    ``friction_model``, the common fields (q [rad], qd [rad/s], h_sub [s], tau,
    tau_load [N.m], qdd [rad/s2], friction_torque [N.m]), the law's own fields
    (``FrictionLaw.state``: z [rad]; stuck and direction; the GMS element forces [N.m]
    and slipping flags) and ``sensing`` (:meth:`servo_cosim.plant.sensing.Sensing.get_state`: the
    last readings and the noise generator).
    """
    fields = ((Field("friction_model", int),) + tuple(Field(name) for name, _ in _COMMON_STATE)
              + friction_law(p.friction_model).state_fields(p) + (Field("sensing", None, _SENSING_LENGTH),))
    return StateLayout("FrictionJoint", STATE_VERSION, fields)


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
        law = self._law = friction_law(p.friction_model)
        self._law_step = law.step  # looked up once: the step is the plant's cost
        # What law.advance and the outputs change, put back when a step fails half-way.
        self._step_attributes = (_STEP_ATTRIBUTES + tuple("_" + f.name for f in law.state))
        self._layout = state_layout(p)
        self._q = float(p.q0)
        self._v = float(p.qd0)
        self._h_sub = _FIRST_SUBSTEP
        self._sensing = Sensing(p.encoder_resolution, p.position_noise_std, p.velocity_noise_std, p.noise_seed)
        law.start(self, p)
        self.n_substeps = 0
        self.n_rejected = 0
        self._update_outputs()
        self.q_measured, self.qd_measured = self._sensing.read(self._q, self._v)

    def get_state(self) -> tuple:
        """Everything needed to continue exactly, as a flat JSON-serializable tuple.

        The fields of :func:`state_layout` behind its version :data:`STATE_VERSION`:
        only ints, floats and bools.
        """
        values = {name: getattr(self, attribute) for name, attribute in _COMMON_STATE}
        values.update({f.name: getattr(self, "_" + f.name) for f in self._law.state})
        values["friction_model"] = self._law.number
        values["sensing"] = self._sensing.get_state()
        return self._layout.pack(values)

    def state_by_name(self) -> dict:
        """:meth:`get_state` as ``{field: value}`` (list fields as lists), for reading it."""
        return self._layout.unpack(self.get_state())

    def set_state(self, state: tuple) -> None:
        """Restore a state from :meth:`get_state` (same parameters), outputs included.

        Raises
        ------
        ValueError
            Naming the problem (another layout version or friction law, another
            number of entries, an entry of the wrong kind); the joint is unchanged.
        """
        values = self._layout.unpack(state, expect={"friction_model": self._law.number})
        self._sensing.set_state(values["sensing"])  # first: it may refuse its part
        for name, attribute in _COMMON_STATE:
            setattr(self, attribute, values[name])
        for f in self._law.state:
            setattr(self, "_" + f.name, values[f.name])
        self._update_outputs()
        self.qdd, self.friction_torque = values["qdd"], values["friction_torque"]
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
        law_step = self._law_step
        if law_step is not None:  # a whole step that leaves the joint unchanged when it raises
            law_step(self, h, tau_app)
        else:
            saved = self._values_a_step_changes()
            try:
                self._law.advance(self, h, tau_app)
                self._update_outputs()
                if not -_INF < self.qdd < _INF or not -_INF < self.bristle_state < _INF:
                    raise FloatingPointError(f"the joint's acceleration overflows at v = {self._v!r} rad/s, "
                                             f"tau + tau_load = {tau_app!r} N.m")
            except ArithmeticError:
                for attribute, value in zip(self._step_attributes, saved):
                    setattr(self, attribute, value)
                raise
        self.q_measured, self.qd_measured = self._sensing.read(self._q, self._v)

    def _values_a_step_changes(self):
        """The values of :attr:`_step_attributes` (lists copied), to put back after a failed step.

        The sensing is read after a step has succeeded, so it is not among them.
        """
        return [list(value) if isinstance(value, list) else value
                for value in map(self.__getattribute__, self._step_attributes)]

    # ---------------------------------------------------------------- outputs
    def _update_outputs(self):
        law = self._law
        tau_app = self.tau + self.tau_load
        F = law.friction(self, tau_app)
        self.q = self._q
        self.qd = self._v
        self.qdd = 0.0 if law.held(self) else (tau_app - F) / self._p.J
        self.friction_torque = F
        self.bristle_state = law.bristle_state(self)
