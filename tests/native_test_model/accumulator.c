/*
 * A small core for testing the native FMI layer without the real models: y' = k u, held
 * over each step (y += k u h), with a state of n_terms values (y, steps, then zeros), so
 * the state length depends on a parameter as FrictionJoint's does on its friction law.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "Accumulator_variables.h"
#include "model.h"
#include "pyfloat.h"

typedef struct {
    AccumulatorVariables v;
    double internal; /* kept outside the variables: a step count the state must carry */
} Accumulator;

static void init(void *core)
{
    Accumulator *a = core;
    a->v = Accumulator_START;
    a->internal = 0.0;
}

static int reset(void *core, char *message, size_t size)
{
    Accumulator *a = core;
    char text[40];
    if (!(a->v.parameters.gain > 0.0) || !isfinite(a->v.parameters.gain)) {
        py_float_repr(a->v.parameters.gain, text, sizeof text);
        snprintf(message, size, "gain = %s must be a finite number > 0", text);
        return -1;
    }
    if (a->v.parameters.n_terms < 2 || a->v.parameters.n_terms > 4) {
        snprintf(message, size, "n_terms = %d must be from 2 to 4", a->v.parameters.n_terms);
        return -1;
    }
    a->v.outputs.y = 0.0;
    a->v.outputs.steps = 0.0;
    a->internal = 0.0;
    return 0;
}

static int step(void *core, double h, char *message, size_t size)
{
    Accumulator *a = core;
    char text[40];
    if (!(h > 0.0 && h <= 1.0)) {
        py_float_repr(h, text, sizeof text);
        snprintf(message, size, "communication step h = %s s is outside (0, 1.0]", text);
        return -1;
    }
    if (!isfinite(a->v.inputs.u)) {
        py_float_repr(a->v.inputs.u, text, sizeof text);
        snprintf(message, size, "input u = %s is not finite", text);
        return -1;
    }
    a->v.outputs.y += a->v.parameters.gain * a->v.inputs.u * h;
    a->internal += 1.0;
    a->v.outputs.steps = a->internal;
    return 0;
}

static size_t state_length(const void *core)
{
    return (size_t)((const Accumulator *)core)->v.parameters.n_terms;
}

static void get_state(const void *core, double *state)
{
    const Accumulator *a = core;
    state[0] = a->v.outputs.y;
    state[1] = a->internal;
    for (int i = 2; i < a->v.parameters.n_terms; ++i)
        state[i] = 0.0;
}

static int set_state(void *core, const double *state, size_t length, char *message, size_t size)
{
    Accumulator *a = core;
    if (length != state_length(core)) {
        snprintf(message, size, "a state of %zu values, expected %zu", length, state_length(core));
        return -1;
    }
    if (state[1] < 0.0) {
        snprintf(message, size, "the step count %g is negative", state[1]);
        return -1;
    }
    a->v.outputs.y = state[0];
    a->internal = state[1];
    a->v.outputs.steps = state[1];
    return 0;
}

const NativeModel Accumulator_MODEL = {
    "Accumulator", sizeof(Accumulator), &Accumulator_START, sizeof(AccumulatorVariables), Accumulator_VARIABLES,
    ACCUMULATOR_N_VARIABLES, init, reset, step, state_length, get_state, set_state,
};
