/* ControllerParameters.validate() (controller/parameters.py): the same rules in the same order. */
#include "controller.h"
#include "parameter_checks.h"
#include "pyfloat.h"

#include <stdio.h>

#define OWNER "ControllerParameters"
#define AT(member) offsetof(FuzzyFrictionControllerParameters, member)
#define REAL(member) #member, PARAMETER_REAL, AT(member), 1
#define INTEGER(member) #member, PARAMETER_INTEGER, AT(member), 1
#define ARRAY(member) #member, PARAMETER_REAL_ARRAY, AT(member), FFC_MAX_RULES
/* range: has_low, low_open, has_high, low, high, allowed */
#define NONE 0, 0, 0, 0.0, 0.0, NULL
#define POSITIVE(allowed) 1, 1, 0, 0.0, 0.0, allowed
#define NON_NEGATIVE 1, 0, 0, 0.0, 0.0, ">= 0"
#define BETWEEN(low, high, allowed) 1, 0, 1, low, high, allowed

/* The fields in declaration order (= FMU variable order) with their declared ranges. */
static const ParameterField FIELDS[] = {
    {INTEGER(mode), BETWEEN(1, 5, "1 (PD only), 2 (fuzzy model), 3 (fuzzy observer), 4 (static feed-forward), "
                                  "5 (LuGre observer)")},
    {REAL(J), POSITIVE("> 0")},
    {REAL(K), POSITIVE("> 0")},
    {REAL(lambda), POSITIVE("> 0")},
    {REAL(sigma0), POSITIVE("> 0")},
    {REAL(d0), NON_NEGATIVE},
    {INTEGER(n_rules), BETWEEN(2, FFC_MAX_RULES, "2..15")},
    {ARRAY(rule_velocity), NONE},
    {ARRAY(rule_alpha), NONE},
    {ARRAY(rule_gain), NONE},
    {REAL(sigma1), NON_NEGATIVE},
    {REAL(sigma2), NON_NEGATIVE},
    {REAL(Fc_pos), POSITIVE("> 0")},
    {REAL(Fs_pos), NONE},
    {REAL(Fc_neg), POSITIVE("> 0")},
    {REAL(Fs_neg), NONE},
    {REAL(vs), POSITIVE("> 0")},
    {REAL(stribeck_exponent), POSITIVE("> 0")},
    {REAL(lugre_gain), NONE},
    {REAL(tau_max), NON_NEGATIVE},
    {INTEGER(velocity_source), BETWEEN(1, 3, "1 (qd input), 2 (filtered differentiation of q) or 3 (v_hat of "
                                             "the disturbance observer)")},
    {REAL(velocity_filter_cutoff), POSITIVE("> 0 Hz")},
    {REAL(z_hat0), NONE},
    {INTEGER(observer_discretization), BETWEEN(1, 2, "1 (zero-order hold) or 2 (ramp input, hold-interval mean "
                                                     "compensation)")},
    {INTEGER(disturbance_observer), BETWEEN(0, 1, "0 (off) or 1 (extended-state observer on)")},
    {REAL(disturbance_bandwidth), POSITIVE("> 0 rad/s")},
};

static int fail(const char *name, double value, const char *allowed, char *message, size_t size)
{
    return fail_real_parameter(OWNER, name, value, allowed, message, size);
}

int ffc_validate(const FuzzyFrictionControllerParameters *p, char *message, size_t size)
{
    if (check_parameter_fields(p, FIELDS, sizeof FIELDS / sizeof FIELDS[0], OWNER, message, size) != 0)
        return -1;
    char name[40], allowed[120], previous[40];
    int n = p->n_rules; /* the arrays always hold FFC_MAX_RULES >= n_rules entries */
    for (int i = 1; i < n; i++) {
        if (!(p->rule_velocity[i] > p->rule_velocity[i - 1])) {
            py_float_repr(p->rule_velocity[i - 1], previous, sizeof previous);
            snprintf(name, sizeof name, "rule_velocity[%d]", i + 1);
            snprintf(allowed, sizeof allowed, "> rule_velocity[%d] = %s (strictly increasing)", i, previous);
            return fail(name, p->rule_velocity[i], allowed, message, size);
        }
    }
    for (int i = 0; i < n; i++) {
        if (!(p->rule_alpha[i] <= 0.0)) {
            snprintf(name, sizeof name, "rule_alpha[%d]", i + 1);
            return fail(name, p->rule_alpha[i], "<= 0 (a stable local model)", message, size);
        }
    }
    if (p->velocity_source == 3 && p->disturbance_observer != 1) {
        snprintf(message, size, "%s: velocity_source = %d is invalid; allowed: 1 or 2 while disturbance_observer = 0 "
                 "(v_hat needs disturbance_observer = 1)", OWNER, p->velocity_source);
        return -1;
    }
    if (!(p->Fs_pos >= p->Fc_pos)) {
        py_float_repr(p->Fc_pos, previous, sizeof previous);
        snprintf(allowed, sizeof allowed, ">= Fc_pos = %s", previous);
        return fail("Fs_pos", p->Fs_pos, allowed, message, size);
    }
    if (!(p->Fs_neg >= p->Fc_neg)) {
        py_float_repr(p->Fc_neg, previous, sizeof previous);
        snprintf(allowed, sizeof allowed, ">= Fc_neg = %s", previous);
        return fail("Fs_neg", p->Fs_neg, allowed, message, size);
    }
    return 0;
}
