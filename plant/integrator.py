"""Stiff integration of the joint over one communication step.

The joint with a bristle law is the ODE on (v, z), plus the quadrature q' = v::

    J v' = tau_app - F(v, z)        z' = v + r(v) z

It is stiff in sliding (the bristle rate |r| = sigma0 |v| / g(v) reaches 1.3e4 1/s at
0.2 rad/s with the default plant) and lightly damped in presliding (the mode
sqrt(sigma0 / J) ~ 990 rad/s). Explicit methods would need sub-steps far below 1e-4 s.

Method: ROS3-type Rosenbrock (linearly implicit Runge-Kutta) of order 3 with an
embedded order-2 solution, 3 stages, 2 right-hand-side evaluations (stages 2 and 3
evaluate f at the same point) and one analytic Jacobian per sub-step. Its stability
function is L-stable (R(inf) = 0), so stiff bristle transients are damped in one
sub-step whatever h |r|. The coefficients below were derived for this project from the
order conditions of Hairer & Wanner (Solving ODEs II, section IV.7) with
gamma = 0.43586652150845899942 (the root of 6 g^3 - 18 g^2 + 9 g - 1 that makes a
3-stage order-3 method L-stable), alpha_2 = alpha_3 = gamma, gamma_31 = 0,
gamma_2 = 0.24291996454816804, and an embedded solution with R_hat(inf) = -0.44;
``tests/test_plant_integrator.py`` checks orders 3 and 2 numerically. They are
written in the usual "u" form that avoids Jacobian-vector products::

    (I / (h gamma) - Jac) u_i = f(y + sum_j a_ij u_j) + sum_j (c_ij / h) u_j
    y_new = y + sum_i m_i u_i          error estimate = sum_i e_i u_i

Step-size control: the error is measured per component against
``atol + rtol |y|`` (q: absolute only, its size says nothing about its accuracy),
the step is accepted when the max-norm is <= 1, and the next sub-step is
``0.9 err^(-1/3)`` times the current one, clamped to [0.2, 5]. The right-hand side
has a kink at v = 0 (|v| in the bristle rate, and the asymmetric levels): a sub-step
that straddles it is only first-order accurate there, and its error estimate is not
reliable. So a sub-step whose velocity changes sign is retaken, shortened to end just
past the (linearly estimated) crossing; the next one starts on the new side with that
side's Jacobian. This costs about one extra sub-step per velocity reversal and cut
the error of the lightly damped Dahl joint under random torques by three decades.
The last proposed sub-step is returned and kept by the joint across communication
steps (it is part of the state), so a new step starts at the right size.

The Dahl and local TS laws use :func:`bristle_advance`, the same method with the
right-hand side from :mod:`plant.friction` (the TS law also has kinks at its rule
velocities, treated the same way). The hybrid laws (static/Karnopp in
:func:`static_advance`, GMS in :func:`gms_advance`) use the same tableau on an
"arrowhead" system in :func:`_hybrid_advance`, with event location for mode switches.

Standard library only: this module runs inside the FMU.
"""
import math

from .friction import breakaway_holds, gms_element_rates, gms_slip_margin, static_sliding_rates

# --- Rosenbrock tableau ("u" form) -------------------------------------------------
GAMMA = 0.43586652150845899942
# a21 = a31 = 1, a32 = 0: stages 2 and 3 evaluate f at y + u1.
C21 = -1.0156171083877702092
C31 = 4.0759956452537699825
C32 = 9.2076794298330791242
M1 = 1.0
M2 = 6.1697947043828245593
M3 = -0.42772256543218573326
E1 = -0.44353115631908778802  # m - m_hat
E2 = 2.5795380605827077450
E3 = -0.19829452940428156128

SAFETY = 0.9
FAC_MIN = 0.2
FAC_MAX = 5.0
H_MAX = 0.1  # largest sub-step [s]
# A sub-step whose velocity changes sign is retaken, shortened to end just past the
# linear estimate of the crossing (KINK_OVERSHOOT of it), unless the crossing is
# already at its end (theta >= KINK_AIM_LIMIT). The next sub-step then starts on the
# new side of the kink with the Jacobian of that side: order 3 is kept on both sides
# instead of the order-1 error of a sub-step straddling the kink.
# The sub-step after the landing one resumes the size of the sub-step that crossed.
# Landing sub-steps are at least KINK_MIN_STEP; sub-steps below KINK_MIN_RETAKE are not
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
        Fs_neg - Fc_neg, 1/vs, delta, rtol, atol_q, atol_qd, atol_z)``.
    """
    return (1.0 / p.J, p.sigma0, p.sigma1, p.sigma2, p.Fc_pos, p.Fs_pos - p.Fc_pos,
            p.Fc_neg, p.Fs_neg - p.Fc_neg, 1.0 / p.vs, p.stribeck_exponent,
            p.rel_tol, p.abs_tol_q, p.abs_tol_qd, p.abs_tol_q)


def lugre_advance(q, v, z, h_sub, h, tau_app, c):
    """Advance the LuGre joint over ``h`` with the applied torque held constant.

    The right-hand side and the analytic Jacobian of :func:`plant.friction.lugre_rates`
    are inlined here because this loop is the plant's cost: a few sub-steps per
    communication step, each with two right-hand-side evaluations, where Python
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

    Returns
    -------
    tuple
        ``(q, v, z, h_sub, n_accepted, n_rejected)`` at t + h; ``h_sub`` is the next
        proposed sub-step.
    """
    (inv_J, s0, s1, s2, fc_p, dfs_p, fc_n, dfs_n, inv_vs, delta,
     rtol, atol_q, atol_v, atol_z) = c
    square = delta == 2.0
    inv_vs2 = inv_vs * inv_vs
    left = h
    n_acc = n_rej = 0
    h_resume = 0.0  # sub-step to resume after landing past a kink
    while left > 0.0:
        if h_sub >= left:
            hs = left
        elif h_sub > 0.7 * left:
            # Split what is left in two equal sub-steps rather than leaving a sliver.
            hs = 0.5 * left
        else:
            hs = h_sub
        # -- stage 1: f and Jacobian at (v, z) --
        if v >= 0.0:
            fc = fc_p
            dfs = dfs_p
            a = v
            sgn = 1.0
        else:
            fc = fc_n
            dfs = dfs_n
            a = -v
            sgn = -1.0
        if square:
            x2 = a * a * inv_vs2
            e = dfs * math.exp(-x2)
            dg = -2.0 * e * a * inv_vs2  # dg/d|v|
        else:
            x = a * inv_vs
            if x > 0.0:
                xd = x ** delta
                e = dfs * math.exp(-xd)
                dg = -delta * e * xd / a
            else:
                e = dfs
                dg = 0.0
        g = fc + e
        rate = s0 * a / g
        drate = sgn * s0 * (g - a * dg) / (g * g)
        zd = v - rate * z
        fv = (tau_app - s0 * z - s1 * zd - s2 * v) * inv_J
        jzv = 1.0 - drate * z
        jvv = -(s1 * jzv + s2) * inv_J
        jvz = -(s0 - s1 * rate) * inv_J
        w = 1.0 / (hs * GAMMA)
        w11 = w - jvv
        w22 = w + rate
        # W = [[w11, -jvz], [-jzv, w22]];  W^-1 = [[w22, jvz], [jzv, w11]] / det
        idet = 1.0 / (w11 * w22 - jvz * jzv)
        k11 = w22 * idet
        k12 = jvz * idet
        k21 = jzv * idet
        k22 = w11 * idet
        hw = 1.0 / w  # = h gamma
        u1v = k11 * fv + k12 * zd
        u1z = k21 * fv + k22 * zd
        u1q = (v + u1v) * hw
        # -- stages 2 and 3: f at (v + u1v, z + u1z) --
        v2 = v + u1v
        z2 = z + u1z
        if v2 >= 0.0:
            fc = fc_p
            dfs = dfs_p
            a = v2
        else:
            fc = fc_n
            dfs = dfs_n
            a = -v2
        if square:
            g = fc + dfs * math.exp(-a * a * inv_vs2)
        else:
            g = fc + dfs * math.exp(-(a * inv_vs) ** delta)
        zd2 = v2 - s0 * a / g * z2
        fv2 = (tau_app - s0 * z2 - s1 * zd2 - s2 * v2) * inv_J
        ih = 1.0 / hs
        cv = C21 * ih
        rv = fv2 + cv * u1v
        rz = zd2 + cv * u1z
        u2v = k11 * rv + k12 * rz
        u2z = k21 * rv + k22 * rz
        u2q = (v2 + cv * u1q + u2v) * hw
        c1 = C31 * ih
        c2 = C32 * ih
        rv = fv2 + c1 * u1v + c2 * u2v
        rz = zd2 + c1 * u1z + c2 * u2z
        u3v = k11 * rv + k12 * rz
        u3z = k21 * rv + k22 * rz
        u3q = (v2 + c1 * u1q + c2 * u2q + u3v) * hw
        # -- error estimate (max-norm, scaled) --
        vn = v + M1 * u1v + M2 * u2v + M3 * u3v
        zn = z + M1 * u1z + M2 * u2z + M3 * u3z
        ev = E1 * u1v + E2 * u2v + E3 * u3v
        ez = E1 * u1z + E2 * u2z + E3 * u3z
        eq = E1 * u1q + E2 * u2q + E3 * u3q
        err = abs(eq) / atol_q
        a = abs(ev) / (atol_v + rtol * (abs(v) if abs(v) > abs(vn) else abs(vn)))
        if a > err:
            err = a
        a = abs(ez) / (atol_z + rtol * (abs(z) if abs(z) > abs(zn) else abs(zn)))
        if a > err:
            err = a
        if err <= 1.0 and v * vn < 0.0 and hs > KINK_MIN_RETAKE:
            theta = v / (v - vn)  # linear estimate of where v = 0 in the sub-step
            if theta < KINK_AIM_LIMIT:
                # Crossed the kink at v = 0: retake the sub-step to end just past it,
                # and resume the current size after it.
                h_resume = hs
                h_sub = hs * theta * KINK_OVERSHOOT
                if h_sub < KINK_MIN_STEP:
                    h_sub = KINK_MIN_STEP
                n_rej += 1
                continue
        if err <= 1.0:
            q += M1 * u1q + M2 * u2q + M3 * u3q
            v = vn
            z = zn
            left -= hs
            n_acc += 1
            if n_acc > MAX_SUBSTEPS:
                raise too_many_substeps(h, v)
            if err < 1e-4:
                fac = FAC_MAX
            else:
                fac = SAFETY * err ** -0.3333333333333333
                if fac > FAC_MAX:
                    fac = FAC_MAX
            hn = hs * fac
            if hs < h_sub and left <= 0.0 and h_sub > hn:
                # A sub-step shortened to end on t + h says little about the next size.
                hn = h_sub
            if h_resume > hn:
                hn = h_resume
            h_resume = 0.0
            hs = hn
        else:
            if not err < 1e300:  # NaN or inf: shrinking the step would loop for ever
                raise FloatingPointError(f"LuGre step is not finite at v = {v}, z = {z}, tau = {tau_app}")
            n_rej += 1
            fac = SAFETY * err ** -0.3333333333333333
            if fac < FAC_MIN:
                fac = FAC_MIN
            hs *= fac
        h_sub = hs if hs < H_MAX else H_MAX
        if h_sub < H_MIN:
            raise FloatingPointError(f"LuGre sub-step fell below {H_MIN} s at v = {v}, z = {z}")
    return q, v, z, h_sub, n_acc, n_rej


def _step_factor(err, accepted):
    """Sub-step growth factor from the scaled error of the last try."""
    if accepted:
        if err < 1e-4:
            return FAC_MAX
        fac = SAFETY * err ** -0.3333333333333333
        return fac if fac < FAC_MAX else FAC_MAX
    fac = SAFETY * err ** -0.3333333333333333
    return fac if fac > FAC_MIN else FAC_MIN


def bristle_advance(q, v, z, h_sub, h, tau_app, rates, p, kinks=(0.0,)):
    """Advance a joint with any bristle law over ``h``: the readable form of the kernel.

    Same method, controller and returns as :func:`lugre_advance`, with the
    right-hand side and Jacobian taken from ``rates`` (one of
    :data:`plant.friction.BRISTLE_RATES`). Used for the Dahl and local TS laws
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
    rtol, atol_q, atol_v, atol_z = p.rel_tol, p.abs_tol_q, p.abs_tol_qd, p.abs_tol_q
    left = h
    n_acc = n_rej = 0
    h_resume = 0.0
    while left > 0.0:
        hs = left if h_sub >= left else (0.5 * left if h_sub > 0.7 * left else h_sub)
        fv, fz, jvv, jvz, jzv, jzz, _ = rates(v, z, tau_app, p)
        w = 1.0 / (hs * GAMMA)
        # (I / (h gamma) - Jac) u = r, solved in closed form for the 2 x 2 (v, z) block;
        # the q row (q' = v) then gives u_q = h gamma (r_q + u_v).
        w11, w12, w21, w22 = w - jvv, -jvz, -jzv, w - jzz
        idet = 1.0 / (w11 * w22 - w12 * w21)
        hw = hs * GAMMA

        def solve(rv, rz, rq):
            uv = (w22 * rv - w12 * rz) * idet
            uz = (w11 * rz - w21 * rv) * idet
            return uv, uz, (rq + uv) * hw

        u1v, u1z, u1q = solve(fv, fz, v)
        v2, z2 = v + u1v, z + u1z
        fv2, fz2 = rates(v2, z2, tau_app, p)[:2]
        ih = 1.0 / hs
        u2v, u2z, u2q = solve(fv2 + C21 * ih * u1v, fz2 + C21 * ih * u1z, v2 + C21 * ih * u1q)
        u3v, u3z, u3q = solve(fv2 + (C31 * u1v + C32 * u2v) * ih, fz2 + (C31 * u1z + C32 * u2z) * ih,
                              v2 + (C31 * u1q + C32 * u2q) * ih)
        vn = v + M1 * u1v + M2 * u2v + M3 * u3v
        zn = z + M1 * u1z + M2 * u2z + M3 * u3z
        err = max(abs(E1 * u1q + E2 * u2q + E3 * u3q) / atol_q,
                  abs(E1 * u1v + E2 * u2v + E3 * u3v) / (atol_v + rtol * max(abs(v), abs(vn))),
                  abs(E1 * u1z + E2 * u2z + E3 * u3z) / (atol_z + rtol * max(abs(z), abs(zn))))
        if not err < 1e300:
            raise FloatingPointError(f"bristle step is not finite at v = {v}, z = {z}, tau = {tau_app}")
        accepted = err <= 1.0
        fac = _step_factor(err, accepted)
        if accepted and hs > KINK_MIN_RETAKE:
            theta = 1.0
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
        if accepted:
            q += M1 * u1q + M2 * u2q + M3 * u3q
            v, z = vn, zn
            left -= hs
            n_acc += 1
            if n_acc > MAX_SUBSTEPS:
                raise too_many_substeps(h, v)
            hn = hs * fac
            if hs < h_sub and left <= 0.0:
                hn = max(h_sub, hn)  # shortened to end on t + h: keep the proposal
            hs = max(hn, h_resume)
            h_resume = 0.0
        else:
            n_rej += 1
            hs *= fac
        h_sub = min(hs, H_MAX)
        if h_sub < H_MIN:
            raise FloatingPointError(f"sub-step fell below {H_MIN} s at v = {v}, z = {z}")
    return q, v, z, h_sub, n_acc, n_rej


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

EVENT_TIME_TOL = 1e-9  # [s] width of the bracket around a mode switch
EVENT_MAX_BISECTIONS = 40
MAX_EVENTS_PER_STEP = 10000  # a guard against Zeno chattering: raise rather than hang


def _arrow_ros3(v, xs, q, hs, rhs):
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

    Returns
    -------
    tuple
        ``(v_new, xs_new, q_new, err_v, err_x, err_q)`` with the embedded error estimates.
    """
    fv, fx, jvv, jvx, jxv, jxx = rhs(v, xs)
    m = len(xs)
    w = 1.0 / (hs * GAMMA)
    hw = hs * GAMMA
    d = [1.0 / (w - jxx[i]) for i in range(m)]
    schur = w - jvv - sum(jvx[i] * d[i] * jxv[i] for i in range(m))

    def solve(rv, rx, rq):
        uv = (rv + sum(jvx[i] * d[i] * rx[i] for i in range(m))) / schur
        ux = [(rx[i] + jxv[i] * uv) * d[i] for i in range(m)]
        return uv, ux, (rq + uv) * hw

    u1v, u1x, u1q = solve(fv, fx, v)
    v2 = v + u1v
    x2 = [xs[i] + u1x[i] for i in range(m)]
    fv2, fx2 = rhs(v2, x2)[:2]
    ih = 1.0 / hs
    c = C21 * ih
    u2v, u2x, u2q = solve(fv2 + c * u1v, [fx2[i] + c * u1x[i] for i in range(m)], v2 + c * u1q)
    c1, c2 = C31 * ih, C32 * ih
    u3v, u3x, u3q = solve(fv2 + c1 * u1v + c2 * u2v,
                          [fx2[i] + c1 * u1x[i] + c2 * u2x[i] for i in range(m)],
                          v2 + c1 * u1q + c2 * u2q)
    return (v + M1 * u1v + M2 * u2v + M3 * u3v,
            [xs[i] + M1 * u1x[i] + M2 * u2x[i] + M3 * u3x[i] for i in range(m)],
            q + M1 * u1q + M2 * u2q + M3 * u3q,
            E1 * u1v + E2 * u2v + E3 * u3v,
            [E1 * u1x[i] + E2 * u2x[i] + E3 * u3x[i] for i in range(m)],
            E1 * u1q + E2 * u2q + E3 * u3q)


def _hybrid_advance(v, xs, q, h_sub, h, rhs, switched, tolerances):
    """Integrate the arrowhead system over h, stopping at the first mode switch.

    Parameters
    ----------
    v, xs, q : float, list, float
        State at t.
    h_sub, h : float
        Proposed sub-step and the time to cover [s].
    rhs : callable
        See :func:`_arrow_ros3` (the modes are frozen inside it).
    switched : callable
        ``switched(v0, xs0, v1, xs1) -> bool``: does going from the first state to the
        second switch a mode?
    tolerances : (rtol, atol_q, atol_v, atol_x)

    Returns
    -------
    tuple
        ``(v, xs, q, time_covered, h_sub, n_acc, n_rej, event)``; when ``event`` is True
        the state is just past a mode switch at ``time_covered`` <= h.
    """
    rtol, atol_q, atol_v, atol_x = tolerances
    covered = 0.0
    n_acc = n_rej = 0
    while h - covered > 0.0:
        left = h - covered
        hs = left if h_sub >= left else (0.5 * left if h_sub > 0.7 * left else h_sub)
        vn, xn, qn, ev, ex, eq = _arrow_ros3(v, xs, q, hs, rhs)
        err = max([abs(eq) / atol_q, abs(ev) / (atol_v + rtol * max(abs(v), abs(vn)))]
                  + [abs(ex[i]) / (atol_x + rtol * max(abs(xs[i]), abs(xn[i]))) for i in range(len(xs))])
        accepted = err <= 1.0 and all(math.isfinite(x) for x in xn) and math.isfinite(vn)
        if not math.isfinite(err):
            err = 1e10
        fac = _step_factor(err, accepted)
        if not accepted:
            n_rej += 1
            h_sub = min(hs * fac, H_MAX)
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
                vm, xm, qm = _arrow_ros3(v, xs, q, mid, rhs)[:3]
                if switched(v, xs, vm, xm):
                    hi, v_hi, x_hi, q_hi = mid, vm, xm, qm
                else:
                    lo = mid
            # The old sub-step size stays a good guess for after the switch.
            return v_hi, x_hi, q_hi, covered + hi, min(max(hs, h_sub), H_MAX), n_acc, n_rej, True
        v, xs, q = vn, xn, qn
        covered += hs
        if hs < h_sub and h - covered <= 0.0:
            h_sub = min(max(h_sub, hs * fac), H_MAX)
        else:
            h_sub = min(hs * fac, H_MAX)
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
    tolerances = (p.rel_tol, p.abs_tol_q, p.abs_tol_qd, 1.0)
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
    (:func:`plant.friction.gms_slip_margin`); every slipping element sticks when v
    changes sign.

    Returns
    -------
    tuple
        ``(q, v, h_sub, n_acc, n_rej)`` at t + h.
    """
    n = p.gms_n_elements
    a = p.gms_fraction[:n]
    inv_J, s2 = 1.0 / p.J, p.sigma2
    tolerances = (p.rel_tol, p.abs_tol_q, p.abs_tol_qd, p.abs_tol_q * p.sigma0)
    covered = 0.0
    n_acc = n_rej = n_events = 0
    while h - covered > 0.0:
        modes = tuple(slipping)
        # The direction of the slipping elements: fixed until v changes sign (an event).
        sgn = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)

        def rhs(vv, fs, modes=modes, sgn=sgn):
            fx, jxv, jxx = gms_element_rates(vv, fs, modes, p, direction=sgn)
            return (tau_app - sum(fs) - s2 * vv) * inv_J, fx, -s2 * inv_J, [-inv_J] * n, jxv, jxx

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
