/*
 * The friction laws' right-hand sides: plant/friction.py and common/stribeck.py, with
 * their float operations in the same order.
 */
#include <math.h>

#include "joint.h"

double stribeck_level_of(double v, const FrictionJointParameters *p, Failure *failure)
{
    if (v >= 0.0)
        return p->Fc_pos + (p->Fs_pos - p->Fc_pos) * exp(-py_pow(v / p->vs, p->stribeck_exponent, failure));
    return p->Fc_neg + (p->Fs_neg - p->Fc_neg) * exp(-py_pow(-v / p->vs, p->stribeck_exponent, failure));
}

void stribeck_level_and_slope(double v, const FrictionJointParameters *p, Failure *failure, double *g, double *dg)
{
    double fc, dfs, x, sign;
    if (v >= 0.0) {
        fc = p->Fc_pos;
        dfs = p->Fs_pos - p->Fc_pos;
        x = v / p->vs;
        sign = 1.0;
    } else {
        fc = p->Fc_neg;
        dfs = p->Fs_neg - p->Fc_neg;
        x = -v / p->vs;
        sign = -1.0;
    }
    if (x == 0.0) {
        *g = fc + dfs;
        *dg = 0.0;
        return;
    }
    double delta = p->stribeck_exponent;
    double xd = py_pow(x, delta, failure);
    double e = dfs * exp(-xd);
    *g = fc + e;
    *dg = -sign * e * delta * xd / (x * p->vs);
}

/* g and dg/dv with the levels of side (+1 / -1) whatever the sign of v. */
static void stribeck_level_and_slope_on_side(double v, double side, const FrictionJointParameters *p,
                                             Failure *failure, double *g, double *dg)
{
    double fc, dfs;
    if (side > 0) {
        fc = p->Fc_pos;
        dfs = p->Fs_pos - p->Fc_pos;
    } else {
        fc = p->Fc_neg;
        dfs = p->Fs_neg - p->Fc_neg;
    }
    double x = fabs(v) / p->vs;
    if (x == 0.0) {
        *g = fc + dfs;
        *dg = 0.0;
        return;
    }
    double xd = py_pow(x, p->stribeck_exponent, failure);
    double e = dfs * exp(-xd);
    double slope = -e * p->stribeck_exponent * xd / (x * p->vs);
    *g = fc + e;
    *dg = v > 0.0 ? slope : -slope;
}

int breakaway_holds(double tau_app, const FrictionJointParameters *p)
{
    return fabs(tau_app) <= (tau_app >= 0.0 ? p->Fs_pos : p->Fs_neg);
}

double static_friction(double v, int stuck, double direction, double tau_app, const FrictionJointParameters *p,
                       Failure *failure)
{
    if (stuck)
        return tau_app;
    double s = v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : direction);
    double g, dg;
    stribeck_level_and_slope_on_side(v, s, p, failure, &g, &dg);
    return s * g + p->sigma2 * v;
}

void static_sliding_rates(double v, double direction, double tau_app, const FrictionJointParameters *p,
                          Failure *failure, double *vd, double *dvd_dv)
{
    double g, dg;
    stribeck_level_and_slope_on_side(v, direction, p, failure, &g, &dg);
    double inv_J = 1.0 / p->J;
    *vd = (tau_app - direction * g - p->sigma2 * v) * inv_J;
    *dvd_dv = -(direction * dg + p->sigma2) * inv_J;
}

void lugre_rates(double v, double z, double tau_app, const FrictionJointParameters *p, Failure *failure,
                 BristleRates *out)
{
    double g, dg;
    stribeck_level_and_slope(v, p, failure, &g, &dg);
    double a = fabs(v);
    double rate = p->sigma0 * a / g;
    double sgn = v >= 0.0 ? 1.0 : -1.0;
    double drate = p->sigma0 * (sgn * g - a * dg) / (g * g);
    double zd = v - rate * z;
    double dzd_dv = 1.0 - drate * z;
    double dzd_dz = -rate;
    double F = p->sigma0 * z + p->sigma1 * zd + p->sigma2 * v;
    double inv_J = 1.0 / p->J;
    out->vd = (tau_app - F) * inv_J;
    out->zd = zd;
    out->jvv = -(p->sigma1 * dzd_dv + p->sigma2) * inv_J;
    out->jvz = -(p->sigma0 + p->sigma1 * dzd_dz) * inv_J;
    out->jzv = dzd_dv;
    out->jzz = dzd_dz;
    out->F = F;
}

void dahl_rates(double v, double z, double tau_app, const FrictionJointParameters *p, Failure *failure,
                BristleRates *out)
{
    (void)failure;
    double k, rate, drate;
    if (v >= 0.0) {
        k = p->sigma0 / p->Fc_pos;
        rate = k * v;
        drate = k;
    } else {
        k = p->sigma0 / p->Fc_neg;
        rate = -k * v;
        drate = -k;
    }
    double zd = v - rate * z;
    double F = p->sigma0 * z + p->sigma2 * v;
    double inv_J = 1.0 / p->J;
    out->vd = (tau_app - F) * inv_J;
    out->zd = zd;
    out->jvv = -p->sigma2 * inv_J;
    out->jvz = -p->sigma0 * inv_J;
    out->jzv = 1.0 - drate * z;
    out->jzz = -rate;
    out->F = F;
}

/* alpha(v) of the local TS law and its slope: plant.friction.ts_alpha. */
static void ts_alpha(double v, const double *velocities, const double *alphas, int n, double *alpha,
                     double *slope)
{
    if (v <= velocities[0]) {
        *alpha = alphas[0];
        *slope = 0.0;
        return;
    }
    if (v >= velocities[n - 1]) {
        *alpha = alphas[n - 1];
        *slope = 0.0;
        return;
    }
    int i = 1;
    while (v >= velocities[i])
        i++;
    double v0 = velocities[i - 1], v1 = velocities[i];
    *slope = (alphas[i] - alphas[i - 1]) / (v1 - v0);
    *alpha = alphas[i - 1] + *slope * (v - v0);
}

void local_ts_rates(double v, double z, double tau_app, const FrictionJointParameters *p, Failure *failure,
                    BristleRates *out)
{
    (void)failure;
    double alpha, dalpha;
    ts_alpha(v, p->ts_rule_velocity, p->ts_rule_alpha, p->ts_n_rules, &alpha, &dalpha);
    double zd = alpha * z + v;
    double F = p->sigma0 * z + p->sigma2 * v;
    double inv_J = 1.0 / p->J;
    out->vd = (tau_app - F) * inv_J;
    out->zd = zd;
    out->jvv = -p->sigma2 * inv_J;
    out->jvz = -p->sigma0 * inv_J;
    out->jzv = 1.0 + dalpha * z;
    out->jzz = alpha;
    out->F = F;
}

void gms_element_rates(double v, const double *forces, const int *slipping, const FrictionJointParameters *p,
                       double direction, Failure *failure, double *rates, double *d_dv, double *d_dF)
{
    int n = p->gms_n_elements;
    double g, dg;
    stribeck_level_and_slope(v, p, failure, &g, &dg);
    double sgn = direction;
    double C = p->gms_attraction;
    double inv_g = 1.0 / g;
    for (int i = 0; i < n; i++) {
        if (slipping[i]) {
            rates[i] = C * (sgn * p->gms_fraction[i] - forces[i] * inv_g);
            d_dv[i] = C * forces[i] * dg * inv_g * inv_g;
            d_dF[i] = -C * inv_g;
        } else {
            rates[i] = p->gms_stiffness[i] * v;
            d_dv[i] = p->gms_stiffness[i];
            d_dF[i] = 0.0;
        }
    }
}

double gms_slip_margin(double v, double force, double fraction, const FrictionJointParameters *p,
                       Failure *failure)
{
    if (v == 0.0)
        return -fraction * stribeck_level_of(0.0, p, failure);
    double sgn = v > 0.0 ? 1.0 : -1.0;
    return sgn * force - fraction * stribeck_level_of(v, p, failure);
}
