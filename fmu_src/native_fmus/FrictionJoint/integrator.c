/*
 * Stiff integration of the joint over one communication step: plant/integrator.py in C,
 * the same 4-stage Rosenbrock method, step control, kink retakes and event location,
 * with every float operation in the Python order (the docstrings there explain the method).
 */
#include <math.h>
#include <stdio.h>

#include "joint.h"

/* --- Rosenbrock tableau ("u" form) --- */
#define GAMMA 0.572816062482135
#define A21 2.0
#define A31 1.8679365488327886
#define A32 0.23444658270656443
#define C21 -7.137649921358899
#define C31 2.5809050609676256
#define C32 0.6516176221491865
#define C41 -2.1370856359709554
#define C42 -0.3214779765947208
#define C43 -0.694966971387728
#define M1 2.25556876204963
#define M2 0.2870682268671992
#define M3 0.4353162640266005
#define M4 1.09351700401202
#define E1 0.2815459077927174
#define E2 0.07277602054584409
#define E3 0.10821397880420514
#define E4 1.09351700401202

#define TOLERANCE_SCALE 0.7
#define SAFETY 0.9
#define FAC_MIN 0.2
#define FAC_MAX 5.0
#define PI_EXPONENT (0.7 / 4.0)
#define PI_MEMORY (0.4 / 4.0)
#define ERR_FLOOR 1e-4
#define H_MAX 0.1
#define KINK_OVERSHOOT 1.01
#define KINK_AIM_LIMIT 0.98
#define KINK_MIN_STEP 1e-12
#define KINK_MIN_RETAKE 2e-12
#define H_MIN 1e-14
#define MAX_SUBSTEPS 100000
#define EVENT_TIME_TOL 1e-12
#define EVENT_MAX_BISECTIONS 40
#define MAX_EVENTS_PER_STEP 10000

/* ERR_FLOOR ** PI_MEMORY with the run-time pow() (volatile: no compile-time rounding). */
static double err_floor_memory(void)
{
    volatile double floor = ERR_FLOOR;
    return pow(floor, PI_MEMORY);
}

/* plant.integrator._q_weights: the q row's weights P_0..P_4 (m = M) or Q_0..Q_4 (m = E). */
static void q_weights(const double m[4], double out[5])
{
    const double stage_v[4][5] = {{1.0, 0.0, 0.0, 0.0, 0.0}, {1.0, A21, 0.0, 0.0, 0.0},
                                  {1.0, A31, A32, 0.0, 0.0}, {1.0, A31, A32, 0.0, 0.0}};
    const double c[4][3] = {{0.0}, {C21}, {C31, C32}, {C41, C42, C43}};
    double u[4][5];
    for (int i = 0; i < 4; i++)
        for (int k = 0; k < 5; k++) {
            double total = 0.0;
            for (int j = 0; j < i; j++)
                total += c[i][j] * u[j][k];
            u[i][k] = GAMMA * (stage_v[i][k] + (k == i + 1 ? 1.0 : 0.0) + total);
        }
    for (int k = 0; k < 5; k++) {
        double total = 0.0;
        for (int i = 0; i < 4; i++)
            total += m[i] * u[i][k];
        out[k] = total;
    }
}

static void p_weights_of(double out[5])
{
    const double m[4] = {M1, M2, M3, M4};
    q_weights(m, out);
}

static void q_weights_of(double out[5])
{
    const double e[4] = {E1, E2, E3, E4};
    q_weights(e, out);
}

static _Noreturn void too_many_substeps(double h, double v, Failure *failure)
{
    char hr[32], vg[40];
    if (isnan(v))
        snprintf(vg, sizeof vg, "nan");
    else
        snprintf(vg, sizeof vg, "%.6g", v);
    joint_fail(failure,
               "the joint needed more than %d internal sub-steps in one communication step of %s s (v = %s "
               "rad/s): the loop has diverged or the parameters make the joint far faster than the step (check "
               "J, sigma0, sigma1); use a smaller step or stabilize the controller",
               MAX_SUBSTEPS, repr(h, hr), vg);
}

/* plant.integrator.scaled_tolerances: (rtol, atol_q, atol_qd, atol_z). */
static void scaled_tolerances(const FrictionJointParameters *p, double t[4])
{
    double s = TOLERANCE_SCALE;
    t[0] = s * p->rel_tol;
    t[1] = s * p->abs_tol_q;
    t[2] = s * p->abs_tol_qd;
    t[3] = s * p->abs_tol_q;
}

static double next_step_factor(double err, double err_prev, int rejected_before, Failure *failure)
{
    double fac;
    if (err <= ERR_FLOOR)
        fac = FAC_MAX;
    else
        fac = SAFETY * py_pow(err, -PI_EXPONENT, failure) * py_pow(err_prev, PI_MEMORY, failure);
    if (fac > FAC_MAX)
        fac = FAC_MAX;
    else if (fac < FAC_MIN)
        fac = FAC_MIN;
    if (rejected_before && fac > 1.0)
        fac = 1.0;
    return fac;
}

static double shrink_factor(double err, Failure *failure)
{
    double fac = SAFETY * py_pow(err, -0.25, failure);
    return fac > FAC_MIN ? fac : FAC_MIN;
}

/* plant.integrator.stribeck_cut */
static double stribeck_cut(double fc, double dfs, double vs, double delta)
{
    if (dfs <= 0.0)
        return 0.0;
    volatile double two = 2.0; /* log(2) at run time, as Python has it */
    double x = 1.0;
    for (int i = 0; i < 30; i++)
        x = log(dfs / fc) + 56.0 * log(two) + log(py_max(1.0, delta * x));
    x += 1.0;
    return vs * pow(x, 1.0 / delta) * (1.0 + 1e-9);
}

void bristle_constants(const FrictionJointParameters *p, double *c)
{
    double inv_J = 1.0 / p->J;
    double fc_p = p->Fc_pos, dfs_p = p->Fs_pos - p->Fc_pos, fc_n = p->Fc_neg, dfs_n = p->Fs_neg - p->Fc_neg;
    double t[4], w[5];
    scaled_tolerances(p, t);
    q_weights_of(w);
    c[K_INV_J] = inv_J;
    c[K_S0] = p->sigma0;
    c[K_S1] = p->sigma1;
    c[K_S2] = p->sigma2;
    c[K_FC_P] = fc_p;
    c[K_DFS_P] = dfs_p;
    c[K_FC_N] = fc_n;
    c[K_DFS_N] = dfs_n;
    c[K_INV_VS] = 1.0 / p->vs;
    c[K_DELTA] = p->stribeck_exponent;
    c[K_RTOL] = t[0];
    c[K_ATOL_Q] = t[1];
    c[K_ATOL_V] = t[2];
    c[K_ATOL_Z] = t[3];
    c[K_V_CUT] = stribeck_cut(py_min(fc_p, fc_n), py_max(dfs_p, dfs_n), p->vs, p->stribeck_exponent);
    c[K_S0_J] = p->sigma0 * inv_J;
    c[K_S1_J] = p->sigma1 * inv_J;
    c[K_S2_J] = p->sigma2 * inv_J;
    c[K_RATE_P] = p->sigma0 / fc_p;
    c[K_RATE_N] = p->sigma0 / fc_n;
    for (int k = 1; k <= 4; k++)
        c[K_Q1 + k - 1] = w[k] / t[1];
    double pw[5];
    p_weights_of(pw);
    c[K_P1] = pw[1];
    c[K_P2] = pw[2];
    c[K_P4] = pw[4];
    c[K_ERR_FLOOR_MEMORY] = err_floor_memory();
}

/* The Stribeck-term exponent x = (|v| / vs)^delta of the LuGre kernel. */
static inline double kernel_x(double a, double inv_vs, double inv_vs2, int square, double delta,
                              Failure *failure)
{
    return square ? a * a * inv_vs2 : py_pow(a * inv_vs, delta, failure);
}

void lugre_advance(JointState *s, double h, double tau_app, const double *c, Failure *failure, double *F_out,
                   double *qdd_out)
{
    const double inv_J = c[K_INV_J], s0 = c[K_S0], s1 = c[K_S1], s2 = c[K_S2], fc_p = c[K_FC_P],
                 dfs_p = c[K_DFS_P], fc_n = c[K_FC_N], dfs_n = c[K_DFS_N], inv_vs = c[K_INV_VS],
                 delta = c[K_DELTA], rtol = c[K_RTOL], atol_v = c[K_ATOL_V], atol_z = c[K_ATOL_Z],
                 v_cut = c[K_V_CUT], s0_J = c[K_S0_J], s1_J = c[K_S1_J], s2_J = c[K_S2_J], rate_p = c[K_RATE_P],
                 rate_n = c[K_RATE_N], q1 = c[K_Q1], q2 = c[K_Q2], q3 = c[K_Q3], q4 = c[K_Q4];
    const double inv_gamma = 1.0 / GAMMA, a21 = A21, a31 = A31, a32 = A32, c21 = C21, c31 = C31, c32 = C32,
                 c41 = C41, c42 = C42, c43 = C43, m1 = M1, m2 = M2, m3 = M3, m4 = M4, mh1 = M1 - E1,
                 mh2 = M2 - E2, mh3 = M3 - E3, p1 = c[K_P1], p2 = c[K_P2], p4 = c[K_P4];
    const double err_floor_mem = c[K_ERR_FLOOR_MEMORY];
    const int square = delta == 2.0;
    const double inv_vs2 = inv_vs * inv_vs;
    const double tau_J = tau_app * inv_J;
    double q = s->q, v = s->v, z = s->z, h_sub = s->h_sub;
    int has_start = s->has_stribeck;
    double start[3] = {s->stribeck[0], s->stribeck[1], s->stribeck[2]};
    double left = h;
    long n_acc = 0, n_rej = 0;
    double h_resume = 0.0;
    double err_memory = 1.0;
    double e, a_dg, a, zd, fv;
    for (;;) {
        double fc, dfs, s0_sgn, rate_fc;
        if (v >= 0.0) {
            fc = fc_p;
            dfs = dfs_p;
            a = v;
            s0_sgn = s0;
            rate_fc = rate_p;
        } else {
            fc = fc_n;
            dfs = dfs_n;
            a = -v;
            s0_sgn = -s0;
            rate_fc = rate_n;
        }
        if (has_start && start[0] == v) {
            e = start[1];
            a_dg = start[2];
            has_start = 0;
        } else if (a < v_cut) {
            double x = kernel_x(a, inv_vs, inv_vs2, square, delta, failure);
            e = dfs * exp(-x);
            a_dg = -delta * e * x;
        } else {
            e = a_dg = 0.0;
        }
        double rate, drate;
        if (e == 0.0) {
            rate = a * rate_fc;
            drate = s0_sgn / fc;
        } else {
            double g = fc + e;
            rate = s0 * a / g;
            drate = s0_sgn * (g - a_dg) / (g * g);
        }
        zd = v - rate * z;
        fv = tau_J - s0_J * z - s1_J * zd - s2_J * v;
        if (left <= 0.0)
            break;
        double av = a;
        double az = z >= 0.0 ? z : -z;
        double jzv = 1.0 - drate * z;
        double jvv = -(s1_J * jzv + s2_J);
        double jvz = s1_J * rate - s0_J;
        int rejected = 0;
        double hs, u1v, u2v, u4v, vn, zn, err;
        for (;;) {
            if (h_sub >= left)
                hs = left;
            else if (h_sub > 0.7 * left)
                hs = 0.5 * left;
            else
                hs = h_sub;
            double ih = 1.0 / hs;
            double w = ih * inv_gamma;
            double w11 = w - jvv;
            double w22 = w + rate;
            double idet = py_div(1.0, w11 * w22 - jvz * jzv, failure);
            double k11 = w22 * idet, k12 = jvz * idet, k21 = jzv * idet, k22 = w11 * idet;
            u1v = k11 * fv + k12 * zd;
            double u1z = k21 * fv + k22 * zd;
            /* stage 2 */
            double v2 = v + a21 * u1v;
            double z2 = z + a21 * u1z;
            double zd2;
            if (v2 >= 0.0) {
                if (v2 < v_cut)
                    zd2 = v2 - s0 * v2 / (fc_p + dfs_p * exp(-kernel_x(v2, inv_vs, inv_vs2, square, delta, failure)))
                                   * z2;
                else
                    zd2 = v2 - rate_p * v2 * z2;
            } else if (v2 > -v_cut) {
                zd2 = v2 + s0 * v2 / (fc_n + dfs_n * exp(-kernel_x(-v2, inv_vs, inv_vs2, square, delta, failure)))
                               * z2;
            } else {
                zd2 = v2 + rate_n * v2 * z2;
            }
            double c21ih = c21 * ih;
            double rv = tau_J - s0_J * z2 - s1_J * zd2 - s2_J * v2 + c21ih * u1v;
            double rz = zd2 + c21ih * u1z;
            u2v = k11 * rv + k12 * rz;
            double u2z = k21 * rv + k22 * rz;
            /* stages 3 and 4 */
            double v3 = v + a31 * u1v + a32 * u2v;
            double z3 = z + a31 * u1z + a32 * u2z;
            double zd3;
            if (v3 >= 0.0) {
                if (v3 < v_cut)
                    zd3 = v3 - s0 * v3 / (fc_p + dfs_p * exp(-kernel_x(v3, inv_vs, inv_vs2, square, delta, failure)))
                                   * z3;
                else
                    zd3 = v3 - rate_p * v3 * z3;
            } else if (v3 > -v_cut) {
                zd3 = v3 + s0 * v3 / (fc_n + dfs_n * exp(-kernel_x(-v3, inv_vs, inv_vs2, square, delta, failure)))
                               * z3;
            } else {
                zd3 = v3 + rate_n * v3 * z3;
            }
            double fv3 = tau_J - s0_J * z3 - s1_J * zd3 - s2_J * v3;
            rv = fv3 + (c31 * u1v + c32 * u2v) * ih;
            rz = zd3 + (c31 * u1z + c32 * u2z) * ih;
            double u3v = k11 * rv + k12 * rz;
            double u3z = k21 * rv + k22 * rz;
            rv = fv3 + (c41 * u1v + c42 * u2v + c43 * u3v) * ih;
            rz = zd3 + (c41 * u1z + c42 * u2z + c43 * u3z) * ih;
            u4v = k11 * rv + k12 * rz;
            double u4z = k21 * rv + k22 * rz;
            /* error estimate */
            double dv = m1 * u1v + m2 * u2v + m3 * u3v + m4 * u4v;
            double dz = m1 * u1z + m2 * u2z + m3 * u3z + m4 * u4z;
            vn = v + dv;
            zn = z + dz;
            err = hs * (q1 * u1v + q2 * u2v + q3 * u3v + q4 * u4v);
            if (err < 0.0)
                err = -err;
            double aa = vn >= 0.0 ? vn : -vn;
            double b = dv - (mh1 * u1v + mh2 * u2v + mh3 * u3v);
            aa = (b >= 0.0 ? b : -b) / (atol_v + rtol * (av > aa ? av : aa));
            if (aa > err)
                err = aa;
            aa = zn >= 0.0 ? zn : -zn;
            b = dz - (mh1 * u1z + mh2 * u2z + mh3 * u3z);
            aa = (b >= 0.0 ? b : -b) / (atol_z + rtol * (az > aa ? az : aa));
            if (aa > err)
                err = aa;
            if (err <= 1.0) {
                if (v * vn < 0.0 && hs > KINK_MIN_RETAKE) {
                    double theta = v / (v - vn);
                    if (theta < KINK_AIM_LIMIT) {
                        h_resume = hs;
                        h_sub = hs * theta * KINK_OVERSHOOT;
                        if (h_sub < KINK_MIN_STEP)
                            h_sub = KINK_MIN_STEP;
                        n_rej += 1;
                        continue;
                    }
                }
                break;
            }
            if (!(err < 1e300)) {
                char vr[32], zr[32], tr[32];
                joint_fail(failure, "LuGre step is not finite at v = %s, z = %s, tau = %s", repr(v, vr),
                           repr(z, zr), repr(tau_app, tr));
            }
            n_rej += 1;
            rejected = 1;
            h_sub = hs * shrink_factor(err, failure);
            if (h_sub < H_MIN) {
                char vr[32], zr[32];
                joint_fail(failure, "LuGre sub-step fell below 1e-14 s at v = %s, z = %s", repr(v, vr),
                           repr(z, zr));
            }
        }
        /* accepted (P_3 = 0: u_3 does not enter q) */
        q += hs * (v + p1 * u1v + p2 * u2v + p4 * u4v);
        v = vn;
        z = zn;
        left -= hs;
        n_acc += 1;
        if (n_acc > MAX_SUBSTEPS)
            too_many_substeps(h, v, failure);
        double fac;
        if (err <= ERR_FLOOR) {
            fac = FAC_MAX;
            err_memory = err_floor_mem;
        } else {
            fac = SAFETY * py_pow(err, -PI_EXPONENT, failure) * err_memory;
            err_memory = py_pow(err, PI_MEMORY, failure);
            if (fac > FAC_MAX)
                fac = FAC_MAX;
            else if (fac < FAC_MIN)
                fac = FAC_MIN;
        }
        if (rejected && fac > 1.0)
            fac = 1.0;
        double hn = hs * fac;
        if (hs < h_sub && left <= 0.0 && h_sub > hn)
            hn = h_sub;
        if (h_resume > hn)
            hn = h_resume;
        h_resume = 0.0;
        h_sub = hn < H_MAX ? hn : H_MAX;
    }
    s->q = q;
    s->v = v;
    s->z = z;
    s->h_sub = h_sub;
    s->n_substeps = n_acc;
    s->n_rejected = n_rej;
    s->has_stribeck = 1;
    s->stribeck[0] = v;
    s->stribeck[1] = e;
    s->stribeck[2] = a_dg;
    *F_out = s0 * z + s1 * zd + s2 * v;
    *qdd_out = fv;
}

void bristle_advance(JointState *s, double h, double tau_app, BristleRatesFunction rates,
                     const FrictionJointParameters *p, const double *kinks, int n_kinks, Failure *failure)
{
    double t[4], pw[5], qw[5];
    scaled_tolerances(p, t);
    p_weights_of(pw);
    q_weights_of(qw);
    const double rtol = t[0], atol_q = t[1], atol_v = t[2], atol_z = t[3];
    const double p1 = pw[1], p2 = pw[2], p3 = pw[3], p4 = pw[4], q1 = qw[1], q2 = qw[2], q3 = qw[3], q4 = qw[4];
    double q = s->q, v = s->v, z = s->z, h_sub = s->h_sub;
    double left = h;
    long n_acc = 0, n_rej = 0;
    double h_resume = 0.0;
    double err_prev = 1.0;
    for (;;) {
        BristleRates r;
        rates(v, z, tau_app, p, failure, &r);
        if (left <= 0.0)
            break;
        int rejected = 0;
        double hs, u1v, u2v, u3v, u4v, vn, zn, err;
        for (;;) {
            hs = h_sub >= left ? left : (h_sub > 0.7 * left ? 0.5 * left : h_sub);
            double w = 1.0 / (hs * GAMMA);
            double w11 = w - r.jvv, w12 = -r.jvz, w21 = -r.jzv, w22 = w - r.jzz;
            double idet = py_div(1.0, w11 * w22 - w12 * w21, failure);
#define SOLVE(rv, rz, uv, uz)                          \
    do {                                               \
        double rv_ = (rv), rz_ = (rz);                 \
        uv = (w22 * rv_ - w12 * rz_) * idet;           \
        uz = (w11 * rz_ - w21 * rv_) * idet;           \
    } while (0)
            double ih = 1.0 / hs;
            double u1z, u2z, u3z, u4z;
            SOLVE(r.vd, r.zd, u1v, u1z);
            BristleRates r2, r3;
            rates(v + A21 * u1v, z + A21 * u1z, tau_app, p, failure, &r2);
            SOLVE(r2.vd + C21 * ih * u1v, r2.zd + C21 * ih * u1z, u2v, u2z);
            rates(v + A31 * u1v + A32 * u2v, z + A31 * u1z + A32 * u2z, tau_app, p, failure, &r3);
            SOLVE(r3.vd + (C31 * u1v + C32 * u2v) * ih, r3.zd + (C31 * u1z + C32 * u2z) * ih, u3v, u3z);
            SOLVE(r3.vd + (C41 * u1v + C42 * u2v + C43 * u3v) * ih, r3.zd + (C41 * u1z + C42 * u2z + C43 * u3z) * ih,
                  u4v, u4z);
#undef SOLVE
            vn = v + M1 * u1v + M2 * u2v + M3 * u3v + M4 * u4v;
            zn = z + M1 * u1z + M2 * u2z + M3 * u3z + M4 * u4z;
            double e_q = fabs(hs * (q1 * u1v + q2 * u2v + q3 * u3v + q4 * u4v)) / atol_q;
            double e_v = fabs(E1 * u1v + E2 * u2v + E3 * u3v + E4 * u4v) / (atol_v + rtol * py_max(fabs(v), fabs(vn)));
            double e_z = fabs(E1 * u1z + E2 * u2z + E3 * u3z + E4 * u4z) / (atol_z + rtol * py_max(fabs(z), fabs(zn)));
            err = py_max(py_max(e_q, e_v), e_z);
            if (!(err < 1e300)) {
                char vr[32], zr[32], tr[32];
                joint_fail(failure, "bristle step is not finite at v = %s, z = %s, tau = %s", repr(v, vr),
                           repr(z, zr), repr(tau_app, tr));
            }
            if (err <= 1.0) {
                double theta = 1.0;
                if (hs > KINK_MIN_RETAKE)
                    for (int k = 0; k < n_kinks; k++) {
                        double vk = kinks[k];
                        if ((v - vk) * (vn - vk) < 0.0)
                            theta = py_min(theta, (v - vk) / (v - vn));
                    }
                if (theta < KINK_AIM_LIMIT) {
                    h_resume = hs;
                    h_sub = py_max(hs * theta * KINK_OVERSHOOT, KINK_MIN_STEP);
                    n_rej += 1;
                    continue;
                }
                break;
            }
            n_rej += 1;
            rejected = 1;
            h_sub = hs * shrink_factor(err, failure);
            if (h_sub < H_MIN) {
                char vr[32], zr[32];
                joint_fail(failure, "sub-step fell below 1e-14 s at v = %s, z = %s", repr(v, vr), repr(z, zr));
            }
        }
        q += hs * (v + p1 * u1v + p2 * u2v + p3 * u3v + p4 * u4v);
        v = vn;
        z = zn;
        left -= hs;
        n_acc += 1;
        if (n_acc > MAX_SUBSTEPS)
            too_many_substeps(h, v, failure);
        err = py_max(err, ERR_FLOOR);
        double hn = hs * next_step_factor(err, err_prev, rejected, failure);
        err_prev = err;
        if (hs < h_sub && left <= 0.0)
            hn = py_max(h_sub, hn);
        h_sub = py_min(py_max(hn, h_resume), H_MAX);
        h_resume = 0.0;
    }
    s->q = q;
    s->v = v;
    s->z = z;
    s->h_sub = h_sub;
    s->n_substeps = n_acc;
    s->n_rejected = n_rej;
}

/* --- Hybrid laws: the arrowhead system (v, x_1..x_m) with event location --- */

typedef struct {
    double fv, jvv;
    double fx[GMS_MAX_ELEMENTS], jvx[GMS_MAX_ELEMENTS], jxv[GMS_MAX_ELEMENTS], jxx[GMS_MAX_ELEMENTS];
} ArrowRates;

/* The modes frozen over a stretch between events, and what the right-hand side reads. */
typedef struct Arrow {
    const FrictionJointParameters *p;
    double tau_app;
    int m;          /* internal states: 0 (static) or gms_n_elements */
    double s;       /* static: the sliding direction; GMS: sgn(v) of the slip law */
    int holds;      /* static: the torque is sub-break-away */
    int modes[GMS_MAX_ELEMENTS]; /* GMS: slipping */
    int any_mode;   /* GMS: any(modes) */
    double inv_J, s2;
    void (*rhs)(const struct Arrow *, double v, const double *xs, ArrowRates *out, Failure *failure);
    int (*switched)(const struct Arrow *, double v0, const double *x0, double v1, const double *x1,
                    Failure *failure);
} Arrow;

typedef struct {
    double v, q, ev, eq;
    double xs[GMS_MAX_ELEMENTS], ex[GMS_MAX_ELEMENTS];
} ArrowResult;

/* plant.integrator._arrow_ros4: one sub-step hs from (v, xs, q) with first = rhs(v, xs). */
static void arrow_ros4(const Arrow *arrow, double v, const double *xs, double q, double hs, const ArrowRates *first,
                       ArrowResult *out, Failure *failure)
{
    const int m = arrow->m;
    const ArrowRates *f = first;
    double w = 1.0 / (hs * GAMMA);
    double d[GMS_MAX_ELEMENTS];
    for (int i = 0; i < m; i++)
        d[i] = 1.0 / (w - f->jxx[i]);
    double total = 0.0;
    for (int i = 0; i < m; i++)
        total += f->jvx[i] * d[i] * f->jxv[i];
    double schur = w - f->jvv - total;
#define SOLVE(rv, rx, uv, ux)                                          \
    do {                                                               \
        double sum_ = 0.0;                                             \
        for (int i = 0; i < m; i++)                                    \
            sum_ += f->jvx[i] * d[i] * (rx)[i];                        \
        uv = py_div((rv) + sum_, schur, failure);                      \
        for (int i = 0; i < m; i++)                                    \
            (ux)[i] = ((rx)[i] + f->jxv[i] * uv) * d[i];               \
    } while (0)
    double ih = 1.0 / hs;
    double u1v, u2v, u3v, u4v;
    double u1x[GMS_MAX_ELEMENTS], u2x[GMS_MAX_ELEMENTS], u3x[GMS_MAX_ELEMENTS], u4x[GMS_MAX_ELEMENTS];
    double r[GMS_MAX_ELEMENTS] = {0.0}, y[GMS_MAX_ELEMENTS] = {0.0};
    SOLVE(f->fv, f->fx, u1v, u1x);
    ArrowRates f2, f3;
    for (int i = 0; i < m; i++)
        y[i] = xs[i] + A21 * u1x[i];
    arrow->rhs(arrow, v + A21 * u1v, y, &f2, failure);
    for (int i = 0; i < m; i++)
        r[i] = f2.fx[i] + C21 * ih * u1x[i];
    SOLVE(f2.fv + C21 * ih * u1v, r, u2v, u2x);
    for (int i = 0; i < m; i++)
        y[i] = xs[i] + A31 * u1x[i] + A32 * u2x[i];
    arrow->rhs(arrow, v + A31 * u1v + A32 * u2v, y, &f3, failure);
    for (int i = 0; i < m; i++)
        r[i] = f3.fx[i] + (C31 * u1x[i] + C32 * u2x[i]) * ih;
    SOLVE(f3.fv + (C31 * u1v + C32 * u2v) * ih, r, u3v, u3x);
    for (int i = 0; i < m; i++)
        r[i] = f3.fx[i] + (C41 * u1x[i] + C42 * u2x[i] + C43 * u3x[i]) * ih;
    SOLVE(f3.fv + (C41 * u1v + C42 * u2v + C43 * u3v) * ih, r, u4v, u4x);
#undef SOLVE
    double pw[5], qw[5];
    p_weights_of(pw);
    q_weights_of(qw);
    out->v = v + M1 * u1v + M2 * u2v + M3 * u3v + M4 * u4v;
    for (int i = 0; i < m; i++)
        out->xs[i] = xs[i] + M1 * u1x[i] + M2 * u2x[i] + M3 * u3x[i] + M4 * u4x[i];
    out->q = q + hs * (v + pw[1] * u1v + pw[2] * u2v + pw[3] * u3v + pw[4] * u4v);
    out->ev = E1 * u1v + E2 * u2v + E3 * u3v + E4 * u4v;
    for (int i = 0; i < m; i++)
        out->ex[i] = E1 * u1x[i] + E2 * u2x[i] + E3 * u3x[i] + E4 * u4x[i];
    out->eq = hs * (qw[1] * u1v + qw[2] * u2v + qw[3] * u3v + qw[4] * u4v);
}

/* plant.integrator._hybrid_advance: integrate over h, stopping at the first mode switch.
 * Updates v, xs, q, h_sub; returns 1 at an event (then *covered is the time to it). */
static int hybrid_advance(const Arrow *arrow, double *v_io, double *xs_io, double *q_io, double *h_sub_io, double h,
                          const double tolerances[4], double *covered_out, long *n_acc_out, long *n_rej_out,
                          Failure *failure)
{
    const int m = arrow->m;
    const double rtol = tolerances[0], atol_q = tolerances[1], atol_v = tolerances[2], atol_x = tolerances[3];
    double v = *v_io, q = *q_io, h_sub = *h_sub_io;
    double xs[GMS_MAX_ELEMENTS];
    for (int i = 0; i < m; i++)
        xs[i] = xs_io[i];
    double covered = 0.0;
    long n_acc = 0, n_rej = 0;
    double err_prev = 1.0;
    int rejected = 0;
    int have_first = 0;
    ArrowRates first;
    int event = 0;
    while (h - covered > 0.0) {
        double left = h - covered;
        double hs = h_sub >= left ? left : (h_sub > 0.7 * left ? 0.5 * left : h_sub);
        if (!have_first) {
            arrow->rhs(arrow, v, xs, &first, failure);
            have_first = 1;
        }
        ArrowResult n;
        arrow_ros4(arrow, v, xs, q, hs, &first, &n, failure);
        double err = fabs(n.eq) / atol_q;
        err = py_max(err, fabs(n.ev) / (atol_v + rtol * py_max(fabs(v), fabs(n.v))));
        for (int i = 0; i < m; i++)
            err = py_max(err, fabs(n.ex[i]) / (atol_x + rtol * py_max(fabs(xs[i]), fabs(n.xs[i]))));
        int accepted = err <= 1.0;
        for (int i = 0; accepted && i < m; i++)
            accepted = isfinite(n.xs[i]);
        accepted = accepted && isfinite(n.v);
        if (!accepted) {
            n_rej += 1;
            rejected = 1;
            h_sub = py_min(hs * shrink_factor(isfinite(err) ? err : 1e10, failure), H_MAX);
            if (h_sub < H_MIN) {
                char vr[32];
                joint_fail(failure, "sub-step fell below 1e-14 s at v = %s", repr(v, vr));
            }
            continue;
        }
        n_acc += 1;
        if (n_acc > MAX_SUBSTEPS)
            too_many_substeps(h, v, failure);
        if (arrow->switched(arrow, v, xs, n.v, n.xs, failure)) {
            double lo = 0.0, hi = hs;
            ArrowResult at_hi = n;
            for (int k = 0; k < EVENT_MAX_BISECTIONS; k++) {
                if (hi - lo <= EVENT_TIME_TOL)
                    break;
                double mid = 0.5 * (lo + hi);
                ArrowResult at_mid;
                arrow_ros4(arrow, v, xs, q, mid, &first, &at_mid, failure);
                if (arrow->switched(arrow, v, xs, at_mid.v, at_mid.xs, failure)) {
                    hi = mid;
                    at_hi = at_mid;
                } else {
                    lo = mid;
                }
            }
            v = at_hi.v;
            for (int i = 0; i < m; i++)
                xs[i] = at_hi.xs[i];
            q = at_hi.q;
            covered = covered + hi;
            h_sub = py_min(py_max(hs, h_sub), H_MAX);
            event = 1;
            break;
        }
        v = n.v;
        for (int i = 0; i < m; i++)
            xs[i] = n.xs[i];
        q = n.q;
        have_first = 0;
        covered += hs;
        err = py_max(err, ERR_FLOOR);
        double hn = hs * next_step_factor(err, err_prev, rejected, failure);
        err_prev = err;
        rejected = 0;
        if (hs < h_sub && h - covered <= 0.0)
            hn = py_max(h_sub, hn);
        h_sub = py_min(hn, H_MAX);
    }
    *v_io = v;
    for (int i = 0; i < m; i++)
        xs_io[i] = xs[i];
    *q_io = q;
    *h_sub_io = h_sub;
    *covered_out = event ? covered : h;
    *n_acc_out = n_acc;
    *n_rej_out = n_rej;
    return event;
}

/* --- static (Coulomb + viscous + Stribeck) with a Karnopp stick band --- */

static void static_rhs(const Arrow *arrow, double v, const double *xs, ArrowRates *out, Failure *failure)
{
    (void)xs;
    static_sliding_rates(v, arrow->s, arrow->tau_app, arrow->p, failure, &out->fv, &out->jvv);
}

static int static_switched(const Arrow *arrow, double v0, const double *x0, double v1, const double *x1,
                           Failure *failure)
{
    (void)x0;
    (void)x1;
    (void)failure;
    double s = arrow->s, band = arrow->p->karnopp_velocity;
    if (s * v1 < 0.0)
        return 1;
    return arrow->holds && s * v0 >= band && s * v1 < band;
}

void static_advance(JointState *st, double h, double tau_app, const FrictionJointParameters *p, Failure *failure)
{
    int holds = breakaway_holds(tau_app, p);
    double band = p->karnopp_velocity;
    double q = st->q, v = st->v, direction = st->direction, h_sub = st->h_sub;
    int stuck = st->stuck;
    if (!stuck && fabs(v) < band && holds) {
        stuck = 1;
        v = 0.0;
    }
    if (stuck) {
        if (holds) {
            st->v = 0.0;
            st->stuck = 1;
            st->n_substeps = st->n_rejected = 0;
            return;
        }
        stuck = 0;
        v = 0.0;
        direction = tau_app > 0.0 ? 1 : -1;
    }
    double t[4];
    scaled_tolerances(p, t);
    t[3] = 1.0; /* no internal state */
    double covered = 0.0;
    long n_acc = 0, n_rej = 0, n_events = 0;
    Arrow arrow = {.p = p, .tau_app = tau_app, .m = 0, .holds = holds, .rhs = static_rhs,
                   .switched = static_switched};
    while (h - covered > 0.0) {
        arrow.s = direction;
        double dt;
        long na, nr;
        int event = hybrid_advance(&arrow, &v, NULL, &q, &h_sub, h - covered, t, &dt, &na, &nr, failure);
        covered += dt;
        n_acc += na;
        n_rej += nr;
        if (n_acc > MAX_SUBSTEPS)
            too_many_substeps(h, v, failure);
        if (!event)
            break;
        if (holds) {
            st->q = q;
            st->v = 0.0;
            st->stuck = 1;
            st->direction = direction;
            st->h_sub = h_sub;
            st->n_substeps = n_acc;
            st->n_rejected = n_rej;
            return;
        }
        n_events += 1;
        if (n_events > MAX_EVENTS_PER_STEP)
            joint_fail(failure, "static law: more than %d reversals in one step", MAX_EVENTS_PER_STEP);
        direction = -direction;
    }
    st->q = q;
    st->v = v;
    st->stuck = 0;
    st->direction = direction;
    st->h_sub = h_sub;
    st->n_substeps = n_acc;
    st->n_rejected = n_rej;
}

/* --- GMS: generalized Maxwell-slip --- */

static double plain_sum(const double *values, int n)
{
    double total = 0.0;
    for (int i = 0; i < n; i++)
        total += values[i];
    return total;
}

static void gms_rhs(const Arrow *arrow, double vv, const double *fs, ArrowRates *out, Failure *failure)
{
    int n = arrow->m;
    gms_element_rates(vv, fs, arrow->modes, arrow->p, arrow->s, failure, out->fx, out->jxv, out->jxx);
    out->fv = (arrow->tau_app - plain_sum(fs, n) - arrow->s2 * vv) * arrow->inv_J;
    out->jvv = -arrow->s2 * arrow->inv_J;
    for (int i = 0; i < n; i++)
        out->jvx[i] = -arrow->inv_J;
}

static int gms_switched(const Arrow *arrow, double v0, const double *f0, double v1, const double *f1,
                        Failure *failure)
{
    (void)f0;
    if (arrow->any_mode && v0 * v1 < 0.0)
        return 1;
    for (int i = 0; i < arrow->m; i++)
        if (!arrow->modes[i] && gms_slip_margin(v1, f1[i], arrow->p->gms_fraction[i], arrow->p, failure) >= 0.0)
            return 1;
    return 0;
}

void gms_advance(JointState *st, double h, double tau_app, const FrictionJointParameters *p, Failure *failure)
{
    int n = p->gms_n_elements;
    const double *a = p->gms_fraction;
    double t[4];
    scaled_tolerances(p, t);
    t[3] = t[3] * p->sigma0;
    double q = st->q, v = st->v, h_sub = st->h_sub;
    double covered = 0.0;
    long n_acc = 0, n_rej = 0, n_events = 0;
    Arrow arrow = {.p = p, .tau_app = tau_app, .m = n, .inv_J = 1.0 / p->J, .s2 = p->sigma2, .rhs = gms_rhs,
                   .switched = gms_switched};
    while (h - covered > 0.0) {
        arrow.any_mode = 0;
        for (int i = 0; i < n; i++) {
            arrow.modes[i] = st->slipping[i];
            arrow.any_mode = arrow.any_mode || st->slipping[i];
        }
        arrow.s = v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : 0.0);
        double dt;
        long na, nr;
        int event = hybrid_advance(&arrow, &v, st->forces, &q, &h_sub, h - covered, t, &dt, &na, &nr, failure);
        covered += dt;
        n_acc += na;
        n_rej += nr;
        if (n_acc > MAX_SUBSTEPS)
            too_many_substeps(h, v, failure);
        if (!event)
            break;
        n_events += 1;
        if (n_events > MAX_EVENTS_PER_STEP)
            joint_fail(failure, "GMS: more than %d mode switches in one step", MAX_EVENTS_PER_STEP);
        if (arrow.any_mode && arrow.s * v < 0.0) {
            for (int i = 0; i < n; i++)
                st->slipping[i] = 0;
        } else {
            for (int i = 0; i < n; i++)
                if (!st->slipping[i] && gms_slip_margin(v, st->forces[i], a[i], p, failure) >= 0.0)
                    st->slipping[i] = 1;
        }
    }
    st->q = q;
    st->v = v;
    st->h_sub = h_sub;
    st->n_substeps = n_acc;
    st->n_rejected = n_rej;
}
