/*
 * The checks every parameters dataclass's validate() starts with, over a table of its
 * fields in declaration order: first every Real (and every element of a Real array) must
 * be finite, then every scalar must lie in its declared range (common/declarations.py
 * range_problem). The message is validate()'s: "<Owner>: <name> = <value> is invalid;
 * allowed: <range>". Integers are C ints here, so "an integer" cannot fail.
 */
#ifndef SERVO_COSIM_PARAMETER_CHECKS_H
#define SERVO_COSIM_PARAMETER_CHECKS_H

#include <stddef.h>

typedef enum { PARAMETER_REAL, PARAMETER_INTEGER, PARAMETER_REAL_ARRAY } ParameterKind;

typedef struct {
    const char *name;     /* the name users see (FMI name without the index) */
    ParameterKind kind;
    size_t offset;        /* in the parameters struct */
    size_t size;          /* elements of an array */
    int has_low, low_open, has_high;
    double low, high;
    const char *allowed;  /* the range in words, as range_problem gives it */
} ParameterField;

/* 0, or -1 with the message of the first field that fails. */
int check_parameter_fields(const void *parameters, const ParameterField *fields, size_t n, const char *owner,
                           char *message, size_t size);

/* The message of validate()'s fail(name, value, allowed) for a Real value. */
int fail_real_parameter(const char *owner, const char *name, double value, const char *allowed, char *message,
                        size_t size);

#endif
