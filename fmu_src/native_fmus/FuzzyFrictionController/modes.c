/*
 * The controller modes (controller/modes/): one registry entry each, with the friction
 * compensation of its Compensation subclass, operation for operation.
 */
#include "controller.h"
#include "pynumbers.h"

#include <math.h>

/* -- the sampled observer shared by the fuzzy and the LuGre modes (modes/sampled_observer.py) -- */

/* laws.ramp_weight: (exp(x) - 1 - x) / x^2 without cancellation. */
int ffc_ramp_weight(double x, double *weight, char *message, size_t size)
{
    if (-1e-3 < x && x < 1e-3) {
        *weight = 0.5 + x * ((1.0 / 6.0) + x * ((1.0 / 24.0) + x * (1.0 / 120.0)));
        return 0;
    }
    double em1;
    if (pynum_expm1(x, &em1, message, size) != 0)
        return -1;
    *weight = (em1 - x) / (x * x);
    return 0;
}

/* SampledObserver.advance (_advance_hold or _advance_ramp): the estimate z_hat at t, the one the
 * friction term uses, the rate, and the state at t + h. */
static int advance(const FfcCompensation *c, const double *state, double a, double u, double h, double *z_hat,
                   double *z_comp, double *rate, double *next, char *message, size_t size)
{
    double z = state[0], u_prev = state[1], ramp_gain = state[2];
    if (c->ramp)
        z += ramp_gain * (u - u_prev); /* the previous step, for an input linear between samples */
    double x = a * h, em1 = 0.0, phi = h;
    if (x != 0.0) {
        if (pynum_expm1(x, &em1, message, size) != 0)
            return -1;
        phi = em1 / a;
    }
    double z_next = z + em1 * z + phi * u;
    if (!c->ramp) {
        *z_hat = z;
        *z_comp = z;
        *rate = a * z + u;
        next[0] = z_next;
        next[1] = u_prev;
        next[2] = 0.0;
        return 0;
    }
    double weight;
    if (ffc_ramp_weight(x, &weight, message, size) != 0)
        return -1;
    double c2 = h * weight;
    *z_hat = z;
    *z_comp = (phi / h) * z + c2 * u;
    *rate = (z_next - z) / h;
    next[0] = z_next;
    next[1] = u;
    next[2] = c2;
    return 0;
}

/* -- the controller's Stribeck level g(v) (modes/stribeck.py) -- */

static void configure_stribeck(FfcCompensation *c, const FuzzyFrictionControllerParameters *p)
{
    c->Fc_pos = p->Fc_pos;
    c->dF_pos = p->Fs_pos - p->Fc_pos;
    c->Fc_neg = p->Fc_neg;
    c->dF_neg = p->Fs_neg - p->Fc_neg;
    c->inv_vs = 1.0 / p->vs;
    c->delta = p->stribeck_exponent;
    c->sigma2 = p->sigma2;
}

static int stribeck_level(const FfcCompensation *c, double v, double *level, char *message, size_t size)
{
    double power, decay;
    if (v >= 0.0) {
        if (pynum_pow(v * c->inv_vs, c->delta, &power, message, size) != 0 || pynum_exp(-power, &decay, message, size) != 0)
            return -1;
        *level = c->Fc_pos + c->dF_pos * decay;
        return 0;
    }
    if (pynum_pow(-v * c->inv_vs, c->delta, &power, message, size) != 0 || pynum_exp(-power, &decay, message, size) != 0)
        return -1;
    *level = c->Fc_neg + c->dF_neg * decay;
    return 0;
}

/* -- mode 1, PD only (modes/pd_only.py) -- */

static void configure_nothing(FfcCompensation *c, const FuzzyFrictionControllerParameters *p)
{
    (void)c;
    (void)p;
}

static int no_compensation(const FfcCompensation *c, const double *state, double v, double r, double qd_ref,
                           double h, double *friction, double *z_hat, double *next, char *message, size_t size)
{
    (void)c, (void)v, (void)r, (void)qd_ref, (void)h, (void)message, (void)size;
    *friction = 0.0;
    *z_hat = state[0];
    next[0] = state[0];
    return 0;
}

/* -- modes 2 and 3, the fuzzy model and the fuzzy observer (modes/fuzzy_observer.py) -- */

static void configure_fuzzy(FfcCompensation *c, const FuzzyFrictionControllerParameters *p, int with_gains)
{
    int n = p->n_rules;
    c->ramp = p->observer_discretization == 2;
    c->sigma0 = p->sigma0;
    c->d0 = p->d0;
    c->n_rules = n;
    for (int i = 0; i < n; i++) {
        c->rule_velocity[i] = p->rule_velocity[i];
        c->rule_alpha[i] = p->rule_alpha[i];
        c->rule_gain[i] = with_gains ? p->rule_gain[i] : 0.0;
    }
    for (int i = 0; i < n - 1; i++) {
        c->inv_width[i] = 1.0 / (c->rule_velocity[i + 1] - c->rule_velocity[i]);
        c->alpha_slope[i] = c->rule_alpha[i + 1] - c->rule_alpha[i];
        c->gain_slope[i] = c->rule_gain[i + 1] - c->rule_gain[i];
    }
}

static void configure_fuzzy_model(FfcCompensation *c, const FuzzyFrictionControllerParameters *p)
{
    configure_fuzzy(c, p, 0);
}

static void configure_fuzzy_observer(FfcCompensation *c, const FuzzyFrictionControllerParameters *p)
{
    configure_fuzzy(c, p, 1);
}

static int fuzzy_compensation(const FfcCompensation *c, const double *state, double v, double r, double qd_ref,
                              double h, double *friction, double *z_hat, double *next, char *message, size_t size)
{
    (void)qd_ref;
    int n = c->n_rules;
    long k = (long)pynum_bisect_right(c->rule_velocity, v, 0, (size_t)n) - 1;
    double a, gain;
    if (k < 0) {
        a = c->rule_alpha[0];
        gain = c->rule_gain[0];
    } else if (k >= n - 1) {
        a = c->rule_alpha[n - 1];
        gain = c->rule_gain[n - 1];
    } else {
        double w = (v - c->rule_velocity[k]) * c->inv_width[k];
        a = c->rule_alpha[k] + w * c->alpha_slope[k];
        gain = c->rule_gain[k] + w * c->gain_slope[k];
    }
    double u = v + gain * r, z_comp, rate;
    if (advance(c, state, a, u, h, z_hat, &z_comp, &rate, next, message, size) != 0)
        return -1;
    *friction = c->sigma0 * z_comp + c->d0 * v;
    return 0;
}

/* -- mode 4, static feed-forward (modes/static_feedforward.py) -- */

static int static_feedforward(const FfcCompensation *c, const double *state, double v, double r, double qd_ref,
                              double h, double *friction, double *z_hat, double *next, char *message, size_t size)
{
    (void)v, (void)r, (void)h;
    double level;
    if (qd_ref > 0.0) {
        if (stribeck_level(c, qd_ref, &level, message, size) != 0)
            return -1;
        *friction = level + c->sigma2 * qd_ref;
    } else if (qd_ref < 0.0) {
        if (stribeck_level(c, qd_ref, &level, message, size) != 0)
            return -1;
        *friction = -level + c->sigma2 * qd_ref;
    } else {
        *friction = 0.0;
    }
    *z_hat = state[0];
    next[0] = state[0];
    return 0;
}

/* -- mode 5, the LuGre observer (modes/lugre_observer.py) -- */

static void configure_lugre(FfcCompensation *c, const FuzzyFrictionControllerParameters *p)
{
    c->ramp = p->observer_discretization == 2;
    configure_stribeck(c, p);
    c->sigma0 = p->sigma0;
    c->sigma1 = p->sigma1;
    c->sigma2 = p->sigma2;
    c->lugre_gain = p->lugre_gain;
}

static int lugre_compensation(const FfcCompensation *c, const double *state, double v, double r, double qd_ref,
                              double h, double *friction, double *z_hat, double *next, char *message, size_t size)
{
    (void)qd_ref;
    double level, z_comp, rate;
    if (stribeck_level(c, v, &level, message, size) != 0)
        return -1;
    double a = -c->sigma0 * fabs(v) / level;
    if (advance(c, state, a, v + c->lugre_gain * r, h, z_hat, &z_comp, &rate, next, message, size) != 0)
        return -1;
    *friction = c->sigma0 * z_comp + c->sigma1 * rate + c->sigma2 * v;
    return 0;
}

static void configure_static_feedforward(FfcCompensation *c, const FuzzyFrictionControllerParameters *p)
{
    configure_stribeck(c, p);
}

/* -- the registry (modes/__init__.py MODES) -- */

static const char *const NO_OBSERVER_STATE[] = {"z_next"};
static const char *const OBSERVER_STATE[] = {"z_next", "u_prev", "ramp_gain"};

static const FfcMode MODES[] = {
    {1, "PD_ONLY", 1, NO_OBSERVER_STATE, configure_nothing, no_compensation},
    {2, "FUZZY_MODEL", 3, OBSERVER_STATE, configure_fuzzy_model, fuzzy_compensation},
    {3, "FUZZY_OBSERVER", 3, OBSERVER_STATE, configure_fuzzy_observer, fuzzy_compensation},
    {4, "STATIC_FEEDFORWARD", 1, NO_OBSERVER_STATE, configure_static_feedforward, static_feedforward},
    {5, "LUGRE_OBSERVER", 3, OBSERVER_STATE, configure_lugre, lugre_compensation},
};

const FfcMode *ffc_mode(int number)
{
    for (size_t i = 0; i < sizeof MODES / sizeof MODES[0]; i++)
        if (MODES[i].number == number)
            return &MODES[i];
    return NULL;
}
