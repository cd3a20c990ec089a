#include "parameter_checks.h"
#include "pyfloat.h"

#include <math.h>
#include <stdio.h>

int fail_real_parameter(const char *owner, const char *name, double value, const char *allowed, char *message,
                        size_t size)
{
    char text[40];
    py_float_repr(value, text, sizeof text);
    snprintf(message, size, "%s: %s = %s is invalid; allowed: %s", owner, name, text, allowed);
    return -1;
}

static double value_of(const void *parameters, const ParameterField *f, size_t i)
{
    const char *at = (const char *)parameters + f->offset;
    if (f->kind == PARAMETER_INTEGER)
        return *(const int *)at;
    return ((const double *)at)[i];
}

int check_parameter_fields(const void *parameters, const ParameterField *fields, size_t n, const char *owner,
                           char *message, size_t size)
{
    for (size_t k = 0; k < n; k++) { /* finite reals, in field order */
        const ParameterField *f = &fields[k];
        if (f->kind == PARAMETER_INTEGER)
            continue;
        size_t count = f->kind == PARAMETER_REAL_ARRAY ? f->size : 1;
        for (size_t i = 0; i < count; i++) {
            double x = value_of(parameters, f, i);
            if (isfinite(x))
                continue;
            char name[80];
            if (f->kind == PARAMETER_REAL_ARRAY)
                snprintf(name, sizeof name, "%s[%zu]", f->name, i + 1);
            else
                snprintf(name, sizeof name, "%s", f->name);
            return fail_real_parameter(owner, name, x, "a finite real number", message, size);
        }
    }
    for (size_t k = 0; k < n; k++) { /* the declared ranges of the scalars */
        const ParameterField *f = &fields[k];
        if (f->kind == PARAMETER_REAL_ARRAY)
            continue;
        double x = value_of(parameters, f, 0);
        int low_ok = !f->has_low || (f->low_open ? x > f->low : x >= f->low);
        int high_ok = !f->has_high || x <= f->high;
        if (low_ok && high_ok)
            continue;
        if (f->kind == PARAMETER_INTEGER) {
            snprintf(message, size, "%s: %s = %d is invalid; allowed: %s", owner, f->name,
                     *(const int *)((const char *)parameters + f->offset), f->allowed);
            return -1;
        }
        return fail_real_parameter(owner, f->name, x, f->allowed, message, size);
    }
    return 0;
}
