/*
 * Numbers in messages written as Python writes them, so that a native FMU's
 * error messages read exactly like the pythonfmu FMU's.
 */
#ifndef SERVO_COSIM_PYFLOAT_H
#define SERVO_COSIM_PYFLOAT_H

#include <stddef.h>

/* repr(x) of a Python float: the shortest digits that read back to x ("0.001", "1e-05", "inf"). */
void py_float_repr(double x, char *out, size_t size);

#endif
