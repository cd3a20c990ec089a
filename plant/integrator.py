"""Stiff integration of the joint over one communication step.

The joint with a bristle law is the ODE on (v, z), plus the quadrature q' = v::

    J v' = tau_app - F(v, z)        z' = v + r(v) z

It is stiff in sliding (the bristle rate |r| = sigma0 |v| / g(v) reaches 1.3e4 1/s at
0.2 rad/s with the default plant) and lightly damped in presliding (the mode
sqrt(sigma0 / J) ~ 990 rad/s, which couples v and z). Explicit methods would need
sub-steps far below 1e-4 s.

Method (every law): a 4-stage Rosenbrock (linearly implicit Runge-Kutta) method of
order 4 with an embedded order-3 solution for the error estimate, 3 right-hand-side
evaluations (stages 3 and 4 evaluate f at the same point), 4 solves with one matrix
and one analytic Jacobian per sub-step. Its stability function is L-stable
(R(inf) = 0, |R(iy)| <= 1), so stiff bristle transients are damped in one sub-step
whatever h |r|; the embedded solution has R_hat(inf) = -0.55. The coefficients were
derived for this project from the order conditions of Hairer & Wanner (Solving ODEs
II, section IV.7, the structure of their ROS4 family): gamma = 0.572816062482135 (the
root of 24 g^4 - 96 g^3 + 72 g^2 - 16 g + 1 that makes a 4-stage order-4 method
L-stable), alpha_21 = 2 gamma, alpha_4j = alpha_3j, alpha_32 = 0.134294768368366,
b_3 = 0 and b_hat_4 = 0 (the embedded solution uses the first three stages); the
other 12 coefficients then solve the 8 order-4 and 4 order-3 conditions (alpha_31
comes out of them). ``tests/test_plant_integrator.py`` checks the order conditions,
the stability function and the convergence orders. They are written in the "u" form
that avoids Jacobian-vector products::

    (I / (h gamma) - Jac) u_i = f(y + sum_j a_ij u_j) + sum_j (c_ij / h) u_j
    y_new = y + sum_i m_i u_i          error estimate = sum_i e_i u_i

The q row (q' = v, linear) needs no solve: its u_i are linear in v and the u_i of v,
so the kernels add ``h (v + sum_i P_i u_iv)`` to q and estimate its error as
``h sum_i Q_i u_iv`` with the weights :data:`Q_WEIGHTS` computed once at import.

Step-size control: the error is measured per component against
``atol + rtol |y|`` (q: absolute only, its size says nothing about its accuracy),
scaled by :data:`TOLERANCE_SCALE`; the step is accepted when the max-norm is <= 1.
The next sub-step after an accepted one comes from a PI controller (Gustafsson:
``0.9 err^(-0.7/4) err_prev^(0.4/4)``, clamped to [0.2, 5], no growth right after
a rejection); a rejected one is retried at ``0.9 err^(-1/4)`` times its size, at
least ``FAC_MIN`` times (the shrink floor). The right-hand side has a kink at v = 0
(|v| in the bristle rate, and the asymmetric levels): a sub-step that straddles it
is only first-order accurate there, and its error estimate is not reliable. So a
sub-step whose velocity changes sign is retaken, shortened to end just past the
(linearly estimated) crossing; the next one starts on the new side with that side's
Jacobian. This costs about one extra sub-step per velocity reversal. The last
proposed sub-step is returned and kept by the joint across communication steps (it
is part of the state), so a new step starts at the right size. The right-hand side
and Jacobian at a state are evaluated once, however many tries start from it, and
those at the end state give the outputs (friction torque, acceleration).

The LuGre kernel also carries the Stribeck term of the end state to the next
communication step (it depends on v only, not on the new torque), and beyond the speed
:func:`stribeck_cut` (0.14 rad/s by default) it skips exp(), whose term is below half an
ulp of g there, and takes the bristle rate as ``|v| (sigma0 / Fc)`` without a division
(the same value to round-off).

The LuGre law has the inlined kernel :func:`lugre_advance`; the Dahl and local TS laws
use :func:`bristle_advance`, the same method and controller with the right-hand side
from :mod:`servo_cosim.plant.friction` (the TS law also has kinks at its rule velocities, treated
the same way). The hybrid laws (static/Karnopp in :func:`static_advance`, GMS in
:func:`gms_advance`) use the same tableau on an "arrowhead" system in
:func:`_hybrid_advance`, with event location for mode switches.

Standard library only: this module runs inside the FMU.
"""
import math

from .friction import breakaway_holds, gms_element_rates, gms_slip_margin, static_sliding_rates

# --- Rosenbrock tableau ("u" form) -------------------------------------------------
GAMMA = 0.572816062482135
# a41 = a31, a42 = a32, a43 = 0: stages 3 and 4 evaluate f at y + A31 u1 + A32 u2.
A21 = 2.0
A31 = 1.8679365488327886
A32 = 0.23444658270656443
C21 = -7.137649921358899
C31 = 2.5809050609676256
C32 = 0.6516176221491865
C41 = -2.1370856359709554
C42 = -0.3214779765947208
C43 = -0.694966971387728
M1 = 2.25556876204963
M2 = 0.2870682268671992
M3 = 0.4353162640266005
M4 = 1.09351700401202
E1 = 0.2815459077927174  # m - m_hat
E2 = 0.07277602054584409
E3 = 0.10821397880420514
E4 = 1.09351700401202


def plain_sum(values):
    """Left-to-right sum of floats, the same bits on every CPython.

    From CPython 3.12 on, the built-in ``sum()`` of floats compensates its
    round-off, so it gives other last bits than 3.10 and 3.11; the plant must
    give one result on every version the FMU runs on.
    """
    total = 0.0
    for value in values:
        total += value
    return total


def _q_weights(m):
    """Weights ``(P_0..P_4)`` with ``sum_i m_i u_iq = h (P_0 v + sum_i P_i u_iv)`` for q' = v.

    The q row of the stage equations reads ``u_iq / (h gamma) - u_iv = v_i + sum_j
    (c_ij / h) u_jq`` with the stage velocities ``v_1 = v``, ``v_2 = v + a21 u_1v``,
    ``v_3 = v_4 = v + a31 u_1v + a32 u_2v``: each ``u_iq / h`` is a fixed linear
    combination of v and the ``u_jv``, found here by running the recursion on unit vectors.
    """
    stage_v = ((1.0, 0.0, 0.0, 0.0, 0.0), (1.0, A21, 0.0, 0.0, 0.0),
               (1.0, A31, A32, 0.0, 0.0), (1.0, A31, A32, 0.0, 0.0))
    c = ((), (C21,), (C31, C32), (C41, C42, C43))
    u = []
    for i in range(4):
        row = [GAMMA * (stage_v[i][k] + (1.0 if k == i + 1 else 0.0)
                        + plain_sum(c[i][j] * u[j][k] for j in range(i))) for k in range(5)]
        u.append(row)
    return tuple(plain_sum(m[i] * u[i][k] for i in range(4)) for k in range(5))


P_WEIGHTS = _q_weights((M1, M2, M3, M4))  # P_0 = 1: a constant v is integrated exactly
Q_WEIGHTS = _q_weights((E1, E2, E3, E4))  # Q_0 = 0
# The tableau as one tuple, unpacked once per call into locals by the inlined kernel.
# The increment's and the embedded solution's weights differ only in the first three
# stages (b_hat_4 = 0): M_HAT are those of the embedded solution. P_3 vanishes
# (to round-off) by the order conditions, so u_3 does not enter the q row.
M_HAT = (M1 - E1, M2 - E2, M3 - E3)
_TABLEAU = ((1.0 / GAMMA, A21, A31, A32, C21, C31, C32, C41, C42, C43, M1, M2, M3, M4) + M_HAT
            + (P_WEIGHTS[1], P_WEIGHTS[2], P_WEIGHTS[4]))

# The error is measured against TOLERANCE_SCALE x the parameters' tolerances. The
# estimate is that of the order-3 solution while the order-4 one is kept, so the kept
# error is smaller than the estimate; but in sliding the bristle state is stiff and the
# estimate of v misses part of the error that the stick event near t = 2.81 s of the
# paper's torque history amplifies about 1000-fold (the q estimate, which sums the stage
# velocities, sees it). On that history LuGre's worst error at 1 ms steps is 0.2 to 0.25
# of the accuracy bars for scales from 0.5 to 0.8 and jumps to 0.89 at 1.0; 0.7 keeps a
# margin below the cliff and takes 8 % fewer sub-steps than 0.5.
TOLERANCE_SCALE = 0.7

SAFETY = 0.9
FAC_MIN = 0.2  # shrink floor of a rejected sub-step
FAC_MAX = 5.0
PI_EXPONENT = 0.7 / 4.0  # PI controller: fac = SAFETY err^-PI_EXPONENT err_prev^PI_MEMORY
PI_MEMORY = 0.4 / 4.0
ERR_FLOOR = 1e-4  # errors below this count as this (no infinite growth factors)
ERR_FLOOR_MEMORY = ERR_FLOOR ** PI_MEMORY
H_MAX = 0.1  # largest sub-step [s]
# A sub-step whose velocity changes sign is retaken, shortened to end just past the
# linear estimate of the crossing (KINK_OVERSHOOT of it), unless the crossing is
# already at its end (theta >= KINK_AIM_LIMIT). The next sub-step then starts on the
# new side of the kink with the Jacobian of that side: the order is kept on both sides
# instead of the order-1 error of a sub-step straddling the kink.
# The sub-step after the landing one resumes the size of the sub-step that crossed.
# Landing sub-steps are at least KINK_MIN_STEP; sub-steps of KINK_MIN_RETAKE or less are not
# retaken (this bounds the retakes of one crossing).
KINK_OVERSHOOT = 1.01
KINK_AIM_LIMIT = 0.98
KINK_MIN_STEP = 1e-12  # [s]
KINK_MIN_RETAKE = 2e-12  # [s]
H_MIN = 1e-14  # [s] a sub-step below this raises FloatingPointError (never seen)
# Accepted sub-steps allowed in one communication step. A sound joint at h <= 10 ms
# needs at most a few hundred; more means the loop has diverged or the parameters give
# dynamics far faster than the step. Raising then (about 0.2 s of work) keeps a host
# from hanging in a step that would take hours.
MAX_SUBSTEPS = 100000


def too_many_substeps(h, v):
    """The error raised when one communication step exceeds :data:`MAX_SUBSTEPS`."""
    return FloatingPointError(
        f"the joint needed more than {MAX_SUBSTEPS} internal sub-steps in one communication step "
        f"of {h!r} s (v = {v:.6g} rad/s): the loop has diverged or the parameters make the "
        f"joint far faster than the step (check J, sigma0, sigma1); use a smaller step or "
        f"stabilize the controller")


def bristle_constants(p):
    """Pack the floats the bristle kernels need, in the order they unpack them.

    Parameters
    ----------
    p : JointParameters

    Returns
    -------
    tuple
        ``(1/J, sigma0, sigma1, sigma2, Fc_pos, Fs_pos - Fc_pos, Fc_neg,
        Fs_neg - Fc_neg, 1/vs, delta, rtol, atol_q, atol_qd, atol_z, v_cut,
        sigma0/J, sigma1/J, sigma2/J, sigma0/Fc_pos, sigma0/Fc_neg, Q_1..Q_4 / atol_q)``:
        the tolerances scaled by :data:`TOLERANCE_SCALE`, ``v_cut`` from
        :func:`stribeck_cut`, then products the LuGre kernel would otherwise form on
        every call (the bristle rate per unit speed where g = Fc, the q error weights
        :data:`Q_WEIGHTS` in units of the q tolerance).
    """
    inv_J = 1.0 / p.J
    fc_p, dfs_p, fc_n, dfs_n = p.Fc_pos, p.Fs_pos - p.Fc_pos, p.Fc_neg, p.Fs_neg - p.Fc_neg
    tolerances = scaled_tolerances(p)
    atol_q = tolerances[1]
    return ((inv_J, p.sigma0, p.sigma1, p.sigma2, fc_p, dfs_p, fc_n, dfs_n, 1.0 / p.vs, p.stribeck_exponent)
            + tolerances
            + (stribeck_cut(min(fc_p, fc_n), max(dfs_p, dfs_n), p.vs, p.stribeck_exponent),
             p.sigma0 * inv_J, p.sigma1 * inv_J, p.sigma2 * inv_J, p.sigma0 / fc_p, p.sigma0 / fc_n)
            + tuple(w / atol_q for w in Q_WEIGHTS[1:]))


def stribeck_cut(fc, dfs, vs, delta):
    """Speed [rad/s] beyond which the LuGre kernel skips exp(): it cannot change g.

    With ``x = (|v| / vs)^delta`` the kernel needs ``g = Fc + (Fs - Fc) exp(-x)`` and
    ``|v| dg/d|v| = -delta x (Fs - Fc) exp(-x)``. Beyond the returned speed both
    Stribeck terms are below ``2^-56 Fc``, less than half a unit in the last place of g,
    so adding them cannot change g or ``g - |v| dg/d|v|``: skipping exp() there changes
    no bit (the kernel then also forms the rate without a division, which moves its last
    bits only). With the default parameters it is 0.14 rad/s.

    Parameters
    ----------
    fc : float
        The smaller Coulomb level [N.m], > 0.
    dfs : float
        The larger ``Fs - Fc`` [N.m], >= 0.
    vs : float
        Stribeck velocity [rad/s], > 0.
    delta : float
        Stribeck exponent [1], > 0.
    """
    if dfs <= 0.0:
        return 0.0  # no Stribeck term: g = Fc at every velocity
    # x = ln(dfs / fc) + 56 ln 2 + ln(max(1, delta x)), a contraction: a few rounds suffice
    x = 1.0
    for _ in range(30):
        x = math.log(dfs / fc) + 56.0 * math.log(2.0) + math.log(max(1.0, delta * x))
    x += 1.0  # margin for the rounding of exp() and log()
    return vs * x ** (1.0 / delta) * (1.0 + 1e-9)


def scaled_tolerances(p):
    """``(rtol, atol_q, atol_qd, atol_z)`` of the parameters, scaled by :data:`TOLERANCE_SCALE`.

    Called on every communication step by the other laws' kernels: it forms only these four.
    """
    s = TOLERANCE_SCALE
    return (s * p.rel_tol, s * p.abs_tol_q, s * p.abs_tol_qd, s * p.abs_tol_q)


def next_step_factor(err, err_prev, rejected_before):
    """Growth factor of the next sub-step after one accepted with scaled error ``err``.

    PI controller: ``SAFETY err^-PI_EXPONENT err_prev^PI_MEMORY`` in [FAC_MIN, FAC_MAX],
    FAC_MAX when ``err`` <= :data:`ERR_FLOOR`, and at most 1 when the try before this
    one was rejected. ``err_prev`` is at least ERR_FLOOR.
    """
    if err <= ERR_FLOOR:
        fac = FAC_MAX  # an error this small says nothing about the right size
    else:
        fac = SAFETY * err ** -PI_EXPONENT * err_prev ** PI_MEMORY
    if fac > FAC_MAX:
        fac = FAC_MAX
    elif fac < FAC_MIN:
        fac = FAC_MIN
    if rejected_before and fac > 1.0:
        fac = 1.0
    return fac


def shrink_factor(err):
    """Factor of the retry after a rejected try with scaled error ``err`` > 1 (>= FAC_MIN)."""
    fac = SAFETY * err ** -0.25
    return fac if fac > FAC_MIN else FAC_MIN


def lugre_advance(q, v, z, h_sub, h, tau_app, c, start=None):
    """Advance the LuGre joint over ``h`` with the applied torque held constant.

    The right-hand side and the analytic Jacobian of :func:`servo_cosim.plant.friction.lugre_rates`
    are inlined here because this loop is the plant's cost: a few sub-steps per
    communication step, each with three right-hand-side evaluations, where Python
    function calls and tuple packing would add a large share of the time.

    Parameters
    ----------
    q, v, z : float
        Position [rad], velocity [rad/s], bristle deflection [rad] at t.
    h_sub : float
        Proposed sub-step [s] (the last one of the previous call).
    h : float
        Communication step [s], > 0.
    tau_app : float
        Applied torque tau + tau_load [N.m], held over [t, t + h].
    c : tuple
        :func:`bristle_constants` of the parameters.
    start : tuple, optional
        The ``stribeck`` value a previous call returned; used when its velocity is
        this call's ``v`` (the Stribeck term at the end of one step is that at the
        start of the next, whatever the new torque), ignored otherwise.

    Returns
    -------
    tuple
        ``(q, v, z, h_sub, n_accepted, n_rejected, F, qdd, stribeck)`` at t + h;
        ``h_sub`` is the next proposed sub-step, F [N.m] the friction torque and qdd
        [rad/s2] the acceleration at the end state with the held torque, ``stribeck``
        the Stribeck term at the end velocity, for the next call's ``start``.
    """
    (inv_J, s0, s1, s2, fc_p, dfs_p, fc_n, dfs_n, inv_vs, delta, rtol, atol_q, atol_v, atol_z, v_cut,
     s0_J, s1_J, s2_J, rate_p, rate_n, q1, q2, q3, q4) = c
    (inv_gamma, a21, a31, a32, c21, c31, c32, c41, c42, c43, m1, m2, m3, m4, mh1, mh2, mh3,
     p1, p2, p4) = _TABLEAU
    exp = math.exp
    safety, fac_min, fac_max, pi_exponent, pi_memory = SAFETY, FAC_MIN, FAC_MAX, PI_EXPONENT, PI_MEMORY
    err_floor, err_floor_memory = ERR_FLOOR, ERR_FLOOR_MEMORY
    square = delta == 2.0
    inv_vs2 = inv_vs * inv_vs
    tau_J = tau_app * inv_J  # v' = tau_J - s0_J z - s1_J z' - s2_J v
    left = h
    n_acc = n_rej = 0
    h_resume = 0.0  # sub-step to resume after landing past a kink
    err_memory = 1.0  # err_prev ** PI_MEMORY of the PI controller
    while True:
        # -- f and Jacobian at (v, z): once per state, reused by every try from it --
        if v >= 0.0:
            fc = fc_p
            dfs = dfs_p
            a = v
            s0_sgn = s0
            rate_fc = rate_p
        else:
            fc = fc_n
            dfs = dfs_n
            a = -v
            s0_sgn = -s0
            rate_fc = rate_n
        if start is not None and start[0] == v:
            e = start[1]
            a_dg = start[2]
            start = None
        elif a < v_cut:
            # Stribeck term e = (Fs - Fc) exp(-x), x = (|v| / vs)^delta, and |v| dg/d|v|
            x = a * a * inv_vs2 if square else (a * inv_vs) ** delta
            e = dfs * exp(-x)
            a_dg = -delta * e * x
        else:
            e = a_dg = 0.0
        if e == 0.0:  # g = Fc: the rate and its slope without divisions
            rate = a * rate_fc
            drate = s0_sgn / fc
        else:
            g = fc + e
            rate = s0 * a / g
            drate = s0_sgn * (g - a_dg) / (g * g)
        zd = v - rate * z
        fv = tau_J - s0_J * z - s1_J * zd - s2_J * v
        if left <= 0.0:
            break
        av = a  # |v|
        az = z if z >= 0.0 else -z
        jzv = 1.0 - drate * z
        jvv = -(s1_J * jzv + s2_J)
        jvz = s1_J * rate - s0_J
        rejected = False
        while True:  # tries from (v, z)
            if h_sub >= left:
                hs = left
            elif h_sub > 0.7 * left:
                # Split what is left in two equal sub-steps rather than leaving a sliver.
                hs = 0.5 * left
            else:
                hs = h_sub
            ih = 1.0 / hs
            w = ih * inv_gamma
            w11 = w - jvv
            w22 = w + rate
            # W = [[w11, -jvz], [-jzv, w22]];  W^-1 = [[w22, jvz], [jzv, w11]] / det
            idet = 1.0 / (w11 * w22 - jvz * jzv)
            k11 = w22 * idet
            k12 = jvz * idet
            k21 = jzv * idet
            k22 = w11 * idet
            u1v = k11 * fv + k12 * zd
            u1z = k21 * fv + k22 * zd
            # -- stage 2: f at y + a21 u1 (beyond v_cut the rate is |v| s0 / Fc) --
            v2 = v + a21 * u1v
            z2 = z + a21 * u1z
            if v2 >= 0.0:
                if v2 < v_cut:
                    zd2 = v2 - s0 * v2 / (fc_p + dfs_p * exp(-(v2 * v2 * inv_vs2 if square else (v2 * inv_vs) ** delta))) * z2
                else:
                    zd2 = v2 - rate_p * v2 * z2
            elif v2 > -v_cut:
                zd2 = v2 + s0 * v2 / (fc_n + dfs_n * exp(-(v2 * v2 * inv_vs2 if square else (-v2 * inv_vs) ** delta))) * z2
            else:
                zd2 = v2 + rate_n * v2 * z2
            c21ih = c21 * ih
            rv = tau_J - s0_J * z2 - s1_J * zd2 - s2_J * v2 + c21ih * u1v
            rz = zd2 + c21ih * u1z
            u2v = k11 * rv + k12 * rz
            u2z = k21 * rv + k22 * rz
            # -- stages 3 and 4: f at y + a31 u1 + a32 u2 --
            v3 = v + a31 * u1v + a32 * u2v
            z3 = z + a31 * u1z + a32 * u2z
            if v3 >= 0.0:
                if v3 < v_cut:
                    zd3 = v3 - s0 * v3 / (fc_p + dfs_p * exp(-(v3 * v3 * inv_vs2 if square else (v3 * inv_vs) ** delta))) * z3
                else:
                    zd3 = v3 - rate_p * v3 * z3
            elif v3 > -v_cut:
                zd3 = v3 + s0 * v3 / (fc_n + dfs_n * exp(-(v3 * v3 * inv_vs2 if square else (-v3 * inv_vs) ** delta))) * z3
            else:
                zd3 = v3 + rate_n * v3 * z3
            fv3 = tau_J - s0_J * z3 - s1_J * zd3 - s2_J * v3
            rv = fv3 + (c31 * u1v + c32 * u2v) * ih
            rz = zd3 + (c31 * u1z + c32 * u2z) * ih
            u3v = k11 * rv + k12 * rz
            u3z = k21 * rv + k22 * rz
            rv = fv3 + (c41 * u1v + c42 * u2v + c43 * u3v) * ih
            rz = zd3 + (c41 * u1z + c42 * u2z + c43 * u3z) * ih
            u4v = k11 * rv + k12 * rz
            u4z = k21 * rv + k22 * rz
            # -- error estimate (max-norm, scaled): increment minus the embedded one --
            dv = m1 * u1v + m2 * u2v + m3 * u3v + m4 * u4v
            dz = m1 * u1z + m2 * u2z + m3 * u3z + m4 * u4z
            vn = v + dv
            zn = z + dz
            err = hs * (q1 * u1v + q2 * u2v + q3 * u3v + q4 * u4v)
            if err < 0.0:
                err = -err
            a = vn if vn >= 0.0 else -vn
            b = dv - (mh1 * u1v + mh2 * u2v + mh3 * u3v)
            a = (b if b >= 0.0 else -b) / (atol_v + rtol * (av if av > a else a))
            if a > err:
                err = a
            a = zn if zn >= 0.0 else -zn
            b = dz - (mh1 * u1z + mh2 * u2z + mh3 * u3z)
            a = (b if b >= 0.0 else -b) / (atol_z + rtol * (az if az > a else a))
            if a > err:
                err = a
            if err <= 1.0:
                if v * vn < 0.0 and hs > KINK_MIN_RETAKE:
                    theta = v / (v - vn)  # linear estimate of where v = 0 in the sub-step
                    if theta < KINK_AIM_LIMIT:
                        # Crossed the kink at v = 0: retake the sub-step to end just past
                        # it, and resume the current size after it.
                        h_resume = hs
                        h_sub = hs * theta * KINK_OVERSHOOT
                        if h_sub < KINK_MIN_STEP:
                            h_sub = KINK_MIN_STEP
                        n_rej += 1
                        continue
                break
            if not err < 1e300:  # NaN or inf: shrinking the step would loop for ever
                raise FloatingPointError(f"LuGre step is not finite at v = {v}, z = {z}, tau = {tau_app}")
            n_rej += 1
            rejected = True
            h_sub = hs * shrink_factor(err)
            if h_sub < H_MIN:
                raise FloatingPointError(f"LuGre sub-step fell below {H_MIN} s at v = {v}, z = {z}")
        # -- accepted (P_3 = 0: u_3 does not enter q) --
        q += hs * (v + p1 * u1v + p2 * u2v + p4 * u4v)
        v = vn
        z = zn
        left -= hs
        n_acc += 1
        if n_acc > MAX_SUBSTEPS:
            raise too_many_substeps(h, v)
        # next_step_factor, inlined (the power of err kept for the next one)
        if err <= err_floor:
            fac = fac_max
            err_memory = err_floor_memory
        else:
            fac = safety * err ** -pi_exponent * err_memory
            err_memory = err ** pi_memory
            if fac > fac_max:
                fac = fac_max
            elif fac < fac_min:
                fac = fac_min
        if rejected and fac > 1.0:
            fac = 1.0
        hn = hs * fac
        if hs < h_sub and left <= 0.0 and h_sub > hn:
            # A sub-step shortened to end on t + h says little about the next size.
            hn = h_sub
        if h_resume > hn:
            hn = h_resume
        h_resume = 0.0
        h_sub = hn if hn < H_MAX else H_MAX
    return q, v, z, h_sub, n_acc, n_rej, s0 * z + s1 * zd + s2 * v, fv, (v, e, a_dg)


def bristle_advance(q, v, z, h_sub, h, tau_app, rates, p, kinks=(0.0,)):
    """Advance a joint with any bristle law over ``h``: the readable form of the kernel.

    Same method, controller and returns as :func:`lugre_advance`, with the
    right-hand side and Jacobian taken from ``rates`` (one of
    :data:`servo_cosim.plant.friction.BRISTLE_RATES`). Used for the Dahl and local TS laws
    (the LuGre law takes the inlined kernel; the tests check the two agree).

    Parameters
    ----------
    q, v, z, h_sub, h, tau_app : float
        As in :func:`lugre_advance`.
    rates : callable
        ``rates(v, z, tau_app, p) -> (v', z', dv'/dv, dv'/dz, dz'/dv, dz'/dz, F)``.
    p : JointParameters
    kinks : sequence of float
        Velocities [rad/s] where the right-hand side has a kink (v = 0 for |v|; the
        rule velocities of the local TS law, where alpha(v) bends). A sub-step
        crossing one is retaken to end just past it.
    """
    rtol, atol_q, atol_v, atol_z = scaled_tolerances(p)
    _, p1, p2, p3, p4 = P_WEIGHTS
    _, q1, q2, q3, q4 = Q_WEIGHTS
    left = h
    n_acc = n_rej = 0
    h_resume = 0.0
    err_prev = 1.0
    while True:
        fv, fz, jvv, jvz, jzv, jzz, friction = rates(v, z, tau_app, p)  # once per state
        if left <= 0.0:
            break
        rejected = False
        while True:  # tries from (v, z)
            hs = left if h_sub >= left else (0.5 * left if h_sub > 0.7 * left else h_sub)
            w = 1.0 / (hs * GAMMA)
            # (I / (h gamma) - Jac) u = r, solved in closed form for the 2 x 2 (v, z) block.
            w11, w12, w21, w22 = w - jvv, -jvz, -jzv, w - jzz
            idet = 1.0 / (w11 * w22 - w12 * w21)

            def solve(rv, rz):
                return (w22 * rv - w12 * rz) * idet, (w11 * rz - w21 * rv) * idet

            ih = 1.0 / hs
            u1v, u1z = solve(fv, fz)
            f2v, f2z = rates(v + A21 * u1v, z + A21 * u1z, tau_app, p)[:2]
            u2v, u2z = solve(f2v + C21 * ih * u1v, f2z + C21 * ih * u1z)
            f3v, f3z = rates(v + A31 * u1v + A32 * u2v, z + A31 * u1z + A32 * u2z, tau_app, p)[:2]
            u3v, u3z = solve(f3v + (C31 * u1v + C32 * u2v) * ih, f3z + (C31 * u1z + C32 * u2z) * ih)
            u4v, u4z = solve(f3v + (C41 * u1v + C42 * u2v + C43 * u3v) * ih,
                             f3z + (C41 * u1z + C42 * u2z + C43 * u3z) * ih)
            vn = v + M1 * u1v + M2 * u2v + M3 * u3v + M4 * u4v
            zn = z + M1 * u1z + M2 * u2z + M3 * u3z + M4 * u4z
            err = max(abs(hs * (q1 * u1v + q2 * u2v + q3 * u3v + q4 * u4v)) / atol_q,
                      abs(E1 * u1v + E2 * u2v + E3 * u3v + E4 * u4v) / (atol_v + rtol * max(abs(v), abs(vn))),
                      abs(E1 * u1z + E2 * u2z + E3 * u3z + E4 * u4z) / (atol_z + rtol * max(abs(z), abs(zn))))
            if not err < 1e300:
                raise FloatingPointError(f"bristle step is not finite at v = {v}, z = {z}, tau = {tau_app}")
            if err <= 1.0:
                theta = 1.0
                if hs > KINK_MIN_RETAKE:
                    for vk in kinks:
                        if (v - vk) * (vn - vk) < 0.0:
                            theta = min(theta, (v - vk) / (v - vn))  # linear estimate of the crossing
                if theta < KINK_AIM_LIMIT:
                    # Crossed a kink of the right-hand side: retake the sub-step to end just
                    # past it, and resume the current size after it.
                    h_resume = hs
                    h_sub = max(hs * theta * KINK_OVERSHOOT, KINK_MIN_STEP)
                    n_rej += 1
                    continue
                break
            n_rej += 1
            rejected = True
            h_sub = hs * shrink_factor(err)
            if h_sub < H_MIN:
                raise FloatingPointError(f"sub-step fell below {H_MIN} s at v = {v}, z = {z}")
        q += hs * (v + p1 * u1v + p2 * u2v + p3 * u3v + p4 * u4v)
        v, z = vn, zn
        left -= hs
        n_acc += 1
        if n_acc > MAX_SUBSTEPS:
            raise too_many_substeps(h, v)
        err = max(err, ERR_FLOOR)
        hn = hs * next_step_factor(err, err_prev, rejected)
        err_prev = err
        if hs < h_sub and left <= 0.0:
            hn = max(h_sub, hn)  # shortened to end on t + h: keep the proposal
        h_sub = min(max(hn, h_resume), H_MAX)
        h_resume = 0.0
    return q, v, z, h_sub, n_acc, n_rej, friction, fv


# ---------------------------------------------------------------------------
# Hybrid laws: static/Karnopp and GMS.
#
# State (v, x_1..x_m) plus the quadrature q, where each internal state x_i couples
# only to v (GMS element forces; m = 0 for the sliding static law). The Jacobian is
# then an "arrowhead" and (I / (h gamma) - Jac) u = r is solved in O(m).
# Mode switches are events: a sub-step whose end state has switched a mode is
# shortened by bisection until the switch time is bracketed to EVENT_TIME_TOL, the
# state at the upper end of the bracket is taken (the event has happened there), the
# modes are switched and integration goes on from that point.
# ---------------------------------------------------------------------------

# The state past the switch has run up to EVENT_TIME_TOL in the old mode; the rate jump at
# a GMS element slip (k_i v against C (a_i - F_i / g)) times 1e-9 s was the largest error
# of the GMS joint at rel_tol 1e-12 (0.02 of the 1e-6 rad bar on the paper history, which
# 1e-12 s brings to 4e-5: the joint then converges with its tolerances).
EVENT_TIME_TOL = 1e-12  # [s] width of the bracket around a mode switch
EVENT_MAX_BISECTIONS = 40
MAX_EVENTS_PER_STEP = 10000  # a guard against Zeno chattering: raise rather than hang


def _arrow_ros4(v, xs, q, hs, rhs, first=None):
    """One Rosenbrock sub-step of size hs for the arrowhead system.

    Parameters
    ----------
    v : float
        Velocity [rad/s].
    xs : list of float
        Internal states coupled to v only.
    q : float
        Position [rad].
    hs : float
        Sub-step [s].
    rhs : callable
        ``rhs(v, xs) -> (fv, fx, jvv, jvx, jxv, jxx)``: v', the x_i', dv'/dv, dv'/dx_i,
        dx_i'/dv and dx_i'/dx_i (lists for the x parts).
    first : tuple, optional
        ``rhs(v, xs)`` when the caller already has it (a retry from the same state).

    Returns
    -------
    tuple
        ``(v_new, xs_new, q_new, err_v, err_x, err_q)`` with the embedded error estimates.
    """
    fv, fx, jvv, jvx, jxv, jxx = rhs(v, xs) if first is None else first
    m = len(xs)
    w = 1.0 / (hs * GAMMA)
    d = [1.0 / (w - jxx[i]) for i in range(m)]
    schur = w - jvv - plain_sum(jvx[i] * d[i] * jxv[i] for i in range(m))

    def solve(rv, rx):
        uv = (rv + plain_sum(jvx[i] * d[i] * rx[i] for i in range(m))) / schur
        return uv, [(rx[i] + jxv[i] * uv) * d[i] for i in range(m)]

    ih = 1.0 / hs
    u1v, u1x = solve(fv, fx)
    f2v, f2x = rhs(v + A21 * u1v, [xs[i] + A21 * u1x[i] for i in range(m)])[:2]
    u2v, u2x = solve(f2v + C21 * ih * u1v, [f2x[i] + C21 * ih * u1x[i] for i in range(m)])
    f3v, f3x = rhs(v + A31 * u1v + A32 * u2v, [xs[i] + A31 * u1x[i] + A32 * u2x[i] for i in range(m)])[:2]
    u3v, u3x = solve(f3v + (C31 * u1v + C32 * u2v) * ih,
                     [f3x[i] + (C31 * u1x[i] + C32 * u2x[i]) * ih for i in range(m)])
    u4v, u4x = solve(f3v + (C41 * u1v + C42 * u2v + C43 * u3v) * ih,
                     [f3x[i] + (C41 * u1x[i] + C42 * u2x[i] + C43 * u3x[i]) * ih for i in range(m)])
    _, p1, p2, p3, p4 = P_WEIGHTS
    _, q1, q2, q3, q4 = Q_WEIGHTS
    return (v + M1 * u1v + M2 * u2v + M3 * u3v + M4 * u4v,
            [xs[i] + M1 * u1x[i] + M2 * u2x[i] + M3 * u3x[i] + M4 * u4x[i] for i in range(m)],
            q + hs * (v + p1 * u1v + p2 * u2v + p3 * u3v + p4 * u4v),
            E1 * u1v + E2 * u2v + E3 * u3v + E4 * u4v,
            [E1 * u1x[i] + E2 * u2x[i] + E3 * u3x[i] + E4 * u4x[i] for i in range(m)],
            hs * (q1 * u1v + q2 * u2v + q3 * u3v + q4 * u4v))


def _hybrid_advance(v, xs, q, h_sub, h, rhs, switched, tolerances):
    """Integrate the arrowhead system over h, stopping at the first mode switch.

    Parameters
    ----------
    v, xs, q : float, list, float
        State at t.
    h_sub, h : float
        Proposed sub-step and the time to cover [s].
    rhs : callable
        See :func:`_arrow_ros4` (the modes are frozen inside it).
    switched : callable
        ``switched(v0, xs0, v1, xs1) -> bool``: does going from the first state to the
        second switch a mode?
    tolerances : (rtol, atol_q, atol_v, atol_x)
        Already scaled by :data:`TOLERANCE_SCALE`.

    Returns
    -------
    tuple
        ``(v, xs, q, time_covered, h_sub, n_acc, n_rej, event)``; when ``event`` is True
        the state is just past a mode switch at ``time_covered`` <= h.
    """
    rtol, atol_q, atol_v, atol_x = tolerances
    covered = 0.0
    n_acc = n_rej = 0
    err_prev = 1.0
    rejected = False
    first = None  # rhs at (v, xs), kept for the retries from the same state
    while h - covered > 0.0:
        left = h - covered
        hs = left if h_sub >= left else (0.5 * left if h_sub > 0.7 * left else h_sub)
        if first is None:
            first = rhs(v, xs)
        vn, xn, qn, ev, ex, eq = _arrow_ros4(v, xs, q, hs, rhs, first)
        err = max([abs(eq) / atol_q, abs(ev) / (atol_v + rtol * max(abs(v), abs(vn)))]
                  + [abs(ex[i]) / (atol_x + rtol * max(abs(xs[i]), abs(xn[i]))) for i in range(len(xs))])
        accepted = err <= 1.0 and all(math.isfinite(x) for x in xn) and math.isfinite(vn)
        if not accepted:
            n_rej += 1
            rejected = True
            h_sub = min(hs * shrink_factor(err if math.isfinite(err) else 1e10), H_MAX)
            if h_sub < H_MIN:
                raise FloatingPointError(f"sub-step fell below {H_MIN} s at v = {v}")
            continue
        n_acc += 1
        if n_acc > MAX_SUBSTEPS:
            raise too_many_substeps(h, v)
        if switched(v, xs, vn, xn):
            # Bisect the sub-step length for the switch time; keep the state past it.
            lo, hi = 0.0, hs
            v_hi, x_hi, q_hi = vn, xn, qn
            for _ in range(EVENT_MAX_BISECTIONS):
                if hi - lo <= EVENT_TIME_TOL:
                    break
                mid = 0.5 * (lo + hi)
                vm, xm, qm = _arrow_ros4(v, xs, q, mid, rhs, first)[:3]
                if switched(v, xs, vm, xm):
                    hi, v_hi, x_hi, q_hi = mid, vm, xm, qm
                else:
                    lo = mid
            # The old sub-step size stays a good guess for after the switch.
            return v_hi, x_hi, q_hi, covered + hi, min(max(hs, h_sub), H_MAX), n_acc, n_rej, True
        v, xs, q = vn, xn, qn
        first = None
        covered += hs
        err = max(err, ERR_FLOOR)
        hn = hs * next_step_factor(err, err_prev, rejected)
        err_prev = err
        rejected = False
        if hs < h_sub and h - covered <= 0.0:
            hn = max(h_sub, hn)  # shortened to end on t + h: keep the proposal
        h_sub = min(hn, H_MAX)
    return v, xs, q, h, h_sub, n_acc, n_rej, False


# --- static (Coulomb + viscous + Stribeck) with a Karnopp stick band ---------------

def static_advance(q, v, stuck, direction, h_sub, h, tau_app, p):
    """Advance the joint with the static law over h (inputs held).

    Karnopp logic: the joint is stuck while |v| < Dv and tau_app is sub-break-away;
    stuck means v = 0 and q fixed (F = tau_app). While sliding in direction s,
    ``J v' = tau_app - s g(v) - sigma2 v``. Events inside the step: entering the band
    (|v| drops below Dv) or reaching v = 0 with a sub-break-away torque sticks the
    joint (v is set to 0, a dissipative reset); reaching v = 0 with a torque beyond
    the break-away level of the other side reverses the direction.
    Since the inputs are constant over the step, a stuck joint either breaks away
    at the start of the step or stays stuck for the whole step.

    Returns
    -------
    tuple
        ``(q, v, stuck, direction, h_sub, n_acc, n_rej)`` at t + h.
    """
    holds = breakaway_holds(tau_app, p)
    band = p.karnopp_velocity
    if not stuck and abs(v) < band and holds:
        stuck, v = True, 0.0
    if stuck:
        if holds:
            return q, 0.0, True, direction, h_sub, 0, 0
        stuck, v = False, 0.0
        direction = 1 if tau_app > 0.0 else -1  # break away toward the applied torque
    tolerances = scaled_tolerances(p)[:3] + (1.0,)  # no internal state
    covered = 0.0
    n_acc = n_rej = n_events = 0
    while h - covered > 0.0:
        s = float(direction)

        def rhs(vv, xs, s=s):
            # Levels of the sliding direction s: until the switch event, sgn(v) = s.
            vd, dvd_dv = static_sliding_rates(vv, s, tau_app, p)
            return vd, [], dvd_dv, [], [], []

        def switched(v0, x0, v1, x1, s=s):
            # Stick on entering the band (sub-break-away only) or on reaching v = 0.
            if s * v1 < 0.0:
                return True
            return holds and s * v0 >= band and s * v1 < band

        v, _, q, dt, h_sub, na, nr, event = _hybrid_advance(
            v, [], q, h_sub, h - covered, rhs, switched, tolerances)
        covered += dt
        n_acc += na
        n_rej += nr
        if n_acc > MAX_SUBSTEPS:
            raise too_many_substeps(h, v)
        if not event:
            break
        if holds:
            return q, 0.0, True, direction, h_sub, n_acc, n_rej
        n_events += 1
        if n_events > MAX_EVENTS_PER_STEP:
            raise FloatingPointError(f"static law: more than {MAX_EVENTS_PER_STEP} reversals in one step")
        # v crossed zero under a torque beyond the break-away level: slide the other way.
        direction = -direction
    return q, v, False, direction, h_sub, n_acc, n_rej


# --- GMS: generalized Maxwell-slip --------------------------------------------------

def gms_advance(q, v, forces, slipping, h_sub, h, tau_app, p):
    """Advance the joint with GMS friction over h (inputs held).

    Elements (forces F_i, modes in ``slipping``, both updated in place):
    sticking ``F_i' = k_i v``; slipping ``F_i' = sgn(v) C (a_i - F_i / s(v))`` with the
    signed Stribeck curve ``s(v) = sgn(v) g(v)``, i.e. ``F_i' = C (sgn(v) a_i - F_i / g(v))``
    (so that F_i tends to a_i s(v), which has the sign of v);
    ``J v' = tau_app - sum F_i - sigma2 v``. Switches are events: a sticking element
    starts slipping when its force in the direction of motion reaches a_i g(v)
    (:func:`servo_cosim.plant.friction.gms_slip_margin`); every slipping element sticks when v
    changes sign.

    Returns
    -------
    tuple
        ``(q, v, h_sub, n_acc, n_rej)`` at t + h.
    """
    n = p.gms_n_elements
    a = p.gms_fraction[:n]
    inv_J, s2 = 1.0 / p.J, p.sigma2
    rtol, atol_q, atol_qd, atol_z = scaled_tolerances(p)
    tolerances = (rtol, atol_q, atol_qd, atol_z * p.sigma0)
    covered = 0.0
    n_acc = n_rej = n_events = 0
    while h - covered > 0.0:
        modes = tuple(slipping)
        # The direction of the slipping elements: fixed until v changes sign (an event).
        sgn = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)

        def rhs(vv, fs, modes=modes, sgn=sgn):
            fx, jxv, jxx = gms_element_rates(vv, fs, modes, p, direction=sgn)
            return (tau_app - plain_sum(fs) - s2 * vv) * inv_J, fx, -s2 * inv_J, [-inv_J] * n, jxv, jxx

        def switched(v0, f0, v1, f1, modes=modes):
            if any(modes) and v0 * v1 < 0.0:
                return True  # reversal: the slipping elements stick
            return any(not modes[i] and gms_slip_margin(v1, f1[i], a[i], p) >= 0.0 for i in range(n))

        v, fs, q, dt, h_sub, na, nr, event = _hybrid_advance(
            v, list(forces), q, h_sub, h - covered, rhs, switched, tolerances)
        forces[:] = fs
        covered += dt
        n_acc += na
        n_rej += nr
        if n_acc > MAX_SUBSTEPS:
            raise too_many_substeps(h, v)
        if not event:
            break
        n_events += 1
        if n_events > MAX_EVENTS_PER_STEP:
            raise FloatingPointError(f"GMS: more than {MAX_EVENTS_PER_STEP} mode switches in one step")
        if any(modes) and sgn * v < 0.0:
            # Velocity reversal: every slipping element sticks.
            for i in range(n):
                slipping[i] = False
        else:
            for i in range(n):
                if not slipping[i] and gms_slip_margin(v, forces[i], a[i], p) >= 0.0:
                    slipping[i] = True
    return q, v, h_sub, n_acc, n_rej
