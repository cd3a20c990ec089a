#include "pyfloat.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void py_float_repr(double x, char *out, size_t size)
{
    if (isnan(x)) {
        snprintf(out, size, "nan");
        return;
    }
    if (isinf(x)) {
        snprintf(out, size, x > 0 ? "inf" : "-inf");
        return;
    }
    /* The shortest scientific form d.ddd e+XX that reads back to x (17 digits always do). */
    char sci[40];
    for (int digits = 1; digits <= 17; digits++) {
        snprintf(sci, sizeof sci, "%.*e", digits - 1, x);
        if (strtod(sci, NULL) == x)
            break;
    }
    const char *p = sci;
    int negative = *p == '-';
    if (negative)
        p++;
    char mantissa[24];
    size_t n = 0;
    for (; *p && *p != 'e'; p++)
        if (*p != '.')
            mantissa[n++] = *p;
    while (n > 1 && mantissa[n - 1] == '0') /* %e pads; repr does not */
        n--;
    mantissa[n] = '\0';
    int exponent = atoi(p + 1);
    int point = exponent + 1; /* digits before the decimal point */
    char body[64];
    if (point <= -4 || point > 16) { /* Python's switch to exponent notation */
        if (n == 1)
            snprintf(body, sizeof body, "%ce%c%02d", mantissa[0], exponent < 0 ? '-' : '+', abs(exponent));
        else
            snprintf(body, sizeof body, "%c.%se%c%02d", mantissa[0], mantissa + 1, exponent < 0 ? '-' : '+',
                     abs(exponent));
    } else if (point <= 0) {
        snprintf(body, sizeof body, "0.%0*d%s", -point, 0, mantissa);
        if (point == 0)
            snprintf(body, sizeof body, "0.%s", mantissa);
    } else if ((size_t)point >= n) {
        snprintf(body, sizeof body, "%s%0*d.0", mantissa, point - (int)n, 0);
        if ((size_t)point == n)
            snprintf(body, sizeof body, "%s.0", mantissa);
    } else {
        snprintf(body, sizeof body, "%.*s.%s", point, mantissa, mantissa + point);
    }
    snprintf(out, size, "%s%s", negative ? "-" : "", body);
}
