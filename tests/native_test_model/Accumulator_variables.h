/* The variables of the test model Accumulator, written in the form build_fmus.native_header generates. */
#ifndef SERVO_COSIM_ACCUMULATOR_VARIABLES_H
#define SERVO_COSIM_ACCUMULATOR_VARIABLES_H

#include <stddef.h>

#include "variable_info.h"

typedef struct {
    double gain; /* Gain k of the integral, > 0 [1/s] */
    int n_terms; /* Number of state terms, 1..4 [1] */
    double weights[2]; /* Weights (unused by the law, state round trips only) [1] */
} AccumulatorParameters;

typedef struct {
    double u; /* Input integrated [1] */
} AccumulatorInputs;

typedef struct {
    double y; /* Integral of k u [1] */
    double steps; /* Steps taken [1] */
} AccumulatorOutputs;

typedef struct {
    AccumulatorParameters parameters;
    AccumulatorInputs inputs;
    AccumulatorOutputs outputs;
} AccumulatorVariables;

static const AccumulatorVariables Accumulator_START = {
    .parameters = {.gain = 2.0, .n_terms = 2, .weights = {0.5, 0.25}},
    .inputs = {.u = 0.0},
    .outputs = {.y = 0.0, .steps = 0.0},
};

#define ACCUMULATOR_N_VARIABLES 6
static const VariableInfo Accumulator_VARIABLES[6] = {
    {"u", TYPE_REAL, CAUSALITY_INPUT, offsetof(AccumulatorVariables, inputs.u)},
    {"y", TYPE_REAL, CAUSALITY_OUTPUT, offsetof(AccumulatorVariables, outputs.y)},
    {"steps", TYPE_REAL, CAUSALITY_OUTPUT, offsetof(AccumulatorVariables, outputs.steps)},
    {"gain", TYPE_REAL, CAUSALITY_PARAMETER, offsetof(AccumulatorVariables, parameters.gain)},
    {"n_terms", TYPE_INTEGER, CAUSALITY_PARAMETER, offsetof(AccumulatorVariables, parameters.n_terms)},
    {"weights[1]", TYPE_REAL, CAUSALITY_PARAMETER, offsetof(AccumulatorVariables, parameters.weights[0])},
};

#endif
