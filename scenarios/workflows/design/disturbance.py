"""The disturbance observer in the sampled loop: its poles over the rule range and its bandwidth.

``sampled_eso_loop_matrix`` extends the local loop of
:func:`servo_cosim.scenarios.workflows.design.stability.sampled_loop_matrix` with the states of the
extended-state observer (:mod:`servo_cosim.controller.disturbance`); ``eso_check`` reports its damping,
its decay rate and its inertia margin over the rule range; ``choose_bandwidth`` runs the
paper experiment at a given encoder resolution for a list of bandwidths and picks one by the
stated trade-off between tracking error and torque roughness. The method:
``docs/method.md#the-disturbance-observer-in-the-sampled-loop``.
"""
from dataclasses import dataclass

import numpy as np

from servo_cosim.controller import disturbance
from servo_cosim.scenarios.workflows.design.stability import schedule_grid

__all__ = ["sampled_eso_loop_matrix", "eso_check", "inertia_margin", "BandwidthChoice", "choose_bandwidth"]

# State of the sampled loop: plant z, q, v; fuzzy observer z_hat; disturbance observer q_hat, v_hat, d_hat
# (the latter four as predicted for the sample).
_Z, _Q, _V, _ZHAT, _QHAT, _VHAT, _DHAT = range(7)


def sampled_eso_loop_matrix(alpha, L, p, h, bandwidth, velocity_source=3, inertia_ratio=1.0):
    """One-sample transition matrix of the local loop with the disturbance observer.

    Plant: the local model at frozen ``alpha`` (``z' = alpha z + v``, ``J_true v' = tau -
    sigma0 z - d0 v``, ``J_true = inertia_ratio J``), torque held over the sample. Controller,
    as :mod:`servo_cosim.controller.core` runs it with the reference at rest: the observer corrected with
    ``q`` (gains of :func:`servo_cosim.controller.disturbance.gains`), the velocity ``v`` (source 1) or
    ``v_hat`` (source 3), ``r = -v - lambda q``, ``tau = K r + sigma0 z_hat + d0 v - d_hat``,
    the exact fuzzy-observer update and the observer's prediction with ``tau``.

    Parameters
    ----------
    alpha, L : array
        Pole [1/s] and gain [1] (broadcast).
    p : ControllerParameters
        ``J, K, lambda_, sigma0, d0`` of the controller's model.
    h : float
        Sample period [s].
    bandwidth : float
        Observer bandwidth [rad/s].
    velocity_source : int
        1 (measured velocity) or 3 (the observer's ``v_hat``).
    inertia_ratio : float
        True inertia over the model's ``J`` [1].

    Returns
    -------
    numpy.ndarray
        Shape ``broadcast.shape + (7, 7)``, state ``[z, q, v, z_hat, q_hat, v_hat, d_hat]``.
    """
    from scipy.linalg import expm

    alpha, L = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(L, float))
    shape = alpha.shape
    a, gain = alpha.ravel(), L.ravel()
    m = a.size
    J, J_true = p.J, p.J * inertia_ratio
    l_q, l_v, l_d = disturbance.gains(bandwidth, h, J)
    eye = np.broadcast_to(np.eye(7), (m, 7, 7))
    # The corrected observer state as rows over the loop state.
    innovation = eye[:, _Q] - eye[:, _QHAT]
    q_hat = eye[:, _QHAT] + l_q * innovation
    v_hat = eye[:, _VHAT] + l_v * innovation
    d_hat = eye[:, _DHAT] + l_d * innovation
    v = v_hat if velocity_source == 3 else eye[:, _V]
    r = -v - p.lambda_ * eye[:, _Q]
    friction = p.sigma0 * eye[:, _ZHAT] + p.d0 * v
    tau = p.K * r + friction - d_hat
    decay = np.exp(a * h)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        phi = np.where(a == 0.0, h, np.expm1(a * h) / np.where(a == 0.0, 1.0, a))[:, None]
    augmented = np.zeros((m, 4, 4))
    augmented[:, 0, 0], augmented[:, 0, 2] = a, 1.0
    augmented[:, 1, 2] = 1.0
    augmented[:, 2, 0], augmented[:, 2, 2], augmented[:, 2, 3] = -p.sigma0 / J_true, -p.d0 / J_true, 1.0 / J_true
    E = expm(augmented * h)
    Ad, Bd = E[:, :3, :3], E[:, :3, 3]
    M = np.zeros((m, 7, 7))
    M[:, :3, :3] = Ad
    M[:, :3, :] += Bd[:, :, None] * tau[:, None, :]
    M[:, _ZHAT] = decay * eye[:, _ZHAT] + phi * (v + gain[:, None] * r)
    acceleration = (tau - friction + d_hat) / J
    M[:, _QHAT] = q_hat + h * v_hat + 0.5 * h * h * acceleration
    M[:, _VHAT] = v_hat + h * acceleration
    M[:, _DHAT] = d_hat
    return M.reshape(shape + (7, 7))


def _loop_poles(alpha, L, p, h, bandwidth, velocity_source, inertia_ratio=1.0):
    """Eigenvalues of the sampled loop without its structural modes (see :func:`eso_check`)."""
    poles = np.linalg.eigvals(sampled_eso_loop_matrix(alpha, L, p, h, bandwidth, velocity_source, inertia_ratio))
    at_zero = np.asarray(alpha) == 0.0
    if at_zero.any():
        # At alpha = 0: z - q is constant whatever the controller does, and shifting z_hat by c and
        # d_hat by sigma0 c changes no torque (the unobservable split): two eigenvalues at 1.
        rows = poles[at_zero]
        for _ in range(2):
            drop = np.argmin(np.abs(rows - 1.0), axis=-1)
            rows[np.arange(rows.shape[0]), drop] = 0.0
        poles[at_zero] = rows
    return poles


def _measures(poles, h):
    """``(largest modulus, smallest damping, slowest decay rate [1/s])`` per row of z-plane poles."""
    modulus = np.abs(poles)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(modulus > 0.0, np.log(np.where(modulus > 0.0, poles, 1.0)) / h, -np.inf)
        damping = np.where(np.isfinite(s.real), -s.real / np.abs(s), 1.0)
    rate = np.where(np.isfinite(s.real), -s.real, np.inf)
    return modulus.max(axis=-1), damping.min(axis=-1), rate.min(axis=-1)


def eso_check(p, gains, h, bandwidth, velocity_source=3, points_per_interval=100):
    """The sampled loop with the disturbance observer over the rule range (blended ``alpha(v), L(v)``).

    Returns
    -------
    dict
        ``stable``; ``max_modulus`` and ``v_max_modulus``; ``min_damping`` (of the
        equivalent ``s = ln(z) / h``) and ``v_min_damping``; ``slowest_rate`` [1/s] and
        ``v_slowest``; ``inertia_margin``: :func:`inertia_margin`. Near ``v = 0`` the
        slowest mode is the friction model's own ``exp(alpha h)``, with which the split
        between ``z_hat`` and ``d_hat`` decays (at ``v = 0`` it does not: left out there).
    """
    v, alpha, L, _ = schedule_grid(p, gains, points_per_interval)
    largest, damping, rate = _measures(_loop_poles(alpha, L, p, h, bandwidth, velocity_source), h)
    k_m, k_d, k_r = int(np.argmax(largest)), int(np.argmin(damping)), int(np.argmin(rate))
    return {"stable": bool(largest.max() < 1.0), "max_modulus": float(largest[k_m]), "v_max_modulus": float(v[k_m]),
            "min_damping": float(damping[k_d]), "v_min_damping": float(v[k_d]),
            "slowest_rate": float(rate[k_r]), "v_slowest": float(v[k_r]),
            "inertia_margin": inertia_margin(p, gains, h, bandwidth, velocity_source)}


def inertia_margin(p, gains, h, bandwidth, velocity_source=3, points_per_interval=9, span=100.0):
    """The range of true inertia over the model's ``J`` for which the sampled loop stays stable.

    An inertia error scales the plant's response to the torque: it is the loop's gain
    margin. Bisection on ``log(ratio)`` below and above 1, on a coarse velocity grid.

    Returns
    -------
    tuple of float
        ``(lowest, highest)`` ratio [1]; ``span`` or ``1 / span`` where no bound is found
        within it, NaN when the nominal loop is itself unstable.
    """
    _, alpha, L, _ = schedule_grid(p, gains, points_per_interval)

    def stable(ratio):
        return bool(np.abs(_loop_poles(alpha, L, p, h, bandwidth, velocity_source, ratio)).max() < 1.0)

    if not stable(1.0):
        return (float("nan"), float("nan"))
    bounds = []
    for far in (1.0 / span, span):
        if stable(far):
            bounds.append(far)
            continue
        inside, outside = 0.0, float(np.log(far))
        for _ in range(16):  # 2^-16 of log(span): the bound to 1e-4 relative
            mid = 0.5 * (inside + outside)
            if stable(float(np.exp(mid))):
                inside = mid
            else:
                outside = mid
        bounds.append(float(np.exp(inside)))
    return tuple(bounds)


@dataclass
class BandwidthChoice:
    """The stated trade-off of the bandwidth choice (docs/method.md#choosing-the-bandwidth).

    Attributes
    ----------
    candidates : tuple of float
        Bandwidths tried [rad/s].
    encoder_resolution : float
        Encoder count [rad] of the runs (velocity from the observer, ``velocity_source = 3``).
    max_roughness : float
        Largest acceptable torque roughness [N.m] (RMS of the torque about its 20 ms mean).
    stop : float
        Length of each run of the paper experiment [s].
    """

    candidates: tuple = (50.0, 100.0, 200.0, 400.0, 800.0)
    encoder_resolution: float = 2.0 * np.pi / 2 ** 12
    max_roughness: float = 0.03
    stop: float = 100.0

    def check(self):
        """Raise ValueError naming the first setting out of range."""
        if not self.candidates or not all(b > 0.0 for b in self.candidates):
            raise ValueError(f"bandwidth candidates {list(self.candidates)!r}: expected values > 0 rad/s")
        if not self.encoder_resolution >= 0.0:
            raise ValueError(f"encoder_resolution = {self.encoder_resolution!r}: expected >= 0 rad")
        for name in ("max_roughness", "stop"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} = {getattr(self, name)!r}: expected > 0")


def choose_bandwidth(results, choice, stable):
    """The bandwidth with the smallest RMS error among the stable ones within the roughness bound.

    Parameters
    ----------
    results : dict
        ``{bandwidth: {"rms_error": [rad], "torque_roughness": [N.m]}}``.
    choice : BandwidthChoice
    stable : dict
        ``{bandwidth: bool}``, the sampled-loop check of each.

    Returns
    -------
    float or None
        None when no candidate meets the bound.
    """
    admissible = [b for b in choice.candidates
                  if stable[b] and results[b]["torque_roughness"] <= choice.max_roughness]
    if not admissible:
        return None
    return min(admissible, key=lambda b: results[b]["rms_error"])
