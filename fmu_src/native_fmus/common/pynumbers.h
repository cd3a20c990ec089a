/*
 * Python's float operations that can raise, and the few builtins whose order of
 * operations a port must follow, so that a C core computes the same doubles as the
 * Python core and refuses where it raises, with the exception's str() as message.
 *
 * The functions returning int give 0 and the result, or -1 and the message (then the
 * result is not written).
 */
#ifndef SERVO_COSIM_PYNUMBERS_H
#define SERVO_COSIM_PYNUMBERS_H

#include <stddef.h>

/* math.pi (its repr reads back to the same double). */
#define PY_MATH_PI 3.141592653589793

/* math.exp(x), math.expm1(x), math.sin(x), math.cos(x): the C library's, with math's refusals. */
int pynum_exp(double x, double *result, char *message, size_t size);
int pynum_expm1(double x, double *result, char *message, size_t size);
int pynum_sin(double x, double *result, char *message, size_t size);
int pynum_cos(double x, double *result, char *message, size_t size);

/* x ** y of two floats (float.__pow__). */
int pynum_pow(double x, double y, double *result, char *message, size_t size);

/* x / y of two floats: ZeroDivisionError when y == 0. */
int pynum_divide(double x, double y, double *result, char *message, size_t size);

/* x % y of two floats, y != 0 (the sign of y, as Python's). */
double pynum_modulo(double x, double y);

/* int(x) of a float into a long long: ValueError for nan, OverflowError for inf; x within range. */
int pynum_int(double x, long long *result, char *message, size_t size);

/* sum(values) of floats: from the int 0, left to right (CPython 3.11's float loop; 3.12's compensated
 * sum has the same running total, and differs in the last bits only, which the cores' finiteness checks
 * see only for a total at the very edge of overflow). */
double pynum_sum(const double *values, size_t n);

/* bisect.bisect_right(a, x, lo, hi) with Python's comparisons (x < a[mid]). */
size_t pynum_bisect_right(const double *a, double x, size_t lo, size_t hi);

/* repr(x) of a number saved as a double that a state may hold as an int: "3" for an
 * integral value of magnitude below 2**53, repr of the float otherwise. */
void pynum_number_repr(double x, char *out, size_t size);

#endif
