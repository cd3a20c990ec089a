/*
 * Python's math.fsum in C: the sum of doubles correctly rounded, by CPython's algorithm
 * (exact partial sums, then its final rounding correction), the same bits as Python.
 */
#ifndef SERVO_COSIM_PYMATH_H
#define SERVO_COSIM_PYMATH_H

#include <stddef.h>

/* math.fsum(values[0..n-1]) into *sum; 0, or -1 with the message Python's exception carries
 * ("intermediate overflow in fsum", "-inf + inf in fsum") in *error. At most PYMATH_FSUM_MAX values. */
#define PYMATH_FSUM_MAX 64
int py_fsum(const double *values, size_t n, double *sum, const char **error);

#endif
