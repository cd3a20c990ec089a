#include "pymath.h"

#include <math.h>

int py_fsum(const double *values, size_t n, double *sum, const char **error)
{
    double p[PYMATH_FSUM_MAX]; /* exact, non-overlapping partial sums of increasing magnitude */
    size_t np = 0;
    if (n > PYMATH_FSUM_MAX) { /* a caller's mistake, not Python's: its partials are unbounded */
        *error = "fsum of more values than PYMATH_FSUM_MAX";
        return -1;
    }
    double special_sum = 0.0, inf_sum = 0.0;
    for (size_t k = 0; k < n; k++) {
        double x = values[k], xsave = x;
        size_t i = 0;
        for (size_t j = 0; j < np; j++) {
            double y = p[j];
            if (fabs(x) < fabs(y)) {
                double t = x;
                x = y;
                y = t;
            }
            double hi = x + y;
            double yr = hi - x;
            double lo = y - yr;
            if (lo != 0.0)
                p[i++] = lo;
            x = hi;
        }
        np = i;
        if (x != 0.0) {
            if (!isfinite(x)) {
                /* a non-finite x from finite terms is an overflow; else keep the specials apart */
                if (isfinite(xsave)) {
                    *error = "intermediate overflow in fsum";
                    return -1;
                }
                if (isinf(xsave))
                    inf_sum += xsave;
                special_sum += xsave;
                np = 0;
            } else {
                p[np++] = x;
            }
        }
    }
    if (special_sum != 0.0) {
        if (isnan(inf_sum)) {
            *error = "-inf + inf in fsum";
            return -1;
        }
        *sum = special_sum;
        return 0;
    }
    double hi = 0.0;
    if (np > 0) {
        double lo = 0.0;
        hi = p[--np];
        /* sum_exact(p) = hi + sum_exact(p[:np]): add from the top until inexact */
        while (np > 0) {
            double x = hi;
            double y = p[--np];
            hi = x + y;
            double yr = hi - x;
            lo = y - yr;
            if (lo != 0.0)
                break;
        }
        /* Round half-even correctly: a tie broken by the sign of the next partial. */
        if (np > 0 && ((lo < 0.0 && p[np - 1] < 0.0) || (lo > 0.0 && p[np - 1] > 0.0))) {
            double y = lo * 2.0;
            double x = hi + y;
            double yr = x - hi;
            if (y == yr)
                hi = x;
        }
    }
    *sum = hi;
    return 0;
}
