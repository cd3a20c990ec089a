"""``servo-cosim design``: local-stability design of the observer gains (method.md section 3; paper section 3).

With the plant equal to the local friction model at a frozen velocity ``v``
the error state ``E = [z_tilde, e, e']`` obeys ``E' = A E``,

    A = [[alpha, -lambda L, -L], [0, 0, 1], [sigma0/J, -K lambda/J, -K/J]]

(:func:`controller.stability.error_dynamics_matrix`). At rule ``i`` it is
``A_i = A(alpha_i, L_i)``; between rules ``i`` and ``i+1`` the loop runs with
the blended pole and gain, ``A(alpha(v), L(v))`` (both interpolated; the
matrix the controller actually realises), and the paper's eq. 12 writes
``A_{i/i+1} = A(alpha_i, mu_i L_i + mu_{i+1} L_{i+1})`` (one rule's pole with
the blended gain): both are checked.

Routh-Hurwitz on ``p(s) = s^3 + a2 s^2 + a1 s + a0`` gives, for ``alpha <= 0``
and ``lambda < K/J``, stability exactly when

    L > L_min(alpha) = max(alpha K / sigma0,
                           -(k^2 lambda - alpha k^2 + alpha^2 k) / (s0 (k - alpha - lambda)))

with ``k = K/J``, ``s0 = sigma0/J``: every ``L > 0`` stabilizes every rule,
``L = 0`` leaves the rule at ``v = 0`` marginal, and the paper's positive-sign
gains (``L = -l``) are unstable at ``v = 0``. :func:`stability_boundary` finds
the boundary from the eigenvalues (not from this formula), so the two can
be compared.

Gain chooser (:func:`choose_schedule`)
--------------------------------------
The damping-maximizing schedule is no design at all here: on every rule with
``alpha_i < 0`` the damping is largest (1) at ``L_i = 0``, so maximizing the
minimum damping subject to a minimum decay rate gives ``L = 0`` everywhere
except at ``v = 0`` and throws the observer's correction of the model error
away (measured on the paper's experiment: RMS error 2.3e-3 rad against
1.26e-3 with the controller's default gains). The injection ``L r`` is what
corrects the error of a 7-rule model in the Stribeck region, and it helps in
proportion to its size, so the chooser takes **each gain as large as the
local-stability criteria allow** (criterion ``"max-gain"``, the default):

1. damping: every pole of ``A(alpha(v), L(v))`` has damping
   ``-Re(s)/|s| >= min_damping`` (default 0.6);
2. convergence: the slowest pole decays at ``-max Re(s) >= min_rate``
   (default 10 1/s);
3. bandwidth: the two slowest poles (by modulus) have ``|s| <= bandwidth /
   sample_period`` (default 0.5 / 1 ms = 500 rad/s). The fastest pole is the
   friction model's own (it tends to ``alpha``, up to 6.5e4 1/s, and the
   controller's exact exponential update handles it); the other two are the
   tracking loop, and a continuous-time design of a loop sampled at ``h``
   only holds well below the Nyquist rate. Without this bound the frozen
   analysis would allow any gain at the fast rules (there ``L`` adds
   ``sigma0 L / |alpha|`` to ``K`` and the damping stays 1), while the
   sampled loop does not (a sampled-data check of the local loop at 1 ms,
   zero-order hold and exact observer update, loses stability between
   ``L = 5`` and ``L = 20`` at ``alpha = -13067`` 1/s, the +0.2 rad/s rule).

on a fine velocity grid (``points_per_interval`` per rule interval, rules
included). The rules are set in order of increasing ``|alpha_i|`` (v = 0 first,
then the slowest neighbours outwards): each gets the largest gain on a
logarithmic scan refined by bisection for which it and the intervals to its
already-set neighbours meet the criteria. The issue's example criterion,
``"max-damping"`` (largest minimum damping subject to 2 and 3), is
available for comparison.

Given schedules
---------------
A parameter file that already has ``rule_gain`` (a designed file, or one
edited by hand), or ``--gains``, is a *given* schedule: design checks it on
the same grid and refuses it (exit status 2, the message names the unstable
rules and velocity ranges) when any pole is in the closed right half plane
anywhere; a stable one is reported and written back (``--choose`` chooses a
new schedule anyway and reports the given one beside it). A file from
``servo-cosim identify`` has no ``rule_gain``, so design chooses.

Output: ``<out>/designed.toml`` (a copy of the parameter file with
``rule_gain`` set and a ``[design]`` table), ``<out>/damping_low_velocity.png``
(the paper's Fig. 4), ``<out>/damping_high_velocity.png`` (Fig. 5) and
``<out>/schedule.png`` (damping and decay rate over ``v``).
"""
import argparse
from dataclasses import dataclass, fields
import datetime
from pathlib import Path
import sys

import numpy as np

from controller.fuzzy import PAPER_RULE_VELOCITY
from controller.parameters import DEFAULT_RULE_GAIN, MAX_RULES, ControllerParameters
from controller.stability import error_dynamics_matrix, schedule_report

from controller.parameter_file import CONTROLLER_TABLE, load_parameter_file, read_parameter_file

from scenarios.engine.fmus import load_system
from scenarios.engine.master import simulate
from scenarios.output.metrics import run_metrics
from scenarios.output.results import check_output_folder, save_figure
from scenarios.spec.errors import ScenarioError
from scenarios.spec.scenario import load
from scenarios.workflows.identify import CONTROLLER_COMMENTS, write_parameter_file

__all__ = [
    "PAPER_SIGN_GAIN",
    "DesignSettings",
    "model_from_file",
    "error_poles_grid",
    "pole_measures",
    "stability_boundary",
    "schedule_grid",
    "check_schedule",
    "sampled_loop_matrix",
    "sampled_check",
    "choose_schedule",
    "plot_damping_maps",
    "plot_schedule",
    "add_arguments",
    "run",
]

#: The paper's Appendix A column "K_i" (its observer gains l_i, "-l r" sign) at
#: its rule velocities; as injection gains of method.md's sign, ``L_i = -l_i``.
PAPER_SIGN_GAIN = (0.0, 0.1, 0.05, 0.01, 0.05, 0.1, 0.0)

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
CRITERIA = ("max-gain", "max-damping")


@dataclass
class DesignSettings:
    """Criteria of the gain design (see the module documentation).

    Attributes
    ----------
    min_damping : float
        Smallest admissible damping ``-Re(s)/|s|`` of any error pole [1].
    min_rate : float
        Smallest admissible decay rate of the slowest error pole [1/s].
    sample_period : float
        Controller sample period ``h`` [s].
    bandwidth : float
        Bound on ``|s| h`` of the two slowest error poles [1].
    max_gain : float
        Largest gain the chooser considers [1].
    points_per_interval : int
        Velocity grid points per rule interval, end points included.
    criterion : str
        ``"max-gain"`` or ``"max-damping"``.
    """

    min_damping: float = 0.6
    min_rate: float = 10.0
    sample_period: float = 1e-3
    bandwidth: float = 0.5
    max_gain: float = 100.0
    points_per_interval: int = 2000
    criterion: str = "max-gain"

    @property
    def max_modulus(self):
        """Bound on the modulus of the two slowest poles [rad/s]."""
        return self.bandwidth / self.sample_period

    def check(self):
        """Raise ValueError naming the first setting out of range."""
        if not 0.0 <= self.min_damping < 1.0:
            raise ValueError(f"min_damping = {self.min_damping!r}: expected 0 <= value < 1")
        for name in ("min_rate", "sample_period", "bandwidth", "max_gain"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} = {getattr(self, name)!r}: expected > 0")
        if not self.points_per_interval >= 2:
            raise ValueError(f"points_per_interval = {self.points_per_interval!r}: expected >= 2")
        if self.criterion not in CRITERIA:
            raise ValueError(f"criterion = {self.criterion!r}: expected one of {', '.join(CRITERIA)}")


# -- the model ---------------------------------------------------------------------------------

def model_from_file(path):
    """Controller parameters from a parameter file's ``[controller]`` table.

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    parameters : ControllerParameters
        Defaults for what the file does not set; arrays padded to 15 entries.
    has_gains : bool
        The file sets ``rule_gain`` (a given schedule).

    Raises
    ------
    ValueError
        Unreadable file, unknown key, or invalid parameters.
    """
    table = read_parameter_file(path)[CONTROLLER_TABLE]
    p = ControllerParameters()
    names = {f.name.rstrip("_"): f.name for f in fields(p)}
    for key, value in table.items():
        if key not in names:
            raise ValueError(f"{path}: [{CONTROLLER_TABLE}] has an unknown parameter '{key}'")
        if isinstance(value, list):
            if len(value) > MAX_RULES:
                raise ValueError(f"{path}: [{CONTROLLER_TABLE}] {key} has {len(value)} entries; at most {MAX_RULES}")
            current = list(getattr(p, names[key]))
            current[:len(value)] = [float(x) for x in value]
            value = current
        setattr(p, names[key], value)
    n = int(p.n_rules)
    if "rule_gain" not in table:
        p.rule_gain = [0.0] * MAX_RULES
    for name in ("rule_velocity", "rule_alpha", "rule_gain"):
        if name in table and len(table[name]) < n:
            raise ValueError(f"{path}: [{CONTROLLER_TABLE}] {name} has {len(table[name])} entries; "
                             f"n_rules = {n} needs {n}")
    try:
        p.validate()
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None
    return p, "rule_gain" in table


def _rules(p):
    n = int(p.n_rules)
    return np.array(p.rule_velocity[:n], float), np.array(p.rule_alpha[:n], float)


# -- poles on grids ----------------------------------------------------------------------------

def error_poles_grid(alpha, L, p):
    """Eigenvalues of ``A(alpha, L)`` for arrays of ``alpha`` [1/s] and ``L`` [1] (broadcast).

    The matrices come from :func:`controller.stability.error_dynamics_matrix`
    (with array entries) and are solved in one batched ``numpy.linalg.eigvals``.

    Returns
    -------
    numpy.ndarray
        Complex, shape ``broadcast(alpha, L).shape + (3,)``, sorted by modulus.
    """
    alpha, L = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(L, float))
    rows = error_dynamics_matrix(alpha, L, p.J, p.K, p.lambda_, p.sigma0)
    A = np.stack([np.stack([np.broadcast_to(np.asarray(x, float), alpha.shape) for x in row], -1)
                  for row in rows], -2)
    poles = np.linalg.eigvals(A)
    order = np.argsort(np.abs(poles), axis=-1)
    return np.take_along_axis(poles, order, axis=-1)


def pole_measures(poles):
    """Design measures of pole triples (last axis).

    Returns
    -------
    dict of numpy.ndarray
        ``min_damping`` (smallest ``-Re/|s|``, 0 for a pole at 0),
        ``rate`` (``-max Re`` [1/s]), ``loop_modulus`` (modulus of the
        second-smallest pole [rad/s]: the two slowest are the tracking loop),
        ``real_pole`` (the real pole with the largest real part [1/s]: a
        cubic has at least one), ``pair_damping``
        (damping of the complex pair, NaN when the three poles are real),
        ``max_real`` (largest real part [1/s]).
    """
    modulus = np.abs(poles)
    with np.errstate(invalid="ignore", divide="ignore"):
        damping = np.where(modulus > 0.0, -poles.real / np.where(modulus > 0, modulus, 1.0), 0.0)
    scale = np.maximum(modulus.max(axis=-1, keepdims=True), 1e-300)
    is_real = np.abs(poles.imag) <= 1e-9 * scale
    dominant_real = np.where(is_real, poles.real, -np.inf).max(axis=-1)
    has_pair = ~is_real.all(axis=-1)
    pair = np.where(is_real, np.inf, damping).min(axis=-1)
    return {
        "min_damping": damping.min(axis=-1),
        "rate": -poles.real.max(axis=-1),
        "loop_modulus": modulus[..., 1],
        "real_pole": dominant_real,
        "pair_damping": np.where(has_pair, pair, np.nan),
        "max_real": poles.real.max(axis=-1),
    }


def stability_boundary(alpha, p, gain_range=(-1e3, 1e3), tolerance=1e-12):
    """Smallest stabilizing gain ``L_min(alpha)`` found from the eigenvalues by bisection.

    ``A(alpha, L)`` is asymptotically stable exactly for ``L > L_min`` (for
    ``alpha <= 0``, ``lambda < K/J``: stability is monotone in ``L``, which the
    bisection relies on and checks at the ends of ``gain_range``).

    Parameters
    ----------
    alpha : array
        Local model poles [1/s], <= 0.
    p : ControllerParameters
    gain_range : (float, float)
        Bracket of the search [1].
    tolerance : float
        Relative width of the final bracket.

    Returns
    -------
    numpy.ndarray
        ``L_min`` [1] per ``alpha``.
    """
    alpha = np.atleast_1d(np.asarray(alpha, float))
    lo = np.full(alpha.shape, float(gain_range[0]))
    hi = np.full(alpha.shape, float(gain_range[1]))

    def stable(L):
        return pole_measures(error_poles_grid(alpha, L, p))["max_real"] < 0.0

    if stable(lo).any() or not stable(hi).all():
        raise ValueError(f"the stability boundary is not inside the gain range {gain_range}")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        ok = stable(mid)
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid)
        if np.all(hi - lo <= tolerance * np.maximum(1e-6, np.abs(hi))):
            break
    return 0.5 * (lo + hi)


# -- checking a schedule -----------------------------------------------------------------------

def schedule_grid(p, gains, points_per_interval):
    """Velocities of the fine check grid and the blended ``alpha(v)``, ``L(v)`` on it.

    Returns
    -------
    v, alpha, L, interval : numpy.ndarray
        Velocity [rad/s], blended pole [1/s] and gain [1], and the index of
        the left rule of each point's interval (rule velocities included once).
    """
    velocity, alphas = _rules(p)
    gains = np.asarray(gains, float)[:velocity.size]
    parts, owner = [], []
    for i in range(velocity.size - 1):
        v = np.linspace(velocity[i], velocity[i + 1], points_per_interval)
        if i:
            v = v[1:]
        parts.append(v)
        owner.append(np.full(v.size, i))
    v = np.concatenate(parts)
    return v, np.interp(v, velocity, alphas), np.interp(v, velocity, gains), np.concatenate(owner)


def _unstable_ranges(v, unstable):
    """Contiguous velocity ranges ``[(v_start, v_end), ...]`` where ``unstable`` is True."""
    ranges = []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(unstable, int), [0]])))
    for start, stop in zip(edges[::2], edges[1::2]):
        ranges.append((float(v[start]), float(v[stop - 1])))
    return ranges


def check_schedule(p, gains, settings):
    """Frozen-velocity check of a gain schedule on the fine grid, both pairings.

    Parameters
    ----------
    p : ControllerParameters
        The model (``J, K, lambda_, sigma0``, rules).
    gains : sequence of float
        ``L_i`` [1], one per rule.
    settings : DesignSettings

    Returns
    -------
    dict
        ``stable`` (bool), ``unstable_rules`` (list of ``(v_i, L_i, max Re s)``),
        ``unstable_ranges`` (velocity ranges of the blended grid with a pole
        in the closed right half plane), ``min_damping`` and its velocity
        ``v_min_damping``, ``slowest_rate`` and ``v_slowest``, the largest
        ``loop_modulus`` and ``v_loop_modulus``, ``meets_criteria`` (damping,
        rate and bandwidth), ``per_rule`` (list of dicts), ``eq12`` (the same
        worst values for the paper's eq.-12 pairings), and ``report`` /
        ``report_eq12``: :func:`controller.stability.schedule_report` on the same grid.
    """
    velocity, alphas = _rules(p)
    gains = [float(x) for x in gains][:velocity.size]
    v, alpha_v, L_v, owner = schedule_grid(p, gains, settings.points_per_interval)
    blended = pole_measures(error_poles_grid(alpha_v, L_v, p))
    left = pole_measures(error_poles_grid(alphas[owner], L_v, p))
    right = pole_measures(error_poles_grid(alphas[owner + 1], L_v, p))
    rule = pole_measures(error_poles_grid(alphas, np.array(gains), p))

    def worst(measures, grid):
        k_d, k_r, k_m = np.argmin(measures["min_damping"]), np.argmin(measures["rate"]), \
            np.argmax(measures["loop_modulus"])
        return {"min_damping": float(measures["min_damping"][k_d]), "v_min_damping": float(grid[k_d]),
                "slowest_rate": float(measures["rate"][k_r]), "v_slowest": float(grid[k_r]),
                "loop_modulus": float(measures["loop_modulus"][k_m]), "v_loop_modulus": float(grid[k_m])}

    result = worst(blended, v)
    unstable = blended["max_real"] >= 0.0
    eq12 = {key: None for key in ("min_damping", "v_min_damping", "slowest_rate", "v_slowest")}
    both = {k: np.concatenate([left[k], right[k]]) for k in left}
    eq12.update({k: x for k, x in worst(both, np.concatenate([v, v])).items()
                 if k in ("min_damping", "v_min_damping", "slowest_rate", "v_slowest")})
    eq12["stable"] = bool((both["max_real"] < 0.0).all())
    result.update({
        "stable": bool(not unstable.any()),
        "unstable_rules": [(float(velocity[i]), gains[i], float(rule["max_real"][i]))
                           for i in range(velocity.size) if rule["max_real"][i] >= 0.0],
        "unstable_ranges": _unstable_ranges(v, unstable),
        "meets_criteria": bool(result["min_damping"] >= settings.min_damping - 1e-12
                               and result["slowest_rate"] >= settings.min_rate - 1e-9
                               and result["loop_modulus"] <= settings.max_modulus * (1 + 1e-12)),
        "per_rule": [{"v": float(velocity[i]), "alpha": float(alphas[i]), "L": gains[i],
                      "min_damping": float(rule["min_damping"][i]), "rate": float(rule["rate"][i]),
                      "loop_modulus": float(rule["loop_modulus"][i])} for i in range(velocity.size)],
        "eq12": eq12,
    })
    checked = _with_gains(p, gains)
    result["report"] = schedule_report(checked, points_per_interval=min(settings.points_per_interval, 400), mode=3)
    result["report_eq12"] = schedule_report(checked, points_per_interval=min(settings.points_per_interval, 400),
                                            mode=3, paper_eq12=True)
    return result


def sampled_loop_matrix(alpha, L, p, h):
    """One-sample transition matrix of the local loop as the controller runs it.

    Plant: the local model at frozen ``alpha`` (``z' = alpha z + v``,
    ``J v' = tau - sigma0 z - d0 v``) with the torque held over the sample;
    controller: ``tau = K r + sigma0 z_hat + d0 v`` from the samples and the
    exact observer update ``z_hat+ = exp(alpha h) z_hat + (exp(alpha h) - 1)/alpha
    (v + L r)`` (method.md section 3), reference at rest. State ``[z, q, v, z_hat]``.

    Parameters
    ----------
    alpha, L : array
        Pole [1/s] and gain [1] (broadcast).
    p : ControllerParameters
    h : float
        Sample period [s].

    Returns
    -------
    numpy.ndarray
        Shape ``broadcast.shape + (4, 4)``.
    """
    from scipy.linalg import expm

    alpha, L = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(L, float))
    shape = alpha.shape
    a, gain = alpha.ravel(), L.ravel()
    augmented = np.zeros((a.size, 4, 4))
    augmented[:, 0, 0], augmented[:, 0, 2] = a, 1.0
    augmented[:, 1, 2] = 1.0
    augmented[:, 2, 0], augmented[:, 2, 2], augmented[:, 2, 3] = -p.sigma0 / p.J, -p.d0 / p.J, 1.0 / p.J
    E = expm(augmented * h)
    Ad, Bd = E[:, :3, :3], E[:, :3, 3]
    decay = np.exp(a * h)
    with np.errstate(invalid="ignore", divide="ignore"):
        phi = np.where(a == 0.0, h, np.expm1(a * h) / np.where(a == 0.0, 1.0, a))
    torque = np.stack([np.zeros_like(a), np.full_like(a, -p.K * p.lambda_), np.full_like(a, -p.K + p.d0),
                       np.full_like(a, p.sigma0)], -1)
    M = np.zeros((a.size, 4, 4))
    M[:, :3, :3] = Ad
    M[:, :3, :] += Bd[:, :, None] * torque[:, None, :]
    M[:, 3, :] = np.stack([np.zeros_like(a), -phi * gain * p.lambda_, phi * (1.0 - gain), decay], -1)
    return M.reshape(shape + (4, 4))


def sampled_check(p, gains, h, points_per_interval=100):
    """Sampled-data stability of the local loop over the velocity grid (blended ``alpha(v), L(v)``).

    At ``alpha = 0`` the local plant keeps ``z - q`` constant (an eigenvalue 1
    that is not an error mode); it is left out there.

    Returns
    -------
    dict
        ``stable`` (every eigenvalue strictly inside the unit circle),
        ``max_modulus`` and its velocity ``v_max_modulus`` (near ``v = 0`` this
        is the local model's own slow mode ``exp(alpha h)``, not an error mode).
    """
    v, alpha, L, _ = schedule_grid(p, gains, points_per_interval)
    moduli = np.abs(np.linalg.eigvals(sampled_loop_matrix(alpha, L, p, h)))
    at_zero = alpha == 0.0
    if at_zero.any():
        drop = np.argmin(np.abs(moduli[at_zero] - 1.0), axis=-1)
        rows = moduli[at_zero]
        rows[np.arange(rows.shape[0]), drop] = 0.0
        moduli[at_zero] = rows
    largest = moduli.max(axis=-1)
    k = int(np.argmax(largest))
    return {"stable": bool(largest.max() < 1.0), "max_modulus": float(largest[k]), "v_max_modulus": float(v[k])}


def _with_gains(p, gains):
    q = ControllerParameters(**{f.name: getattr(p, f.name) for f in fields(p)})
    q.rule_gain = [float(x) for x in gains] + [0.0] * (MAX_RULES - len(gains))
    q.mode = 3
    return q


def instability_message(p, check):
    """One line naming where a schedule is unstable (rules first, then the blended ranges)."""
    parts = []
    for v, L, re in check["unstable_rules"]:
        parts.append(f"v = {v:g} rad/s (rule L = {L:g}: pole with Re s = {re:+.4g} 1/s)")
    rules = {v for v, _, _ in check["unstable_rules"]}
    for a, b in check["unstable_ranges"]:
        if a == b and a in rules:
            continue
        parts.append(f"v = {a:g} rad/s" if a == b else f"v in [{a:.6g}, {b:.6g}] rad/s")
    return "unstable at " + "; ".join(parts)


# -- choosing a schedule -----------------------------------------------------------------------

def _interval_ok(p, settings, a_left, a_right, L_left, L_right, points):
    """Criteria on one interval (``points`` grid points, ends included) for candidate end gains (arrays)."""
    w = np.linspace(0.0, 1.0, points)
    L_left, L_right = np.atleast_1d(L_left), np.atleast_1d(L_right)
    alpha = a_left + w * (a_right - a_left)
    gain = L_left[:, None] + w[None, :] * (L_right - L_left)[:, None]
    m = pole_measures(error_poles_grid(alpha[None, :], gain, p))
    return _meets(m, settings).all(axis=-1), m


def _meets(m, settings):
    return ((m["min_damping"] >= settings.min_damping) & (m["rate"] >= settings.min_rate)
            & (m["loop_modulus"] <= settings.max_modulus) & (m["max_real"] < 0.0))


def _feasible(p, settings, i, L, gains, alphas, points):
    """Rule ``i`` with gain ``L`` (array) against its already-set neighbours.

    Returns
    -------
    ok : numpy.ndarray of bool
        The criteria hold at the rule and on the intervals to the set neighbours.
    score : numpy.ndarray
        The smallest damping there.
    """
    L = np.atleast_1d(np.asarray(L, float))
    m = pole_measures(error_poles_grid(np.full(L.shape, alphas[i]), L, p))
    ok = _meets(m, settings)
    score = m["min_damping"].copy()
    for j in (i - 1, i + 1):
        if 0 <= j < len(gains) and gains[j] is not None:
            fixed = np.full(L.shape, gains[j])
            if j < i:
                interval_ok, mj = _interval_ok(p, settings, alphas[j], alphas[i], fixed, L, points)
            else:
                interval_ok, mj = _interval_ok(p, settings, alphas[i], alphas[j], L, fixed, points)
            ok &= interval_ok
            score = np.minimum(score, mj["min_damping"].min(axis=-1))
    return ok, score


#: Grid points per interval of the chooser's coarse scan (the final gain is checked on the fine grid).
SCAN_POINTS = 200


def choose_schedule(p, settings):
    """Choose the gains ``L_i`` (see the module documentation for the criteria).

    Each rule, in order of increasing ``|alpha_i|``: a logarithmic scan of
    ``[0, max_gain]`` on a coarse grid of its intervals, then the final gain
    on the fine grid (``points_per_interval``): ``max-gain`` takes the largest
    gain meeting the criteria (bisection to 1e-6 relative), ``max-damping``
    the one with the largest smallest damping (golden section).

    Parameters
    ----------
    p : ControllerParameters
        The model (rules, ``J, K, lambda_, sigma0``).
    settings : DesignSettings

    Returns
    -------
    list of float
        ``L_i`` [1] per rule.

    Raises
    ------
    ValueError
        No gain meets the criteria at some rule (names it and the best it found).
    """
    settings.check()
    velocity, alphas = _rules(p)
    n = velocity.size
    fine = settings.points_per_interval
    coarse = min(SCAN_POINTS, fine)
    gains = [None] * n
    scan = np.concatenate([[0.0], np.geomspace(1e-6, settings.max_gain, 161)])

    def fine_ok(i, L):
        ok, score = _feasible(p, settings, i, [L], gains, alphas, fine)
        return bool(ok[0]), float(score[0])

    for i in sorted(range(n), key=lambda k: (abs(alphas[k]), abs(velocity[k]))):
        ok, score = _feasible(p, settings, i, scan, gains, alphas, coarse)
        candidates = [int(k) for k in np.flatnonzero(ok)]
        if settings.criterion == "max-damping":
            # largest damping last; among equal damping the smallest gain
            candidates.sort(key=lambda k: (round(float(score[k]), 9), -k))
        while candidates and not fine_ok(i, scan[candidates[-1]])[0]:
            candidates.pop()
        if not candidates:
            m = pole_measures(error_poles_grid(np.full(scan.shape, alphas[i]), scan, p))
            best = int(np.argmax(m["min_damping"]))
            raise ValueError(
                f"no injection gain in [0, {settings.max_gain:g}] meets the criteria at rule v = {velocity[i]:g} "
                f"rad/s (alpha = {alphas[i]:.6g} 1/s) and between it and its neighbours: at the rule alone the "
                f"best damping is {m['min_damping'][best]:.3f} (need {settings.min_damping}) with slowest rate "
                f"{m['rate'][best]:.3g} 1/s (need {settings.min_rate:g}); relax --min-damping or --min-rate")
        k = candidates[-1]
        if settings.criterion == "max-damping":
            lo, hi = scan[max(k - 1, 0)], scan[min(k + 1, scan.size - 1)]
            best_gain, best_score = scan[k], fine_ok(i, scan[k])[1]
            for _ in range(40):
                a, b = lo + 0.382 * (hi - lo), lo + 0.618 * (hi - lo)
                (oka, sa), (okb, sb) = fine_ok(i, a), fine_ok(i, b)
                sa, sb = (sa if oka else -np.inf), (sb if okb else -np.inf)
                for x, sx in ((a, sa), (b, sb)):
                    if sx > best_score + 1e-9:
                        best_gain, best_score = x, sx
                if sa >= sb:
                    hi = b
                else:
                    lo = a
            gains[i] = float(best_gain)
        else:
            lo = scan[k]
            hi = scan[k + 1] if k + 1 < scan.size else scan[k]
            while hi - lo > 1e-6 * hi:
                mid = 0.5 * (lo + hi)
                if fine_ok(i, mid)[0]:
                    lo = mid
                else:
                    hi = mid
            gains[i] = float(lo)
    return gains


# -- figures -----------------------------------------------------------------------------------

def _map_axes(kind):
    if kind == "low":
        alpha = np.linspace(-100.0, 0.0, 161)
        L = np.concatenate([-np.geomspace(1.0, 1e-5, 90), [0.0], np.geomspace(1e-5, 10.0, 120)])
    else:
        alpha = -np.geomspace(1e5, 10.0, 161)
        L = np.concatenate([-np.geomspace(100.0, 1e-3, 75), [0.0], np.geomspace(1e-3, 100.0, 120)])
    return alpha, L


def plot_damping_maps(p, schedules, path, kind, settings):
    """Damping maps over ``(alpha, L)``, the paper's Fig. 4 (``kind="low"``) or Fig. 5 (``"high"``).

    Three panels: (a) the dominant real pole (largest real part) [1/s]; (b) the damping of the
    complex pair (white where all three poles are real); (c) the smallest
    damping of the three poles, the design criterion, with the
    ``min_damping`` contour. Unstable regions are hatched and bounded by the
    stability boundary ``L_min(alpha)`` (:func:`stability_boundary`). The
    rules of each schedule are marked.

    Parameters
    ----------
    p : ControllerParameters
    schedules : dict
        ``{label: gains}`` to mark.
    path : pathlib.Path
    kind : str
        ``"low"``: ``alpha`` in [-100, 0] (very low velocities, linear axis);
        ``"high"``: ``alpha`` in [-1e5, -10] (log axis of ``-alpha``).
    settings : DesignSettings
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.colors as colors
    import matplotlib.pyplot as plt

    alpha, L = _map_axes(kind)
    AA, LL = np.meshgrid(alpha, L)
    m = pole_measures(error_poles_grid(AA, LL, p))
    unstable = m["max_real"] >= 0.0
    boundary = stability_boundary(alpha, p)
    x = alpha if kind == "low" else -alpha
    X = AA if kind == "low" else -AA
    figure, axes = plt.subplots(1, 3, figsize=(17, 5.6), layout="constrained", sharey=True)
    real = m["real_pole"]
    panels = [
        (axes[0], real, "(a) dominant real pole s [1/s]", colors.SymLogNorm(linthresh=1.0, vmin=-1e5, vmax=1e3),
         "RdBu_r"),
        (axes[1], m["pair_damping"], "(b) damping of the complex pair", colors.Normalize(-1.0, 1.0), "RdBu"),
        (axes[2], m["min_damping"], "(c) smallest damping of the three poles", colors.Normalize(-1.0, 1.0), "RdBu"),
    ]
    velocity, alphas = _rules(p)
    for axis, values, title, norm, cmap in panels:
        mesh = axis.pcolormesh(X, LL, values, norm=norm, cmap=cmap, shading="auto")
        figure.colorbar(mesh, ax=axis, shrink=0.85)
        axis.contourf(X, LL, unstable.astype(float), levels=[0.5, 1.5], colors="none", hatches=["xx"])
        axis.plot(x, boundary, color="black", linewidth=1.2)
        if axis is axes[2]:
            axis.contour(X, LL, m["min_damping"], levels=[settings.min_damping], colors="gold", linewidths=1.2)
        axis.set_yscale("symlog", linthresh=1e-5 if kind == "low" else 1e-3)
        if kind == "high":
            axis.set_xscale("log")
            axis.set_xlabel("-alpha [1/s] (log)")
        else:
            axis.set_xlabel("alpha [1/s]")
        axis.set_title(title, fontsize=10)
        for (label, gains), marker in zip(schedules.items(), "os^vD"):
            gains = np.asarray(gains, float)[:velocity.size]
            inside = (alphas >= alpha.min()) & (alphas <= alpha.max())
            axis.plot((alphas if kind == "low" else -alphas)[inside], gains[inside], marker, markersize=7,
                      markerfacecolor="none", markeredgecolor="black", linestyle="none", label=label)
    axes[0].set_ylabel("injection gain L [1] (symlog; the paper's l = -L)")
    axes[0].plot([], [], color="black", label="stability boundary L_min(alpha)")
    axes[0].fill_between([], [], hatch="xx", facecolor="none", label="unstable")
    axes[2].plot([], [], color="gold", label=f"damping = {settings.min_damping}")
    axes[0].legend(fontsize=7, loc="lower left")
    axes[2].legend(fontsize=7, loc="lower left")
    which = "very low velocities (paper Fig. 4)" if kind == "low" else "higher velocities (paper Fig. 5)"
    figure.suptitle(f"Error dynamics A(alpha, L) at {which}: K = {p.K:g}, lambda = {p.lambda_:g}, "
                    f"sigma0 = {p.sigma0:.4g}, J = {p.J:g}", fontsize=11)
    save_figure(figure, path, dpi=100)
    plt.close(figure)


def plot_schedule(p, schedules, path, settings):
    """Smallest damping and slowest decay rate over the velocity grid, per schedule (blended matrix)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (top, bottom) = plt.subplots(2, 1, figsize=(10, 7), sharex=True, layout="constrained")
    velocity, _ = _rules(p)
    for label, gains in schedules.items():
        v, a, L, _ = schedule_grid(p, gains, settings.points_per_interval)
        m = pole_measures(error_poles_grid(a, L, p))
        top.plot(v, m["min_damping"], linewidth=1.0, label=label)
        bottom.plot(v, m["rate"], linewidth=1.0, label=label)
    top.axhline(settings.min_damping, color="gold", linewidth=1.0, label=f"min damping {settings.min_damping}")
    top.axhline(0.0, color="red", linewidth=0.8)
    bottom.axhline(settings.min_rate, color="gold", linewidth=1.0, label=f"min rate {settings.min_rate:g} 1/s")
    for axis in (top, bottom):
        axis.set_xscale("symlog", linthresh=1e-3)
        axis.grid(True, linewidth=0.3)
        for v in velocity:
            axis.axvline(v, color="0.8", linewidth=0.5)
    top.set_ylabel("smallest damping of A(alpha(v), L(v))")
    bottom.set_ylabel("slowest decay rate [1/s]")
    bottom.set_xlabel("velocity v [rad/s] (rule velocities: grey lines)")
    top.legend(fontsize=8)
    bottom.legend(fontsize=8)
    figure.suptitle("Frozen-velocity check of the gain schedules, blended pole and gain", fontsize=11)
    save_figure(figure, path, dpi=110)
    plt.close(figure)


# -- the paper experiment ----------------------------------------------------------------------

def paper_rms(parameter_values, schedules, stop=100.0, jobs=2):
    """RMS tracking error of the paper's fuzzy-observer run for each gain schedule.

    Parameters
    ----------
    parameter_values : dict
        Controller parameters by FMI name (:func:`controller.parameter_file.load_parameter_file`);
        the ``rule_gain`` entries are replaced by each schedule's.
    schedules : dict
        ``{label: gains}``.
    stop : float
        Length of the run [s] (the scenario's 100 s by default).
    jobs : int
        Parallel processes.

    Returns
    -------
    dict
        ``{label: {"rms_error", "max_error", "reversal_peak_error"}}`` [rad].
    """
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing

    load_system(load("paper", stop=stop))  # build stale FMUs once, in this process
    base = {k: v for k, v in parameter_values.items() if not k.startswith("rule_gain[")}
    tasks = [(label, base, list(gains), stop) for label, gains in schedules.items()]
    if jobs > 1 and len(tasks) > 1:
        with ProcessPoolExecutor(min(jobs, len(tasks)), mp_context=multiprocessing.get_context("spawn")) as pool:
            results = list(pool.map(_paper_task, tasks))
    else:
        results = [_paper_task(task) for task in tasks]
    return dict(results)


def _paper_task(task):
    label, values, gains, stop = task
    scenario = load("paper", stop=stop)
    parameters = scenario.components["controller"].parameters
    parameters.update(values)
    parameters.update({f"rule_gain[{i + 1}]": float(g) for i, g in enumerate(gains)})
    system = load_system(scenario, build=False)
    result = simulate(system, "fuzzy_observer")
    if result.status != "ok":
        raise RuntimeError(result.message)
    return label, run_metrics(result.signals, scenario.metrics)


# -- command line ------------------------------------------------------------------------------

def _gain_list(text):
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def add_arguments(parser):
    """Add the ``design`` options to ``parser`` (an ``argparse.ArgumentParser``)."""
    d = DesignSettings()
    parser.add_argument("--params", required=True, metavar="FILE",
                        help="parameter file (from servo-cosim identify, or a designed one)")
    parser.add_argument("--out", default="results/design", metavar="DIR",
                        help="output folder (default results/design)")
    parser.add_argument("--gains", type=_gain_list, metavar="L,L,...",
                        help="check this schedule instead of the file's rule_gain (one gain per rule; "
                             "write --gains=-0.1,... when the first is negative)")
    parser.add_argument("--choose", action="store_true",
                        help="choose a new schedule even when the file has rule_gain (reported for comparison)")
    parser.add_argument("--criterion", choices=CRITERIA, default=d.criterion,
                        help="max-gain: largest gains meeting the criteria (default); "
                             "max-damping: largest minimum damping")
    parser.add_argument("--min-damping", type=float, default=d.min_damping, metavar="Z",
                        help=f"smallest damping of any error pole (default {d.min_damping})")
    parser.add_argument("--min-rate", type=float, default=d.min_rate, metavar="R",
                        help=f"smallest decay rate of the slowest error pole [1/s] (default {d.min_rate:g})")
    parser.add_argument("--sample-period", type=float, default=d.sample_period, metavar="H",
                        help=f"controller sample period [s] (default {d.sample_period:g})")
    parser.add_argument("--bandwidth", type=float, default=d.bandwidth, metavar="B",
                        help=f"bound on |s| h of the two slowest poles (default {d.bandwidth})")
    parser.add_argument("--max-gain", type=float, default=d.max_gain, metavar="L",
                        help=f"largest gain considered (default {d.max_gain:g})")
    parser.add_argument("--points", type=int, default=d.points_per_interval, metavar="N",
                        help=f"check-grid points per rule interval (default {d.points_per_interval})")
    parser.add_argument("--paper-check", type=float, default=0.0, metavar="SECONDS",
                        help="also run the paper scenario (fuzzy observer) for this long with the chosen and "
                             "the controller's default gains and print the RMS errors (default: skip)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")


def _format_check(label, check, points, sampled=None):
    r, e = check["report"], check["report_eq12"]
    lines = [
        f"{label}: {'stable' if check['stable'] else 'UNSTABLE'}; blended A(alpha(v), L(v)): smallest damping "
        f"{check['min_damping']:.4f} at v = {check['v_min_damping']:.6g} rad/s, slowest rate "
        f"{check['slowest_rate']:.4g} 1/s at v = {check['v_slowest']:.6g} rad/s, largest loop-pole modulus "
        f"{check['loop_modulus']:.4g} rad/s at v = {check['v_loop_modulus']:.6g} rad/s",
        f"    controller.stability.schedule_report (blended, {min(points, 400)} points/interval): damping "
        f"{r['min_damping']:.4f} at v = {r['v_min_damping']:.6g}, rate {r['slowest_rate']:.4g} at v = "
        f"{r['v_slowest']:.6g}, stable {r['stable']}",
        f"    paper eq. 12 pairings A(alpha_i, L(v)), A(alpha_i+1, L(v)): damping {e['min_damping']:.4f} at v = "
        f"{e['v_min_damping']:.6g}, rate {e['slowest_rate']:.4g} at v = {e['v_slowest']:.6g}, stable {e['stable']}",
        f"    {'v_i [rad/s]':>12s} {'alpha_i [1/s]':>14s} {'L_i':>11s} {'damping':>8s} {'rate [1/s]':>11s} "
        f"{'loop |s|':>9s}",
    ]
    if sampled is not None:
        lines.insert(3, f"    sampled-data check (zero-order hold, exact observer update, h = {sampled['h']:g} s): "
                        f"{'stable' if sampled['stable'] else 'UNSTABLE'}, largest eigenvalue modulus "
                        f"{sampled['max_modulus']:.6f} at v = {sampled['v_max_modulus']:.6g} rad/s")
    for rule in check["per_rule"]:
        lines.append(f"    {rule['v']:12.5g} {rule['alpha']:14.6g} {rule['L']:11.5g} {rule['min_damping']:8.4f} "
                     f"{rule['rate']:11.4g} {rule['loop_modulus']:9.4g}")
    return "\n".join(lines)


def run(args):
    """Run ``servo-cosim design``; returns the exit status.

    0: schedule chosen (or the given one is stable) and written; 2: usage
    error or a given schedule that is unstable somewhere (the message names
    the velocities); 1: the paper check failed to run.
    """
    settings = DesignSettings(min_damping=args.min_damping, min_rate=args.min_rate,
                              sample_period=args.sample_period, bandwidth=args.bandwidth,
                              max_gain=args.max_gain, points_per_interval=args.points, criterion=args.criterion)
    try:
        check_output_folder(args.out)
        settings.check()
        p, has_gains = model_from_file(args.params)
    except (ValueError, ScenarioError) as error:
        print(f"servo-cosim design: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    n = int(p.n_rules)
    velocity, alphas = _rules(p)
    given = None
    if args.gains is not None:
        if len(args.gains) != n:
            print(f"servo-cosim design: error: --gains has {len(args.gains)} values; the model has {n} rules",
                  file=sys.stderr)
            return EXIT_USAGE
        given = list(args.gains)
    elif has_gains:
        given = list(p.rule_gain[:n])

    print(f"model: {n} rules at v = {', '.join(f'{x:g}' for x in velocity)} rad/s; J = {p.J:g}, K = {p.K:g}, "
          f"lambda = {p.lambda_:g}, sigma0 = {p.sigma0:.6g}")
    boundary = stability_boundary(alphas, p)
    print("stable region (eigenvalues): L > L_min(alpha_i) = "
          + ", ".join(f"{b:.4g}" for b in boundary) + " at the rules (Routh-Hurwitz: method.md section 3)")
    schedules = {}
    checks = {}
    if given is not None:
        check = check_schedule(p, given, settings)
        checks["given"] = check
        sampled = ({**sampled_check(p, given, settings.sample_period), "h": settings.sample_period}
                   if check["stable"] else None)
        print(_format_check("given schedule L = [" + ", ".join(f"{g:g}" for g in given) + "]", check,
                            settings.points_per_interval, sampled))
        if not check["stable"]:
            print(f"servo-cosim design: error: the given gain schedule is {instability_message(p, check)}; "
                  f"refusing it (every L > L_min(alpha) is stable: in the paper's '-l r' sign, l = -L)",
                  file=sys.stderr)
            return EXIT_USAGE
        schedules["given"] = given
    if given is None or args.choose:
        try:
            chosen = choose_schedule(p, settings)
        except ValueError as error:
            print(f"servo-cosim design: error: {error}", file=sys.stderr)
            return EXIT_USAGE
        check = check_schedule(p, chosen, settings)
        checks["chosen"] = check
        schedules["chosen"] = chosen
        sampled = {**sampled_check(p, chosen, settings.sample_period), "h": settings.sample_period}
        print(f"criterion {settings.criterion}: damping >= {settings.min_damping}, slowest rate >= "
              f"{settings.min_rate:g} 1/s, two slowest |s| <= {settings.bandwidth:g}/h = {settings.max_modulus:g} rad/s")
        print(_format_check("chosen schedule L = [" + ", ".join(f"{g:.5g}" for g in chosen) + "]", check,
                            settings.points_per_interval, sampled))
        final = chosen
    else:
        final = given
    if n == len(PAPER_RULE_VELOCITY) and tuple(velocity) == PAPER_RULE_VELOCITY:
        schedules.setdefault("controller default", list(DEFAULT_RULE_GAIN))

    out = Path(args.out)
    document = read_parameter_file(args.params)
    document[CONTROLLER_TABLE]["rule_gain"] = [float(x) for x in final]
    final_check = checks["chosen" if "chosen" in checks else "given"]
    document["design"] = {
        "criterion": settings.criterion if "chosen" in checks else "given schedule (checked)",
        "min_damping": settings.min_damping, "min_rate": settings.min_rate,
        "sample_period": settings.sample_period, "bandwidth": settings.bandwidth,
        "points_per_interval": settings.points_per_interval,
        "rule_gain": [float(x) for x in final],
        "worst_damping": final_check["min_damping"], "v_worst_damping": final_check["v_min_damping"],
        "slowest_rate": final_check["slowest_rate"], "v_slowest_rate": final_check["v_slowest"],
        "largest_loop_modulus": final_check["loop_modulus"],
        "eq12_worst_damping": final_check["eq12"]["min_damping"],
        "eq12_v_worst_damping": final_check["eq12"]["v_min_damping"],
        "stability_boundary": [float(b) for b in boundary],
        "sampled_stable": sampled["stable"],
        "sampled_max_modulus": sampled["max_modulus"],
    }
    header = [f"designed by servo-cosim design from {args.params}, "
              f"{datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
              "[controller]: FuzzyFrictionController parameters by FMI name (rule_gain: the design);",
              "[design]: criteria and the frozen-velocity check of the schedule (method.md section 3)."]
    source_lines = [line[2:] for line in Path(args.params).read_text(encoding="utf-8").splitlines()
                    if line.startswith("# ")][:2]
    header += [f"from: {line}" for line in source_lines]
    write_parameter_file(out / "designed.toml", header, document, {CONTROLLER_TABLE: CONTROLLER_COMMENTS})
    written = [out / "designed.toml"]
    if not args.no_plots:
        marks = {"chosen" if "chosen" in schedules else "given": final}
        if "controller default" in schedules:
            marks["controller default"] = schedules["controller default"]
        marks["paper l_i as L = -l (unstable at v = 0)"] = [-g for g in PAPER_SIGN_GAIN][:n] \
            if n == len(PAPER_SIGN_GAIN) else final
        for kind, name in (("low", "damping_low_velocity.png"), ("high", "damping_high_velocity.png")):
            plot_damping_maps(p, marks, out / name, kind, settings)
            written.append(out / name)
        plot_schedule(p, schedules, out / "schedule.png", settings)
        written.append(out / "schedule.png")
    if args.paper_check > 0:
        compare = {"designed": final}
        if "controller default" in schedules:
            compare["controller default"] = schedules["controller default"]
        try:
            rms = paper_rms(load_parameter_file(args.params), compare, stop=args.paper_check)
        except RuntimeError as error:
            print(f"servo-cosim design: the paper check failed: {error}", file=sys.stderr)
            return EXIT_FAILED
        for label, metrics in rms.items():
            print(f"paper scenario, fuzzy_observer, {args.paper_check:g} s, {label} gains: RMS error "
                  f"{metrics['rms_error']:.4e} rad, max {metrics['max_error']:.4e} rad, reversal peak "
                  f"{metrics['reversal_peak_error']:.4e} rad")
    print(f"wrote {', '.join(str(x) for x in written)}")
    return EXIT_OK


def main(argv=None):
    """``python -m scenarios.workflows.design``: the same as ``servo-cosim design``."""
    parser = argparse.ArgumentParser(prog="servo-cosim design", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
