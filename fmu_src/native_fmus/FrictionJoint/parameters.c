/*
 * JointParameters.validate() (plant/parameters.py) in C: the same checks in the same
 * order, the first failing one named with the same message.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "joint.h"
#include "pymath.h"

#define NONE NAN /* no bound */

/* One field of JointParameters in declaration order, with the range its metadata declares. */
typedef struct {
    const char *name;
    char kind;    /* 'f' float, 'i' int, 'l' list of floats */
    size_t offset;
    int size;     /* entries of a list */
    double low, high;
    int low_open;
    const char *rule; /* NULL: the friction_model rule, from the law registry */
} ParameterField;

#define F(name, low, high, open, rule) {#name, 'f', offsetof(FrictionJointParameters, name), 0, low, high, open, rule}
#define I(name, low, high, rule) {#name, 'i', offsetof(FrictionJointParameters, name), 0, low, high, 0, rule}
#define L(name, size) {#name, 'l', offsetof(FrictionJointParameters, name), size, NONE, NONE, 0, ""}

static const ParameterField FIELDS[] = {
    F(J, 0.0, NONE, 1, "the joint inertia must be > 0 kg.m2"),
    I(friction_model, 1, 5, NULL),
    F(sigma0, 0.0, NONE, 1, "the bristle stiffness must be > 0 N.m/rad"),
    F(sigma1, 0.0, NONE, 0, "must be >= 0"),
    F(sigma2, 0.0, NONE, 0, "must be >= 0"),
    F(Fc_pos, 0.0, NONE, 0, "must be >= 0"),
    F(Fs_pos, NONE, NONE, 0, ""),
    F(Fc_neg, 0.0, NONE, 0, "must be >= 0"),
    F(Fs_neg, NONE, NONE, 0, ""),
    F(vs, 0.0, NONE, 1, "the Stribeck velocity must be > 0 rad/s"),
    F(stribeck_exponent, 0.1, 10.0, 0, "must be in [0.1, 10]"),
    F(karnopp_velocity, 0.0, NONE, 1, "the stick band must be > 0 rad/s"),
    F(encoder_resolution, 0.0, NONE, 0, "must be >= 0 rad (0 = ideal)"),
    F(q0, NONE, NONE, 0, ""),
    F(qd0, NONE, NONE, 0, ""),
    F(z0, NONE, NONE, 0, ""),
    I(ts_n_rules, 2, TS_MAX_RULES, "must be in 2..15"),
    L(ts_rule_velocity, TS_MAX_RULES),
    L(ts_rule_alpha, TS_MAX_RULES),
    I(gms_n_elements, 1, GMS_MAX_ELEMENTS, "must be in 1..8"),
    L(gms_stiffness, GMS_MAX_ELEMENTS),
    L(gms_fraction, GMS_MAX_ELEMENTS),
    F(gms_attraction, 0.0, NONE, 1, "must be > 0 N.m/s"),
    F(rel_tol, 1e-12, 1e-2, 0, "must be in [1e-12, 1e-2]"),
    F(abs_tol_q, 0.0, NONE, 1, "must be > 0 rad"),
    F(abs_tol_qd, 0.0, NONE, 1, "must be > 0 rad/s"),
    F(position_noise_std, 0.0, NONE, 0, "must be >= 0 rad (0 = no noise)"),
    F(velocity_noise_std, 0.0, NONE, 0, "must be >= 0 rad/s (0 = no noise)"),
    I(noise_seed, 0, 2147483647, "must be in 0..2147483647"),
};
#define N_FIELDS (sizeof FIELDS / sizeof FIELDS[0])

static double value_of(const FrictionJointParameters *p, const ParameterField *f)
{
    const char *base = (const char *)p + f->offset;
    return f->kind == 'i' ? (double)*(const int *)base : *(const double *)base;
}

/* plant.laws.accepted_values(): "must be 1 (static), 2 (Dahl), ... or 5 (GMS)". */
static void accepted_values(char *out, size_t size)
{
    size_t n = 0, used = 0;
    while (friction_law_at(n))
        n++;
    used += (size_t)snprintf(out, size, "must be ");
    for (size_t i = 0; i < n && used < size; i++) {
        const FrictionLaw *law = friction_law_at(i);
        const char *separator = i == 0 ? "" : (i + 1 == n ? " or " : ", ");
        used += (size_t)snprintf(out + used, size - used, "%s%d (%s)", separator, law->number, law->name);
    }
}

/* "<name> = <value> is out of range: <rule>" */
static int bad(char *message, size_t size, const char *name, const char *value, const char *rule)
{
    snprintf(message, size, "%s = %s is out of range: %s", name, value, rule);
    return -1;
}

static int bad_float(char *message, size_t size, const char *name, double x, const char *rule)
{
    char text[32];
    return bad(message, size, name, repr(x, text), rule);
}

int validate_parameters(const FrictionJointParameters *p, char *message, size_t size)
{
    char name[64], text[32], rule[160];
    /* Python checks the kinds first: only non-finite floats can fail here (C ints are ints). */
    for (size_t k = 0; k < N_FIELDS; k++) {
        const ParameterField *f = &FIELDS[k];
        if (f->kind == 'l') {
            const double *values = (const double *)((const char *)p + f->offset);
            for (int i = 0; i < f->size; i++)
                if (!isfinite(values[i])) {
                    snprintf(name, sizeof name, "%s[%d]", f->name, i + 1);
                    return bad_float(message, size, name, values[i], "must be a finite number");
                }
        } else if (f->kind == 'f' && !isfinite(value_of(p, f))) {
            return bad_float(message, size, f->name, value_of(p, f), "must be a finite number");
        }
    }
    for (size_t k = 0; k < N_FIELDS; k++) { /* the declared ranges */
        const ParameterField *f = &FIELDS[k];
        if (f->kind == 'l')
            continue;
        double x = value_of(p, f);
        int ok = (isnan(f->low) || (f->low_open ? x > f->low : x >= f->low)) && (isnan(f->high) || x <= f->high);
        if (ok)
            continue;
        const char *why = f->rule;
        if (!why) {
            accepted_values(rule, sizeof rule);
            why = rule;
        }
        if (f->kind == 'i') {
            snprintf(text, sizeof text, "%d", *(const int *)((const char *)p + f->offset));
            return bad(message, size, f->name, text, why);
        }
        return bad_float(message, size, f->name, x, why);
    }
    if (!(p->Fs_pos >= p->Fc_pos)) {
        snprintf(rule, sizeof rule, "the static level must be >= Fc_pos = %s N.m", repr(p->Fc_pos, text));
        return bad_float(message, size, "Fs_pos", p->Fs_pos, rule);
    }
    if (!(p->Fs_neg >= p->Fc_neg)) {
        snprintf(rule, sizeof rule, "the static level must be >= Fc_neg = %s N.m", repr(p->Fc_neg, text));
        return bad_float(message, size, "Fs_neg", p->Fs_neg, rule);
    }
    const FrictionLaw *law = friction_law(p->friction_model);
    if (law->needs_coulomb_levels) { /* plant.laws.base.needs_coulomb_levels */
        snprintf(rule, sizeof rule, "%s needs a Coulomb level > 0 N.m", law->name);
        if (!(p->Fc_pos > 0.0))
            return bad_float(message, size, "Fc_pos", p->Fc_pos, rule);
        if (!(p->Fc_neg > 0.0))
            return bad_float(message, size, "Fc_neg", p->Fc_neg, rule);
    }
    int n = p->ts_n_rules;
    for (int i = 1; i < n; i++)
        if (!(p->ts_rule_velocity[i] > p->ts_rule_velocity[i - 1])) {
            snprintf(name, sizeof name, "ts_rule_velocity[%d]", i + 1);
            snprintf(rule, sizeof rule, "rule velocities must be strictly increasing (previous %s rad/s)",
                     repr(p->ts_rule_velocity[i - 1], text));
            return bad_float(message, size, name, p->ts_rule_velocity[i], rule);
        }
    for (int i = 0; i < n; i++)
        if (p->ts_rule_alpha[i] > 0.0) {
            snprintf(name, sizeof name, "ts_rule_alpha[%d]", i + 1);
            return bad_float(message, size, name, p->ts_rule_alpha[i],
                             "must be <= 0 1/s (a positive alpha is unstable)");
        }
    int m = p->gms_n_elements;
    for (int i = 0; i < m; i++) {
        if (!(p->gms_stiffness[i] > 0.0)) {
            snprintf(name, sizeof name, "gms_stiffness[%d]", i + 1);
            return bad_float(message, size, name, p->gms_stiffness[i], "must be > 0 N.m/rad");
        }
        if (!(p->gms_fraction[i] > 0.0)) {
            snprintf(name, sizeof name, "gms_fraction[%d]", i + 1);
            return bad_float(message, size, name, p->gms_fraction[i], "must be > 0");
        }
    }
    double total;
    const char *error;
    if (py_fsum(p->gms_fraction, (size_t)m, &total, &error) != 0) { /* finite positive: never */
        snprintf(message, size, "%s", error);
        return -1;
    }
    if (fabs(total - 1.0) > 1e-9) {
        char list[GMS_MAX_ELEMENTS * 34 + 2];
        size_t used = (size_t)snprintf(list, sizeof list, "[");
        for (int i = 0; i < m; i++)
            used += (size_t)snprintf(list + used, sizeof list - used, "%s%s", i ? ", " : "",
                                     repr(p->gms_fraction[i], text));
        snprintf(list + used, sizeof list - used, "]");
        snprintf(rule, sizeof rule, "the used fractions must sum to 1 (sum %s)", repr(total, text));
        return bad(message, size, "gms_fraction", list, rule);
    }
    return 0;
}
