#include "pynumbers.h"
#include "pyfloat.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>

static int refuse(const char *text, char *message, size_t size)
{
    snprintf(message, size, "%s", text);
    return -1;
}

/* math's wrapper of a one-argument C function (CPython's math_1): a nan from a number is a
 * domain error, an infinity from a finite number a range error (or a domain error). */
static int math_1(double (*function)(double), double x, int can_overflow, double *result, char *message,
                  size_t size)
{
    double r = function(x);
    if (isnan(r) && !isnan(x))
        return refuse("math domain error", message, size);
    if (isinf(r) && isfinite(x))
        return refuse(can_overflow ? "math range error" : "math domain error", message, size);
    *result = r;
    return 0;
}

int pynum_exp(double x, double *result, char *message, size_t size)
{
    return math_1(exp, x, 1, result, message, size);
}

int pynum_expm1(double x, double *result, char *message, size_t size)
{
    return math_1(expm1, x, 1, result, message, size);
}

int pynum_sin(double x, double *result, char *message, size_t size)
{
    return math_1(sin, x, 0, result, message, size);
}

int pynum_cos(double x, double *result, char *message, size_t size)
{
    return math_1(cos, x, 0, result, message, size);
}

int pynum_pow(double x, double y, double *result, char *message, size_t size)
{
    /* float_pow's special cases before the C library's pow */
    if (y == 0.0) {
        *result = 1.0;
        return 0;
    }
    if (isnan(x)) {
        *result = x;
        return 0;
    }
    if (isnan(y)) {
        *result = x == 1.0 ? 1.0 : y;
        return 0;
    }
    if (isinf(y) || isinf(x)) {
        *result = pow(x, y);
        return 0;
    }
    if (x == 0.0) {
        if (y < 0.0)
            return refuse("0.0 cannot be raised to a negative power", message, size);
        *result = pow(x, y);
        return 0;
    }
    if (x < 0.0 && y != floor(y))
        return refuse("negative number cannot be raised to a fractional power", message, size);
    errno = 0;
    double r = pow(x, y);
    if (isinf(r)) {
        snprintf(message, size, "(%d, 'Numerical result out of range')", ERANGE);
        return -1;
    }
    *result = r;
    return 0;
}

int pynum_divide(double x, double y, double *result, char *message, size_t size)
{
    if (y == 0.0)
        return refuse("float division by zero", message, size);
    *result = x / y;
    return 0;
}

double pynum_modulo(double x, double y)
{
    double mod = fmod(x, y);
    if (mod) {
        if ((y < 0) != (mod < 0))
            mod += y;
    } else {
        mod = copysign(0.0, y);
    }
    return mod;
}

int pynum_int(double x, long long *result, char *message, size_t size)
{
    if (isnan(x))
        return refuse("cannot convert float NaN to integer", message, size);
    if (isinf(x))
        return refuse("cannot convert float infinity to integer", message, size);
    *result = (long long)x;
    return 0;
}

double pynum_sum(const double *values, size_t n)
{
    if (n == 0)
        return 0.0;
    double total = 0.0 + values[0]; /* int 0 + float: -0.0 becomes 0.0 as in Python */
    for (size_t i = 1; i < n; i++)
        total += values[i];
    return total;
}

size_t pynum_bisect_right(const double *a, double x, size_t lo, size_t hi)
{
    while (lo < hi) {
        size_t mid = (lo + hi) / 2;
        if (x < a[mid])
            hi = mid;
        else
            lo = mid + 1;
    }
    return lo;
}

void pynum_number_repr(double x, char *out, size_t size)
{
    if (x == floor(x) && fabs(x) < 9007199254740992.0)
        snprintf(out, size, "%lld", (long long)x);
    else
        py_float_repr(x, out, size);
}
